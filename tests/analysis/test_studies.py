"""``pse study``: inputs checked before anything is simulated, and one form for a value
that does not exist (the separation of a single tether)."""
import warnings

import pytest

from pse_taichi.cli import build_parser, main


@pytest.mark.parametrize("args, text", [
    (["timestep", "--dts", "0,1"], "solver.dt = 0.0: must be > 0"),
    (["timestep", "--integrators", "generalized_alpha,rk99"], "solver.integrator = 'rk99'"),
    (["timestep", "--out", "/proc/t.csv"], "--out /proc/t.csv: cannot write in /proc"),
    (["mesh", "--out", "/proc/x.csv"], "--out /proc/x.csv: cannot write in /proc"),
    (["mesh", "--elements", "2,0"], "tether.elements"),
    (["cases", "--cases", "single", "--out", "/proc/c.csv"], "--out /proc/c.csv: cannot write in /proc"),
    (["ensemble", "C", "--members", "2", "--eps", "1e30"], "0 < eps <= 1 m"),
    (["ensemble", "C", "--plot", "/proc/e.png"], "--plot /proc/e.png: cannot write in /proc"),
    (["ensemble", "C", "--scheduler", "http://127.0.0.1:8786"], "expected tcp|tls|ws|wss://HOST:PORT"),
    (["ensemble", "C", "--workers", "0"], "--workers 0: the number of worker processes must be >= 1"),
])
def test_bad_study_inputs_are_refused_before_any_run(args, text, capsys):
    """The default reference of ``timestep`` (16000 s at 0.25 s) takes minutes: a check
    made after it would be seen in the time and in its printed line."""
    assert main(["study", *args]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"pse study {args[0]}: error: ") and text in err[0], err
    assert captured.out == ""


def test_a_single_tether_has_no_separation_and_no_warning(tmp_path, capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)     # numpy's "All-NaN slice" of nanmin
        assert main(["study", "cases", "--cases", "single", "--set", "solver.t_end=40",
                     "--out", str(tmp_path / "c.csv")]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    (line,) = [x for x in captured.out.splitlines() if x.startswith("single")]
    assert line.split()[4:6] == ["-", "-"]                  # min separation, contact time


def test_workers_is_the_flag_and_jobs_its_alias():
    p = build_parser()
    for cmd in (["study", "ensemble", "C"], ["design", "single", "--out", "d"], ["sweep", "C"]):
        assert p.parse_args([*cmd, "--workers", "3"]).workers == 3
    for cmd in (["study", "ensemble", "C"], ["design", "single", "--out", "d"]):
        assert p.parse_args([*cmd, "--jobs", "2"]).workers == 2
