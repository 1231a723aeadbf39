"""Scenario inputs that once gave a traceback or ran as nonsense: each is one line naming
the key and what it may be, exit 2, before anything runs (in-process through the
command line, and through the API)."""
import math

import numpy as np
import pytest

from pse_taichi import Scenario, ScenarioError
from pse_taichi.cli import main
from pse_taichi.core.integrators import tangent_scales
from pse_taichi.io import ResultWriter, read_status
from pse_taichi.scenario import R_MAX, smallest_halved_step

DEEP = "[" * 30000 + "1" + "]" * 30000


def _refused(capsys, tmp_path, args, *match):
    out = tmp_path / "r.csv"
    assert main(["run", *args, "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    for m in match:
        assert m in err[0], err[0]
    assert len(err[0]) < 600
    assert not out.exists()
    return err[0]


@pytest.mark.parametrize("args,match", [
    (["C", "--set", f"tether.length={DEEP}"], ("--set tether.length", "nested more than 4 deep")),
    (["C", "--set", "climber.1.profile=" + "[" * 6 + "0" + "]" * 6], ("climber.1.profile", "nested")),
    (["C", "--set", "tether.length=" + "[" * 100 + "1" + "]" * 100], ("tether.length", "nested")),
    (["C", "--set", "solver.tolerance=1e-300", "--set", "solver.max_retries=100000"],
     ("solver.tolerance = 1e-300", "[1e-15, 1e-06]")),
    (["C", "--set", "solver.tolerance=1e30"], ("solver.tolerance", "[1e-15, 1e-06]")),
    (["C", "--set", "solver.max_iterations=1000000000"], ("solver.max_iterations", "[1, 1000]")),
    (["C", "--set", "solver.max_retries=100000"], ("solver.max_retries", "[0, 52]")),
    (["C", "--set", "solver.max_retries=40"], ("solver.max_retries = 40", "at most 27 for this dt and t_end")),
    (["C", "--set", "climber.1.speed=0", "--set", "climber.1.profile=[[0, 1e9]]"],
     ("climber.1.profile, point 1", "axial wave speed")),
    (["C", "--set", "orbit.eccentricity=0.999"], ("orbit.eccentricity = 0.999", "apogee", "at most 0.9104")),
    (["C", "--set", "climber.1.profile=[[0, 0], [100, 50]]"], ("add --set climber.1.speed=0",)),
    (["C", "--t-end", "20", "--set", "solver.t_end=30"], ("--t-end 20 and --set solver.t_end=30", "give one")),
    (["C", "--set", "solver.dt = 1", "--dt", "2"], ("--dt 2 and --set solver.dt = 1", "solver.dt")),
    (["C", "--output-interval", "5", "--set", "solver.output_interval=10"], ("--output-interval 5",)),
])
def test_refused_with_the_key_and_what_is_allowed(capsys, tmp_path, args, match):
    _refused(capsys, tmp_path, args, *match)


def test_a_sweep_refuses_a_key_given_by_its_option_and_by_set(capsys, tmp_path):
    out = tmp_path / "s.csv"
    assert main(["sweep", "C", "--t-end", "20", "--set", "solver.t_end=30", "--grid", "climber.2.delay=0,600",
                 "--out", str(out), "--inline"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["pse sweep: error: --t-end 20 and --set solver.t_end=30 both set solver.t_end: give one of them"]
    assert not out.exists()


def test_a_deeply_nested_file_is_refused_with_its_line(capsys, tmp_path):
    f = tmp_path / "deep.toml"
    f.write_text(f"name = 'deep'\n[tether]\nlength = {DEEP}\n")
    _refused(capsys, tmp_path, [str(f)], "deep.toml: line 3", "nested")
    f.write_text("[tether]\nlength = " + "[" * 300 + "1" + "]" * 300 + "\n")   # parsed, then refused
    _refused(capsys, tmp_path, [str(f)], "tether.length", "nested")


def test_a_deeply_nested_value_through_the_api():
    v = 1.0
    for _ in range(30000):
        v = [v]
    with pytest.raises(ScenarioError, match="tether.length: lists or tables nested"):
        Scenario.load("C").with_overrides({"tether.length": v})


def test_the_limits_accept_their_edges():
    sc = Scenario.load("C")
    for tol in (1e-15, 1e-6):
        sc.with_overrides({"solver.tolerance": tol})
    sc.with_overrides({"solver.max_iterations": 1000})
    d = sc.data["solver"]
    most = math.floor(math.log2(d["dt"] / smallest_halved_step(d["t_end"])))
    assert most == 27
    sc.with_overrides({"solver.max_retries": most})
    with pytest.raises(ScenarioError, match="max_retries"):
        sc.with_overrides({"solver.max_retries": most + 1})
    # a shorter run or a longer step leaves room for more halvings (within the key's 52)
    sc.with_overrides({"solver.max_retries": 42, "solver.t_end": 100.0, "solver.dt": 100.0,
                       "solver.output_interval": 100.0})
    R = sc.data["orbit"]["radius"]
    e_max = (R_MAX - R) / (R_MAX + R)
    sc.with_overrides({"orbit.eccentricity": e_max * (1 - 1e-9)})
    with pytest.raises(ScenarioError, match="apogee"):
        sc.with_overrides({"orbit.eccentricity": e_max * (1 + 1e-9)})
    c_ax = math.sqrt(72e9 / 1440.0)
    sc.with_overrides({"climber.1.speed": 0.0, "climber.1.profile": [[0.0, 0.0], [10.0, 0.99 * c_ax]]})
    with pytest.raises(ScenarioError, match="point 3"):
        sc.with_overrides({"climber.1.speed": 0.0, "climber.1.profile": [[0.0, 0.0], [10.0, 50.0], [20.0, c_ax]]})


def test_the_profile_error_says_the_fix_and_the_fix_works(capsys, tmp_path):
    line = _refused(capsys, tmp_path, ["C", "--set", "climber.2.delay=5", "--set",
                                       "climber.2.profile=[[0, 0], [100, -50]]"], "climber.2.profile")
    fix = line.split("; add ", 1)[1].split(" and ")
    assert fix == ["--set climber.2.speed=0", "--set climber.2.delay=0"]
    over = ["climber.2.profile=[[0, 0], [100, -50]]"] + [f.removeprefix("--set ") for f in fix]
    assert Scenario.load("C").with_overrides(over).data["climber"][1]["profile"] == [[0.0, 0.0], [100.0, -50.0]]


def test_a_preset_name_is_the_preset_even_beside_a_folder_or_file_of_that_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "C").mkdir()
    (tmp_path / "single").write_text("[solver]\nt_end = 20.0\n")
    assert Scenario.load("C").source == "preset C"
    assert Scenario.load("single").source == "preset single"
    assert Scenario.load("./single").data["solver"]["t_end"] == 20.0      # the file, by its folder part
    with pytest.raises(ScenarioError, match="not a file"):
        Scenario.load("./C")
    (tmp_path / "mine").write_text("[solver]\nt_end = 30.0\n")            # not a preset: the file
    assert Scenario.load("mine").data["solver"]["t_end"] == 30.0
    with pytest.raises(ScenarioError, match="no preset or file named 'nosuch'"):
        Scenario.load("nosuch")


def test_tangent_scales_refuse_a_step_halved_to_nothing():
    assert tangent_scales(0.5, 1.0, 2.0) == (2.0, 8.0)
    for h in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="must be > 0"):
            tangent_scales(h, 1.0, 1.0)
    with pytest.raises(ValueError, match="overflows"):
        tangent_scales(1e-200, 1.0, 1.0)


def test_a_run_broken_off_before_its_first_step_keeps_the_earlier_files(tmp_path):
    """Only the t = 0 row to offer: the earlier files stay (the CLI's real processes:
    test_reliability); with a row past t = 0, or no earlier file, the set is written."""
    from pse_taichi.simulation import Result

    sc = Scenario.load("C")

    def result(times, status):
        t = np.array(times, dtype=float)
        return Result(sc, ["x"], t, {"x": np.zeros(len(t))}, {}, {}, [], status, status, {})

    out = tmp_path / "r.csv"
    ResultWriter([out])(result([0.0, 10.0], "completed"))
    before = out.read_bytes(), (tmp_path / "r.csv.json").read_bytes()
    for status in ("failed", "interrupted"):
        w = ResultWriter([out, tmp_path / "new.npz"])
        assert w(result([0.0, 0.0], status)) == [] and w.kept == [out] and w.writes == 0
        assert (out.read_bytes(), (tmp_path / "r.csv.json").read_bytes()) == before
        assert not (tmp_path / "new.npz").exists()
    ResultWriter([out])(result([0.0, 0.5], "failed"))
    assert read_status(out)["status"] == "failed"
    fresh = tmp_path / "fresh.csv"
    ResultWriter([fresh])(result([0.0], "failed"))
    assert read_status(fresh)["status"] == "failed"
