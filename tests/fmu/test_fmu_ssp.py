"""The system as an SSP package (``cosim/make_ssp.py``) in libcosim's SSP loader and in
fmpy's ``ssp`` module, and the FMI 3.0 cross-check layout (``pse fmu crosscheck
--fmi-version 3``)."""
from __future__ import annotations

import argparse
import shutil
import zipfile

import numpy as np
import pytest

from test_fmu_cosim import COSIM, _load
from test_fmu_plugin import rel_err

pytest_plugins = ["test_fmu_plugin"]

pytest.importorskip("fmpy")
T_END = 40.0        # drive 2 starts at 20 s: both drives move in the last 20 s


@pytest.fixture(scope="module")
def system(pse_fmu, drive_fmu, tmp_path_factory):
    """(OspSystemStructure.xml next to the FMUs, the SSP package written from it)."""
    d = tmp_path_factory.mktemp("ssp")
    shutil.copy2(pse_fmu, d / "PSE.fmu")
    shutil.copy2(drive_fmu, d / "ClimberDrive.fmu")
    osp = d / "OspSystemStructure.xml"
    shutil.copy2(COSIM / "OspSystemStructure.xml", osp)
    return osp, _load("make_ssp").write_ssp(d / "PSE_system.ssp", osp)


@pytest.fixture(scope="module")
def fmpy_master(system):
    return _load("run_system_fmpy").run_system(system[0], T_END)


def test_the_package_holds_the_system_of_the_osp_file(system):
    """SystemStructure.ssd passes the SSP 1.0 schema (fmpy's read_ssd validates) and holds
    the OSP file's components, initial values and connections; each FMU is in the package once."""
    from fmpy.ssp.ssd import read_ssd

    osp_file, ssp = system
    osp = _load("_common").read_osp(osp_file)
    with zipfile.ZipFile(ssp) as z:
        assert sorted(z.namelist()) == ["SystemStructure.ssd", "resources/ClimberDrive.fmu", "resources/PSE.fmu"]
        assert z.read("resources/PSE.fmu") == (osp_file.parent / "PSE.fmu").read_bytes()
    ssd = read_ssd(str(ssp), validate=True)
    comps = {c.name: c for c in ssd.system.elements}
    assert {n: c.source for n, c in comps.items()} == {n: f"resources/{s['source'].name}"
                                                       for n, s in osp["simulators"].items()}
    for name, sim in osp["simulators"].items():
        (binding,) = comps[name].parameterBindings
        (values,) = binding.parameterValues
        assert {p.name: (p.type, float(p.value)) for p in values.parameters} == sim["initial"]
    assert [(c.startElement, c.startConnector, c.endElement, c.endConnector)
            for c in ssd.system.connections] == osp["connections"]
    kinds = {(c.parent.name, c.name): c.kind for comp in comps.values() for c in comp.connectors}
    assert kinds[("pse", "tether[1].climber[1].speed")] == "input"
    assert kinds[("drive1", "speed")] == "output"


def test_libcosim_runs_the_package_bit_for_bit_as_the_fmpy_master(system, fmpy_master):
    """libcosim's SSP loader (one simulate_until of its fixed-step algorithm) and the fmpy
    master on the OSP file make the same FMI calls with the same values (doStep at n * 1 s
    with h = 1 s, outputs copied to the inputs after each step): equal bit for bit.  The
    parameter bindings take effect: drive 2 waits for its start time of 20 s."""
    pytest.importorskip("libcosimpy")
    names_f, rows_f = fmpy_master
    names_l, rows_l = _load("make_ssp").run_ssp(system[1], T_END, log_level="ERROR")
    booleans = {"pse.contact", "drive1.stopped", "drive2.stopped"}   # libcosim's time series: Real, Integer
    assert set(names_l) == set(names_f) - booleans
    f = np.array(rows_f)[1:]            # the fmpy master also samples the start
    lib = np.array(rows_l)
    assert lib.shape == (int(T_END), 1 + len(names_l))
    np.testing.assert_array_equal(lib, f[:, [0] + [1 + names_f.index(n) for n in names_l]])
    col = {n: 1 + i for i, n in enumerate(names_l)}
    t = lib[:, 0]
    assert np.all(lib[t <= 20.0, col["drive2.speed"]] == 0.0) and lib[-1, col["drive2.speed"]] < 0.0
    assert lib[-1, col["pse.tether[1].climber[1].position"]] < 900e3 - 100.0


