"""The FMU benchmarks (benchmarks/fmu_*.py) measure what they say: the sides they compare
make the same steps and end equal, and every step is timed once."""
from __future__ import annotations

import shutil

import pytest

from test_fmu_plugin import load_script

pytest_plugins = ["test_fmu_plugin"]

pytest.importorskip("fmpy")


def _load(name):
    return load_script("benchmarks", name)


@pytest.mark.slow   # PSE.fmu's benchmarks run in the slow suite; the default suite runs Busy.fmu's
def test_the_interleaved_overhead_benchmark_times_the_same_steps_on_both_sides(pse_fmu):
    """``fmu_overhead --interleave``: the FMU loop and the direct API stepped side by side
    in alternating blocks: every step timed once, both sides at the same end, the worker's
    traced time inside the FMU loop's."""
    over = _load("fmu_overhead").interleaved("C", 200.0, 10.0, 4, pse_fmu, split=True)
    assert (over["n"], over["blocks"]) == (19, 5)          # 20 steps, the first untimed: 4 + 4 + 4 + 4 + 3
    assert over["ends"][0] == over["ends"][1]               # the same steps on both sides, bit for bit
    assert 0.0 < over["worker"] < over["fmu_loop"] and over["direct"] > 0.0


@pytest.mark.slow
def test_the_interleaved_parallel_benchmark_times_the_same_steps_on_all_sides(pse_fmu, tmp_path):
    """``fmu_parallel_libcosim --interleave``: one libcosim slave and two beside the direct
    API's one process and two (the machine's own pair), in alternating blocks: every side
    at the same end, the two traced workers' doStep calls found."""
    pytest.importorskip("libcosimpy")
    par_mod = _load("fmu_parallel_libcosim")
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
    """``fmu_libcosim_own_pair``: Busy.fmu compiles and validates, its work per doStep
    is calibrated, and one slave and two stepped in alternating blocks all end at the
    same x (the same arithmetic in each), every step timed once."""
    pytest.importorskip("libcosimpy")
    if shutil.which("gcc") is None:
        pytest.skip("Busy.fmu is compiled with gcc")
    from fmpy.validation import validate_fmu

    mod = _load("fmu_libcosim_own_pair")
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
    decide: user-space instructions per step (``benchmarks/fmu_count_work.py``, callgrind),
    the worker's and the host's together against one process of the direct API making
    the same steps.  The worker makes the direct API's steps and more, the host's share
    is fmpy's calls and the binary, and both end equal."""
    if shutil.which("valgrind") is None or shutil.which("callgrind_control") is None:
        pytest.skip("needs valgrind")
    r = _load("fmu_count_work").count(pse_fmu, "C", 10.0, 50, tmp_path)
    assert r["alpha_direct"] == r["alpha_fmu"]
    assert r["direct"] < r["worker"] < 1.1 * r["direct"]
    assert 0.0 < r["host"] < 0.1 * r["direct"]
    assert r["ratio"] <= 1.10, f"the FMU's work per step is {r['ratio']:.3f}x the direct API's"
