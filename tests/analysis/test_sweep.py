"""pse sweep (pse_taichi.analysis.sweep) with real Dask components: the specification
and its errors, the run keys, the residual libration, a sweep on a LocalCluster of two
workers, and on a real ``dask scheduler`` with two ``dask worker`` processes started
here: connected from ``pse sweep --scheduler``, a worker killed mid-sweep, a sweep
interrupted by SIGINT and resumed."""
import csv
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pse_taichi.analysis.runner import Runner
from pse_taichi.analysis.sweep import SweepError, Table, build_sweep, expand, run_key, run_sweep, table_columns
from pse_taichi.cli import main
from pse_taichi.analysis.ensemble import nudges
from pse_taichi.scenario import Scenario
from pse_taichi.simulation import simulate

BIN = Path(sys.executable).parent
PSE = [sys.executable, "-m", "pse_taichi.cli"]


def rows_of(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# ----- the specification (nothing runs) -------------------------------------------
@pytest.mark.parametrize("args, text", [
    (["--grid", "solver.nope=1,2"], "unknown key 'nope' in [solver]"),
    (["--grid", "climber.3.delay=0,1"], "there are 2 climbers"),
    (["--grid", "solver.dt=0.5,abc"], "value 'abc': solver.dt: expected int/float"),
    (["--grid", "solver.dt=0.5,0.5"], "a value is repeated"),
    (["--grid", "solver.dt=-1,1"], "solver.dt = -1"),
    (["--grid", "solver.dt=1:0:x"], "lo:hi:n"),
    (["--sample", "climber.2.delay=10:0", "--samples", "4"], "finite lo < hi"),
    (["--sample", "climber.2.delay=0:10"], "--sample needs --samples"),
    (["--grid", "solver.dt=1,2", "--sample", "solver.dt=0.5:2", "--samples", "2"], "a key is swept twice: solver.dt"),
    (["--sample", "climber.2.delay=0:10", "--samples", "4", "--sampler", "halton"], "--sampler 'halton'"),
    (["--members", "0"], "--members must be >= 1"),
    (["--out", "x.parquet"], "the table is a .csv file"),
    (["--resume"], "--resume needs --out"),
    (["--grid", "solver.dt"], "expected KEY=VALUES"),
    (["--grid", "climber.2.delay=0:600"], "expected KEY=lo:hi:n (two numbers and a count)"),
    (["--grid", "climber.2.delay=0:100:100000000"], "100000000 runs, more than the limit of 100000 (--allow-large"),
    (["--sample", "climber.2.delay=0:100", "--samples", "100000000"], "--samples 100000000: 100000000 runs"),
    (["--members", "10000000"], "--members 10000000: 10000000 runs, more than the limit of 100000"),
    (["--grid", "climber.2.delay=0:100:1000", "--grid", "climber.1.delay=0:100:1000"],
     "the sweep (grid x samples x members): 1000000 runs"),
    (["--members", "2", "--eps", "1e30"], "--eps must be a length 0 < eps <= 1 m"),
    (["--members", "2", "--eps", "0"], "--eps must be a length 0 < eps <= 1 m"),
    (["--workers", "0"], "--workers 0: the number of worker processes must be >= 1"),
    (["--connect-timeout", "nan"], "--connect-timeout nan: must be a finite number > 0 s"),
    (["--scheduler", "http://127.0.0.1:8786"], "--scheduler http://127.0.0.1:8786: expected tcp|tls|ws|wss://HOST:PORT"),
    (["--scheduler", "tcp://127.0.0.1"], "--scheduler tcp://127.0.0.1: expected"),
    (["--scheduler", "nosuch.json"], "--scheduler nosuch.json: cannot read the scheduler file"),
    (["--out", "/proc/s.csv"], "--out /proc/s.csv: cannot write in /proc"),
    (["--out", "/nonexistent-dir-pse/t.txt"], "the table is a .csv file"),
])
def test_bad_specifications_are_one_line_and_exit_2_before_anything_runs(args, text, capsys, tmp_path):
    table = [] if "--out" in args or "--resume" in args else ["--out", str(tmp_path / "t.csv")]
    assert main(["sweep", "C", *args, *table]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pse sweep: error: ") and text in err[0], err
    assert not (tmp_path / "t.csv").exists()


@pytest.mark.parametrize("case", ["no output", "folder as table", "plot into a file", "resume a binary file",
                                  "junk scheduler file", "scheduler from the environment"])
def test_bad_outputs_and_schedulers_are_one_line_and_exit_2(case, tmp_path, capsys, monkeypatch):
    """Each refused before a cluster starts or a file is touched (their contents are
    unchanged, no table appears)."""
    (tmp_path / "dir.csv").mkdir()
    (tmp_path / "file").write_text("mine")
    (tmp_path / "bin.csv").write_bytes(bytes(range(256)) * 4)
    (tmp_path / "junk.json").write_text('{"hello": 1}')
    table = ["--out", str(tmp_path / "t.csv")]
    args, text = {
        "no output": ([], "nothing to write: give --out FILE.csv (the table) and/or --plot DIR"),
        "folder as table": (["--out", str(tmp_path / "dir.csv")], f"--out {tmp_path / 'dir.csv'}: is a folder"),
        "plot into a file": ([*table, "--plot", str(tmp_path / "file")], "exists and is not a folder"),
        "resume a binary file": (["--resume", "--out", str(tmp_path / "bin.csv")], "is not a sweep table (not a text file)"),
        "junk scheduler file": ([*table, "--scheduler", str(tmp_path / "junk.json")],
                                'not a Dask scheduler file (JSON with an "address")'),
        "scheduler from the environment": (table, "$PSE_SCHEDULER junk: expected tcp|tls|ws|wss://HOST:PORT"),
    }[case]
    if case == "scheduler from the environment":
        monkeypatch.setenv("PSE_SCHEDULER", "junk")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    assert main(["sweep", "C", "--grid", "climber.2.delay=0,5", *args]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pse sweep: error: ") and text in err[0], err
    assert captured.out == ""
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == before


def test_an_unreachable_scheduler_answers_within_the_connect_timeout(tmp_path, capsys):
    t0 = time.monotonic()
    assert main(["sweep", "C", "--grid", "climber.2.delay=0,5", "--scheduler", "tcp://127.0.0.1:1",
                 "--connect-timeout", "1", "--out", str(tmp_path / "t.csv")]) == 2
    assert time.monotonic() - t0 < 10
    assert capsys.readouterr().err.strip() == ("pse sweep: error: cannot reach the Dask scheduler tcp://127.0.0.1:1 "
                                               "within 1 s (Timed out trying to connect to tcp://127.0.0.1:1 after 1 s)")
    assert not (tmp_path / "t.csv").exists()


def test_the_run_limit_is_lifted_on_request():
    grid = ["climber.2.delay=0:30:4", "climber.1.delay=0:30:2"]
    with pytest.raises(SweepError, match="the sweep \\(grid x samples x members\\): 8 runs, more than the limit of 7"):
        build_sweep("C", grid, max_runs=7)
    with pytest.raises(SweepError, match="--grid climber.2.delay=0:30:4: 4 runs, more than the limit of 3"):
        build_sweep("C", grid, max_runs=3)
    assert len(expand(build_sweep("C", grid, max_runs=None))) == len(expand(build_sweep("C", grid, max_runs=8))) == 8


def test_sigterm_exits_143_and_keeps_the_rows(tmp_path):
    """SIGTERM (a batch system's stop) is told from Ctrl-C: exit 128 + 15, the rows that
    finished are in the table, rewritten whole."""
    out = tmp_path / "t.csv"
    p = subprocess.Popen([*PSE, "sweep", "C", "--inline", "--t-end", "400", "--grid", "climber.2.delay=0:100:40",
                          "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    while (not out.exists() or len(rows_of(out)) < 1) and time.monotonic() - t0 < 120 and p.poll() is None:
        time.sleep(0.05)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 143, err
    assert "pse sweep: interrupted by SIGTERM after" in err and "rerun with --resume" in err
    rows = rows_of(out)
    assert 1 <= len(rows) < 40 and all(r["status"] == "completed" for r in rows)


def test_runs_keys_and_order():
    sw = build_sweep("C", ["climber.2.delay=0:300:4", "tether.spacing_top+tether.spacing_bottom=5e3,1e4"],
                     ["tether.elements=2:9"], samples=3, members=2, eps=1e-3, seed=7,
                     overrides=["solver.t_end=30"])
    runs = expand(sw)
    assert len(runs) == 4 * 2 * 3 * 2 and len({r.key for r in runs}) == len(runs)
    assert [r.params["climber.2.delay"] for r in runs[::12]] == [0.0, 100.0, 200.0, 300.0]
    assert {r.params["tether.elements"] for r in runs} <= set(range(2, 10))       # an integer key: rounded
    assert all(isinstance(r.params["tether.elements"], int) for r in runs)
    d = nudges(2, 1e-3, seed=7)
    assert [r.nudge for r in runs[:2]] == [tuple(d[0]), tuple(d[1])] and runs[0].member == 0
    r = runs[13]
    sc = Scenario.load("C").with_overrides({"solver.t_end": 30.0, "climber.2.delay": r.params["climber.2.delay"],
                                            "tether.spacing_top": r.params["tether.spacing_top+tether.spacing_bottom"],
                                            "tether.spacing_bottom": r.params["tether.spacing_top+tether.spacing_bottom"],
                                            "tether.elements": r.params["tether.elements"]})
    assert r.key == run_key(sc.to_toml(), r.nudge) and r.toml == sc.to_toml()
    assert run_key(sc.to_toml()) == run_key(sc.to_toml(), (0.0, 0.0, 0.0)) != run_key(sc.to_toml(), (1e-9, 0, 0))
    assert [x.key for x in expand(sw)] == [x.key for x in runs]                    # the same sweep, the same keys
    sob = expand(build_sweep("C", sample=["climber.2.delay=0:100"], samples=8, sampler="sobol"))
    assert all(0 <= x.params["climber.2.delay"] <= 100 for x in sob) and len(sob) == 8
    cols = table_columns(sw, runs)
    assert cols[:4] == ["key", "climber.2.delay", "tether.spacing_top+tether.spacing_bottom", "tether.elements"]
    assert "tether[2].alpha[2].residual_alpha_deg" in cols


SHORT_PROFILES = ["--set", "climber.1.stop=102e3", "--set", "climber.1.profile=[[0,0],[20,-100],[40,0]]",
                  "--set", "climber.2.stop=898e3", "--set", "climber.2.profile=[[0,0],[20,100],[40,0]]"]


def test_a_sweep_of_profiled_climbers_takes_arrival_and_residual_from_metrics(tmp_path, capsys):
    """examples/D-designed.toml moves its climbers by ``profile`` tables (speed 0, delay
    0): the arrival is the profile's end, and the residual is
    :func:`metrics.residual_libration` of the run at that arrival, to the bit; a run
    that ends before the arrival has a NaN residual, not an error row."""
    from pse_taichi.analysis import metrics
    from pse_taichi.scenario import tomllib

    src = str(Path(__file__).resolve().parents[2] / "examples" / "D-designed.toml")
    out = tmp_path / "t.csv"
    assert main(["sweep", src, "--inline", "--t-end", "80", *SHORT_PROFILES, "--grid", "climber.2.mass=1500,1600",
                 "--out", str(out)]) == 0
    rows = rows_of(out)
    assert [r["status"] for r in rows] == ["completed", "completed"]
    over = [s for s in SHORT_PROFILES if s != "--set"] + ["solver.t_end=80.0"]
    for r in rows:
        sc = Scenario.load(src).with_overrides([*over, f"climber.2.mass={r['climber.2.mass']}"])
        res = simulate(Scenario(tomllib.loads(sc.to_toml())))
        assert float(r["arrival_s"]) == metrics.arrival_time(sc) == 40.0
        expect = metrics.climber_residual_libration(res)
        assert float(r["residual_alpha_deg"]) == math.degrees(max(expect.values())) > 0
        for n, v in expect.items():
            assert float(r[f"{n}.residual_alpha_deg"]) == math.degrees(v)
    short = tmp_path / "short.csv"
    assert main(["sweep", src, "--inline", "--t-end", "30", "--grid", "climber.2.mass=1500,1600",
                 "--out", str(short)]) == 0
    for r in rows_of(short):
        assert r["status"] == "completed"
        assert float(r["arrival_s"]) == metrics.arrival_time(Scenario.load(src)) == pytest.approx(73284.6, abs=0.1)
        assert math.isnan(float(r["residual_alpha_deg"])) and math.isnan(float(r["tether[1].alpha[2].residual_alpha_deg"]))


def test_resume_keeps_whole_rows_and_reruns_cut_and_error_rows(tmp_path):
    """In this process (Runner(inline=True)): a table whose second row has status
    ``error`` and whose third was cut mid-row by a killed writer resumes with the first
    row as it was and runs the other three, then holds all four in sweep order."""
    sw = build_sweep("C", ["climber.2.delay=0:30:4"], overrides={"solver.t_end": 20.0})
    runs = expand(sw)
    cols = table_columns(sw, runs)
    path = tmp_path / "t.csv"
    t = Table(path, cols, runs, resume=False)
    run_sweep(runs[:3], Runner(inline=True), t)
    t.finish()
    head, r0, r1, r2 = path.read_text().splitlines(keepends=True)
    path.write_text(head + r0 + r1.replace(",completed,", ",error,") + r2[:len(r2) // 2])
    t = Table(path, cols, runs, resume=True)
    assert list(t.rows) == [runs[0].key]
    landed = []
    run_sweep(runs, Runner(inline=True), t, on_row=lambda row: landed.append(row["key"]))
    t.finish()
    assert landed == [r.key for r in runs[1:]]
    rows = rows_of(path)
    assert [r["key"] for r in rows] == [r.key for r in runs] and all(r["status"] == "completed" for r in rows)
    assert path.read_text().splitlines(keepends=True)[1] == r0


# ----- a LocalCluster of two workers ------------------------------------------------
def test_sweep_on_a_local_cluster(tmp_path, capsys):
    """Grid x nudged members; a Newton failure is a row; an invalid combination is a row
    not run; each row's numbers equal the run of its scenario in this process."""
    out = tmp_path / "t.csv"
    rc = main(["sweep", "C", "--t-end", "40", "--workers", "2", "--set", "solver.max_retries=0",
               "--grid", "solver.max_iterations=1,100", "--grid", "climber.1.start=900e3,300e3",
               "--grid", "climber.1.stop=100e3,500e3", "--out", str(out), "--npz", str(tmp_path / "npz"),
               "--plot", str(tmp_path / "plots"), "--progress"])
    assert rc == 0
    rows = rows_of(out)
    assert len(rows) == 8 and len({r["key"] for r in rows}) == 8
    by = {(r["solver.max_iterations"], float(r["climber.1.start"]), float(r["climber.1.stop"])): r for r in rows}
    bad = by[("100", 300e3, 500e3)]
    assert bad["status"] == "invalid" and "does not lead from start" in bad["message"] and bad["npz"] == ""
    assert by[("1", 900e3, 100e3)]["status"] == "failed" and "Newton" in by[("1", 900e3, 100e3)]["message"]
    ok = by[("100", 900e3, 100e3)]
    assert ok["status"] == "completed" and ok["worker"].startswith("tcp://127.0.0.1:")
    ref = simulate(Scenario.load("C").with_overrides({"solver.t_end": 40.0, "solver.max_retries": 0}))
    assert float(ok["tether[1].alpha[2].peak_alpha_deg"]) == math.degrees(np.max(np.abs(ref["tether[1].alpha[2]"])))
    assert int(ok["steps"]) == ref.stats["steps"] and float(ok["arrival_s"]) == 16000.0
    assert math.isnan(float(ok["residual_alpha_deg"]))                  # 40 s: no climber has arrived
    with np.load(ok["npz"]) as z:
        assert str(z["status"]) == "completed"
        np.testing.assert_array_equal(z["tether[1].alpha[2]"], ref["tether[1].alpha[2]"])
    assert not [p for p in (tmp_path / "npz").iterdir() if p.name.startswith(".")]   # no temp files left
    figs = sorted(p.name for p in (tmp_path / "plots").iterdir())
    assert "contact_map.png" in figs and "sweep_vs_climber.1.start.png" in figs
    text = capsys.readouterr()
    assert "pse sweep: 8 runs in" in text.out and "3 completed, 3 failed, 2 invalid" in text.out
    assert "8/8 runs [" in text.err and "running 0, failed 5]" in text.err    # the bar: done, elapsed, running, failed


# ----- the real scheduler and two workers of the run (tests/conftest.py) -----------
def test_pse_sweep_connects_to_an_existing_scheduler(dask_cluster, tmp_path):
    cluster, _ = dask_cluster
    out = tmp_path / "t.csv"
    p = subprocess.run([*PSE, "sweep", "C", "--t-end", "30", "--scheduler", cluster, "--grid", "climber.2.delay=0:70:8",
                        "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert f"scheduler {cluster}, 2 worker processes" in p.stderr
    rows = rows_of(out)
    assert [float(r["climber.2.delay"]) for r in rows] == [10.0 * k for k in range(8)]
    assert all(r["status"] == "completed" for r in rows)
    assert len({r["worker"] for r in rows}) == 2       # both dask worker processes ran some


def test_the_scheduler_from_the_environment(dask_cluster, tmp_path, monkeypatch, capsys):
    address, _ = dask_cluster
    monkeypatch.setenv("PSE_SCHEDULER", address)
    out = tmp_path / "t.csv"
    assert main(["sweep", "C", "--t-end", "20", "--grid", "climber.2.delay=0,5", "--out", str(out)]) == 0
    assert f"on scheduler {address}, 2 worker processes" in capsys.readouterr().err
    assert all(r["worker"].startswith("tcp://127.0.0.1:") for r in rows_of(out))


@pytest.mark.slow   # a worker restart and its Taichi warm-up
def test_a_worker_killed_mid_sweep_costs_nothing(dask_cluster, tmp_path):
    """SIGKILL to the worker process running a task (its nanny starts a new one): the
    scheduler reruns the task, and every run lands exactly once, completed."""
    cluster, _ = dask_cluster
    sw = build_sweep("C", ["climber.2.delay=0:1000:6"], overrides={"solver.t_end": 3000.0})
    runs = expand(sw)
    table = Table(tmp_path / "t.csv", table_columns(sw, runs), runs, resume=False)
    killed = []
    with Runner(scheduler=cluster) as runner:
        def kill_one(row):
            if killed:
                return
            busy = [(w, keys) for w, keys in runner.client.processing().items() if keys]
            if busy:
                (address, keys), = busy[:1]
                pid = runner.worker_pids()[address]
                os.kill(pid, signal.SIGKILL)
                killed.append((address, pid, list(keys)[0]))
        run_sweep(runs, runner, table, on_row=kill_one)
    table.finish()
    assert killed, "no worker was busy when the first run landed"
    rows = rows_of(tmp_path / "t.csv")
    assert [r["key"] for r in rows] == [r.key for r in runs]
    assert all(r["status"] == "completed" for r in rows), [r["message"] for r in rows]
    address, pid, key = killed[0]
    (rerun,) = [r for r in rows if f"pse-{r['key']}" == key]
    assert rerun["worker"] != address            # it ran again, on the other worker or the new process
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


@pytest.mark.slow   # two pse processes, each starting Taichi, and 24 runs to 8000 s
def test_sigint_then_resume_runs_only_what_is_missing(dask_cluster, tmp_path):
    cluster, _ = dask_cluster
    out = tmp_path / "t.csv"
    # runs long and many enough that a signal after the first two rows finds most of them
    # still to do, however fast the machine
    n = 24
    args = [*PSE, "sweep", "C", "--scheduler", cluster, "--grid", f"climber.2.delay=0:{50 * (n - 1)}:{n}",
            "--t-end", "8000", "--out", str(out)]
    # a Ctrl-C at a terminal: SIGINT at its default in the sweep's process, also when this
    # test runs under a shell that started it in the background (which ignores SIGINT, and
    # Python keeps an ignored SIGINT ignored)
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    t0 = time.monotonic()
    while (not out.exists() or len(rows_of(out)) < 2) and time.monotonic() - t0 < 120:
        time.sleep(0.1)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "rerun with --resume" in err
    first = rows_of(out)
    assert 2 <= len(first) < n and len({r["key"] for r in first}) == len(first)
    q = subprocess.run([*args, "--resume"], capture_output=True, text=True, timeout=180)
    assert q.returncode == 0, q.stderr
    assert f"({len(first)} in {out} already)" in q.stderr
    assert f"{n - len(first)} completed; {len(first)} kept" in q.stdout
    rows = rows_of(out)
    assert [float(r["climber.2.delay"]) for r in rows] == [50.0 * k for k in range(n)]
    assert all(r["status"] == "completed" for r in rows)
    assert [r for r in rows if r["key"] in {f["key"] for f in first}] == first      # kept as they were, not rerun


def test_study_ensemble_on_the_existing_scheduler(dask_cluster, tmp_path, capsys):
    """Given by its scheduler file, as a batch system hands it over."""
    _, scheduler_file = dask_cluster
    out = tmp_path / "e.csv"
    assert main(["study", "ensemble", "C", "--members", "3", "--set", "solver.t_end=30", "--scheduler", scheduler_file,
                 "--out", str(out)]) == 0
    rows = rows_of(out)
    assert [int(r["member"]) for r in rows] == [0, 1, 2] and all(r["status"] == "completed" for r in rows)