def test_fmpy_simulate_ssp_runs_it_without_the_bindings_and_from_zero_connectors(system, fmpy_master):
    """What docs/fmu.md says of fmpy.ssp.simulate_ssp: it runs the package, but applies
    no parameter binding of the SSD and starts every connector at 0: each drive reads the
    position 0 in its first step, beyond its track's end, and stays stopped, so no climber
    moves (the fmpy master moves both)."""
    from fmpy.ssp.simulation import simulate_ssp

    r = simulate_ssp(str(system[1]), stop_time=T_END, step_size=1.0)
    assert list(r["time"]) == [float(k) for k in range(int(T_END))]    # stamped at each step's start
    for j, p0 in ((1, 900e3), (2, 100e3)):
        assert r[f"drive{j}.stopped"].all() and np.all(r[f"drive{j}.speed"] == 0.0)
        assert np.all(r[f"pse.tether[{j}].climber[1].position"] == p0)
    names, rows = fmpy_master
    assert rows[-1][1 + names.index("pse.tether[1].climber[1].position")] < 900e3 - 100.0
    assert rows[-1][1 + names.index("pse.tether[2].climber[1].position")] > 100e3 + 10.0


def test_make_ssp_refuses_bad_input_before_building(tmp_path, capsys):
    main = _load("make_ssp").main
    for argv, what in ((["-o", str(tmp_path / "x.zip")], "must end in .ssp"),
                       (["-o", str(tmp_path / "x.ssp"), "--run", "2.5"], "not a multiple of the step"),
                       (["-o", str(tmp_path / "x.ssp"), "--osp", str(tmp_path / "none.xml")], "not a readable")):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2 and what in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ cross-check layout, FMI 3.0
def _crosscheck(argv):
    from pse_fmu.cli import register

    p = argparse.ArgumentParser(prog="pse")
    register(p.add_subparsers(dest="command", required=True))
    args = p.parse_args(["fmu", "crosscheck", *argv])
    return args.func(args)


def test_crosscheck_writes_the_fmi3_layout_and_its_fmu_reproduces_the_reference(tmp_path, capsys):
    """``--fmi-version 3``: ``<out>/3.0/cs/x86_64-linux/pse_taichi/<version>/PSE_C/`` with an
    FMI 3.0 FMU, passing fmpy's cross-check validator; simulate_fmu of that FMU with the
    folder's inputs and options matches its reference within the reference's RelTol, and
    passes the cross-check's own result check."""
    from fmpy import read_model_description, simulate_fmu
    from fmpy.cross_check import validate_result
    from fmpy.cross_check.validate_vendor_repo import validate_test_fmu
    from fmpy.util import read_csv, read_ref_opt_file

    from pse_fmu.reference import model_dir

    assert _crosscheck(["C", "--out", str(tmp_path), "--t-end", "20", "--fmi-version", "3"]) == 0
    assert "validation passed" in capsys.readouterr().out
    d = model_dir(tmp_path, "C", fmi_version=3)
    assert d.relative_to(tmp_path).parts[:3] == ("3.0", "cs", "x86_64-linux")
    assert [p.name for p in tmp_path.iterdir()] == ["3.0"]
    assert {f.name for f in d.iterdir()} == {"PSE_C.fmu", "PSE_C_in.csv", "PSE_C_ref.csv", "PSE_C_ref.opt",
                                            "ReadMe.txt"}
    assert read_model_description(str(d / "PSE_C.fmu")).fmiVersion == "3.0"
    assert validate_test_fmu(str(d)) == []
    opt = read_ref_opt_file(str(d / "PSE_C_ref.opt"))
    ref = read_csv(str(d / "PSE_C_ref.csv"))
    res = simulate_fmu(str(d / "PSE_C.fmu"), start_time=opt["StartTime"], stop_time=opt["StopTime"],
                       output_interval=opt["StepSize"], input=read_csv(str(d / "PSE_C_in.csv")))
    assert list(res["time"]) == list(ref["time"]) == [0.0, 10.0, 20.0]
    assert validate_result(res, ref, opt["StartTime"], opt["StopTime"]) is None
    worst = max(rel_err(res[n], ref[n]) for n in ref.dtype.names if n != "time")
    assert worst <= opt["RelTol"], worst


def test_crosscheck_refuses_bad_input_before_writing(tmp_path, capsys):
    for argv, what in ((["C", "X"], "X: no preset"), (["C", "--step", "0"], "--step 0"),
                       (["C", "--t-end", "nan"], "--t-end nan")):
        assert _crosscheck([*argv, "--out", str(tmp_path), "--fmi-version", "3"]) == 2
        assert what in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(SystemExit):
        _crosscheck(["C", "--fmi-version", "4"])
