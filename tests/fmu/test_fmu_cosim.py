"""Co-simulation examples (cosim/): the fmpy CSV master, PSE.fmu + ClimberDrive.fmu stepped by
fmpy's FMU2Slave and by libcosim from the same OspSystemStructure.xml."""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from test_fmu_plugin import ROOT, load_script, rel_err

pytest_plugins = ["test_fmu_plugin"]

pytest.importorskip("fmpy")
COSIM = ROOT / "cosim"
T_END = 400.0


def _load(name):
    return load_script("cosim", name)


@pytest.fixture(scope="module")
def system_dir(pse_fmu, drive_fmu, tmp_path_factory):
    d = tmp_path_factory.mktemp("system")
    shutil.copy2(pse_fmu, d / "PSE.fmu")
    shutil.copy2(drive_fmu, d / "ClimberDrive.fmu")
    shutil.copy2(COSIM / "OspSystemStructure.xml", d / "OspSystemStructure.xml")
    return d


@pytest.fixture(scope="module")
def fmpy_system(system_dir):
    return _load("run_system_fmpy").run_system(system_dir / "OspSystemStructure.xml", T_END)


def test_drive_fmu_validates(drive_fmu):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(drive_fmu)) == []


def test_csv_master_applies_the_speed_signals(pse_fmu, tmp_path):
    from fmpy.util import read_csv

    run = _load("run_fmu_csv").run
    csv = COSIM / "speeds_C.csv"
    h = 5.0
    res = run(pse_fmu, csv, step=h, out=tmp_path / "out.csv")
    assert (tmp_path / "out.csv").is_file() and res["time"][-1] == 300.0
    sig = read_csv(str(csv))
    t = np.arange(0.0, 300.0, h)
    for name, pos, p0 in (("tether[1].climber[1].speed", "tether[1].climber[1].position", 900e3),
                          ("tether[2].climber[1].speed", "tether[2].climber[1].position", 100e3)):
        v = np.interp(t, sig["time"], sig[name])           # fmpy samples the input at each step start
        expected = p0 - np.concatenate([[0.0], np.cumsum(v * h)])
        assert rel_err(res[pos], expected) < 1e-12
    assert np.all(np.abs(res["tether[1].alpha[1]"]) < 0.1)


# the default suite runs this system for 40 s in test_fmu_ssp.py: its fmpy master on the OSP file, libcosim on the SSP package
@pytest.mark.slow
def test_system_fmpy_drives_climbers_to_their_limits(fmpy_system):
    names, rows = fmpy_system
    a = np.array(rows)
    col = {n: i for i, n in enumerate(["time", *names])}
    p1 = a[:, col["pse.tether[1].climber[1].position"]]
    p2 = a[:, col["pse.tether[2].climber[1].position"]]
    v1 = a[:, col["drive1.speed"]]
    v2 = a[:, col["drive2.speed"]]
    assert v1.max() == pytest.approx(50.0) and v2.min() == pytest.approx(-50.0)
    assert abs(p1[-1] - 890e3) < 2.0 and abs(p2[-1] - 110e3) < 2.0     # stopped at the drives' limits
    assert a[-1, col["drive1.stopped"]] == 1.0 and a[-1, col["drive2.stopped"]] == 1.0
    assert np.all(p2[a[:, 0] <= 21.0] == 100e3)                        # drive 2 starts at 20 s
    assert np.all(np.diff(p1) <= 0) and np.all(np.diff(p2) >= 0)


@pytest.mark.slow
def test_libcosim_runs_the_same_system(system_dir, fmpy_system):
    pytest.importorskip("libcosimpy")
    names_f, rows_f = fmpy_system
    names_l, rows_l = _load("run_libcosim").run_system(system_dir / "OspSystemStructure.xml", T_END,
                                                       log_level="ERROR")
    assert set(names_l) == set(names_f)
    f = np.array(rows_f)[1:]            # libcosim samples from the first step on
    lib = np.array(rows_l)
    assert f.shape == lib.shape
    assert np.allclose(f[:, 0], lib[:, 0], rtol=0, atol=1e-9)
    worst = 0.0
    for n in names_f:
        i, k = 1 + names_f.index(n), 1 + names_l.index(n)
        worst = max(worst, rel_err(lib[:, k], f[:, i]))
    assert worst < 1e-9, worst
