"""Co-simulation examples (cosim/): the fmpy CSV master, PSE.fmu + ClimberDrive.fmu stepped by
fmpy's FMU2Slave and by libcosim from the same OspSystemStructure.xml."""
from __future__ import annotations

import importlib.util
import shutil
import sys

import numpy as np
import pytest

from test_fmu_plugin import ROOT, rel_err

pytest_plugins = ["test_fmu_plugin"]

pytest.importorskip("fmpy")
COSIM = ROOT / "cosim"
T_END = 400.0


def _load(name):
    sys.path.insert(0, str(COSIM))
    try:
        spec = importlib.util.spec_from_file_location(f"cosim_{name}", COSIM / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod
    finally:
        sys.path.remove(str(COSIM))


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


def test_the_interleaved_benchmarks_time_the_same_steps_on_both_sides(pse_fmu, tmp_path):
    """``--interleave``: the FMU loop and the direct API (bench_fmu_overhead), and one
    libcosim slave and two (bench_parallel_libcosim) beside the direct API's one process
    and two (the machine's own pair), stepped side by side in alternating blocks: every
    step timed once, every side at the same end, the worker's traced time inside the FMU
    loop's, the two traced workers' doStep calls found."""
    pytest.importorskip("libcosimpy")
    over = _load("bench_fmu_overhead").interleaved("C", 200.0, 10.0, 4, pse_fmu, split=True)
    assert (over["n"], over["blocks"]) == (19, 5)          # 20 steps, the first untimed: 4 + 4 + 4 + 4 + 3
    assert over["ends"][0] == over["ends"][1]               # the same steps on both sides, bit for bit
    assert 0.0 < over["worker"] < over["fmu_loop"] and over["direct"] > 0.0
    par_mod = _load("bench_parallel_libcosim")
    trace = tmp_path / "trace.txt"
    direct = par_mod.DirectPair("C", 10.0)
    try:
        par = par_mod.interleaved(pse_fmu, 200.0, 10.0, 4, trace, direct)
        direct.reset()                                      # back to the first step's end: the same run again
        direct.step(1, 9)
        assert direct.finals[1] != par["direct_finals"][1]  # at 100 s, not at the end
        direct.step(1, 10)
        assert direct.finals[1] == par["direct_finals"][1]
    finally:
        direct.close()
    assert all(p.p.returncode == 0 for p in direct.procs)
    assert par["blocks"] == 5 and min(par["one"], par["two"], par["direct_one"], par["direct_two"]) > 0.0
    assert par["finals"][2] == par["finals"][1] * 2         # both slaves of the pair end where the one does
    # and so do the direct API's three processes, the machine's own pair: the same steps
    assert par["direct_finals"] == {1: par["finals"][1], 2: par["finals"][1] * 2}
    assert 0.0 <= par_mod.overlap(trace) <= 1.0             # nan unless both workers' calls were traced


def test_the_busy_fmu_is_a_valid_fmu_and_its_pair_ends_equal(tmp_path):
    """``bench_libcosim_own_pair``: Busy.fmu compiles and validates, its work per doStep
    is calibrated, and one slave and two stepped in alternating blocks all end at the
    same x (the same arithmetic in each), every step timed once."""
    pytest.importorskip("libcosimpy")
    if shutil.which("gcc") is None:
        pytest.skip("Busy.fmu is compiled with gcc")
    from fmpy.validation import validate_fmu

    mod = _load("bench_libcosim_own_pair")
    fmu = mod.build_busy_fmu(tmp_path / "Busy.fmu")
    assert validate_fmu(str(fmu)) == []
    assert mod.iterations_for(fmu, 200.0) > 1
    r = mod.own_pair(fmu, 1000, 10, 4)
    assert r["blocks"] == 3                                 # 9 timed steps: 4 + 4 + 1
    x = r["finals"][1][0]
    assert x != 1.0 and r["finals"][2] == [x, x]
    assert min(r["one"], r["two"]) > 0.0

@pytest.mark.slow
def test_the_fmu_does_at_most_10_percent_more_work_per_step_than_the_direct_api(pse_fmu, tmp_path):
    """The overhead at a 10 s communication step in what the machine's speed does not
    decide: user-space instructions per step (``cosim/count_fmu_work.py``, callgrind),
    the worker's and the host's together against one process of the direct API making
    the same steps (1.05-1.06x measured).  The worker makes the direct API's steps and
    more, the host's share is fmpy's calls and the binary, and both end equal."""
    if shutil.which("valgrind") is None or shutil.which("callgrind_control") is None:
        pytest.skip("needs valgrind")
    r = _load("count_fmu_work").count(pse_fmu, "C", 10.0, 50, tmp_path)
    assert r["alpha_direct"] == r["alpha_fmu"]
    assert r["direct"] < r["worker"] < 1.1 * r["direct"]
    assert 0.0 < r["host"] < 0.1 * r["direct"]
    assert r["ratio"] <= 1.10, f"the FMU's work per step is {r['ratio']:.3f}x the direct API's"
