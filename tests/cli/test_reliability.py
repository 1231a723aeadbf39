"""Nothing lost, nothing half-written: signals sent to a running ``pse run``, writers killed
mid-write, paths and inputs checked before the run, and a Simulation that goes on after a
refused step (real subprocesses and real signals throughout)."""
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from pse_taichi import Scenario, ScenarioError
from pse_taichi.cli import main
from pse_taichi.io import ResultWriter, read_csv, read_status, sidecar_path
from suites import matrix

ENV = {**os.environ, "TI_SKIP_VERSION_CHECK": "ON", "PYTHONUNBUFFERED": "1"}
PSE = [sys.executable, "-m", "pse_taichi.cli"]


def _default_sigint():
    """A process started in the background of a non-interactive shell inherits SIGINT
    ignored (and Python then leaves it so): give the child the default disposition, as a
    terminal's Ctrl-C would find it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _pse(args, cwd):
    return subprocess.Popen([*PSE, *args], cwd=cwd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=_default_sigint)


def _wait_for(pred, timeout: float, proc=None) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if pred():
            return True
        if proc is not None and proc.poll() is not None:
            return False
        time.sleep(0.05)
    return False


def _rows_streamed(side: Path, at_least: int):
    def ok():
        try:
            return json.loads(side.read_text())["rows"] >= at_least
        except (OSError, ValueError, KeyError):
            return False
    return ok


# ----------------------------------------------------------------- signals
# the default suite: SIGTERM here, Ctrl-C in the tests below
@pytest.mark.parametrize("sig,code", matrix([(signal.SIGINT, 130), (signal.SIGTERM, 143)],
                                            default=[(signal.SIGTERM, 143)]))
def test_signal_to_a_running_run_keeps_the_rows_marked_interrupted(tmp_path, sig, code):
    csv_, npz = tmp_path / "r.csv", tmp_path / "r.npz"
    p = _pse(["run", "J", "--t-end", "16000", "--out", str(csv_), "--out", str(npz), "--no-progress",
              "--flush", "0.3"], tmp_path)
    try:
        assert _wait_for(_rows_streamed(sidecar_path(csv_), 20), 240, p), "no rows streamed"
        p.send_signal(sig)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == code, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "interrupted by " + sig.name in lines[0] and "status interrupted" in lines[0]
    st_csv, st_npz = read_status(csv_), read_status(npz)
    assert st_csv["status"] == st_npz["status"] == "interrupted"
    assert st_csv["verified"] is True and st_csv["run_id"] == st_npz["run_id"]
    names, data = read_csv(csv_)
    z = np.load(npz)
    assert data.shape[0] == st_csv["rows"] == len(z["time"]) >= 20
    assert np.all(np.isfinite(data))
    assert data[-1, 0] == z["time"][-1] == st_csv["t_last"] < 16000
    np.testing.assert_array_equal(data[:, 1 + names.index("tether[1].alpha[1]")], z["tether[1].alpha[1]"])
    # the snapshots cover the same rows
    assert len(z["snap_time"]) == len(z["time"]) and z["snap_offsets"].shape == (len(z["time"]) + 1,)
    assert not list(tmp_path.glob(".*.tmp"))  # no temporary file left behind


@pytest.mark.parametrize("delay", matrix([0.3, 0.6, 0.9, 1.2, 1.5, 2.0, 3.0], default=[0.6, 3.0]))
def test_ctrl_c_at_any_time_is_one_line_and_130(tmp_path, delay):
    """During the imports (Taichi's import has bare excepts that would swallow a
    KeyboardInterrupt, so until its first output row a run exits at once on a signal),
    Taichi's start and the first steps: never a traceback, never ignored; an earlier
    result is kept whole.  The run is forty transfers long (640 000 s) and goes on past C's
    first contact (at ~17 400 s, within 3 s of the start on a fast machine), so that even
    the last delay lands in a running simulation, not after its end."""
    out = tmp_path / "r.csv"
    out.write_text("earlier result\n")
    p = _pse(["run", "C", "--t-end", "640000", "--set", "contact.stop=false", "--out", str(out), "--no-progress"],
             tmp_path)
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    _out, err = p.communicate(timeout=60)
    assert p.returncode == 130, f"exit status {p.returncode}, the file's status {read_status(out)['status']}: {err}"
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "interrupted by SIGINT" in err
    st = read_status(out)
    if st["status"] is None:            # before the first row: the earlier file is untouched
        assert out.read_text() == "earlier result\n"
    else:
        assert st["status"] == "interrupted" and st["verified"]


@pytest.mark.parametrize("first,second,gap", matrix([
    (signal.SIGINT, signal.SIGINT, 0.002), (signal.SIGINT, signal.SIGINT, 0.005),
    (signal.SIGINT, signal.SIGINT, 0.01), (signal.SIGINT, signal.SIGINT, 0.02),
    (signal.SIGTERM, signal.SIGINT, 0.005), (signal.SIGINT, signal.SIGTERM, 0.005),
    (signal.SIGTERM, signal.SIGTERM, 0.01)],
    default=[(signal.SIGINT, signal.SIGINT, 0.005)]))     # a first SIGTERM: in the slow suite
def test_a_second_signal_during_the_final_write_loses_no_row(tmp_path, first, second, gap):
    """A second Ctrl-C (or SIGTERM) 2-20 ms after the first lands while the rows are
    assembled and written, or after, while the process ends: it is held back, then
    ignored; the files hold every row simulated, marked interrupted (not the last
    periodic snapshot, marked running, and the rows since lost), and the exit code is the
    first signal's.  The run is one that cannot end by itself meanwhile (one tether: no
    contact; t_end far off), so that both signals find it running."""
    csv_, npz = tmp_path / "x.csv", tmp_path / "x.npz"
    p = _pse(["run", "single", "--t-end", "640000", "--out", str(npz), "--out", str(csv_), "--no-progress",
              "--flush", "0.5"], tmp_path)
    try:
        assert _wait_for(_rows_streamed(sidecar_path(csv_), 30), 240, p), "no rows streamed"
        streamed = json.loads(sidecar_path(csv_).read_text())["rows"]
        time.sleep(0.3)          # rows simulated since the last periodic write
        p.send_signal(first)
        time.sleep(gap)
        p.send_signal(second)
        _out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 128 + first, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert f"interrupted by {signal.Signals(first).name} before the end" in err, err
    st_csv, st_npz = read_status(csv_), read_status(npz)
    assert (st_csv["status"], st_npz["status"]) == ("interrupted", "interrupted"), (st_csv, st_npz)
    assert st_csv["set_verified"] and st_csv["run_id"] == st_npz["run_id"]
    _names, data = read_csv(csv_)
    with np.load(npz) as z:
        assert data.shape[0] == len(z["time"]) == st_csv["rows"] >= streamed
        np.testing.assert_array_equal(data[:, 0], z["time"])


def test_two_signals_that_come_within_one_c_call_are_taken_in_the_order_they_came():
    """SIGTERM, then SIGINT 5 ms later, both while the main thread is inside one long C
    call: CPython runs their handlers together, SIGINT's first (by number); the handler
    still breaks off by the SIGTERM that came first, and holds the SIGINT."""
    from pse_taichi import io
    from pse_taichi.cli import Terminated, _signal_exception

    for _attempt in range(3):
        order = io.ArrivalOrder()
        order.start()
        old = {s: signal.signal(s, io.interrupting(_signal_exception, order)) for s in io.SIGNALS}
        io.held.clear()
        got = None
        # the sender waits for its go, so that no signal comes before the handlers are in place
        pid = os.getpid()
        sender = subprocess.Popen(["sh", "-c", f"read go; kill -TERM {pid}; sleep 0.005; kill -INT {pid}"],
                                  stdin=subprocess.PIPE)
        try:
            try:
                sender.stdin.close()          # go (end of file)
                sum(range(3 * 10**7))         # one C call: no Python handler runs before it returns
                sender.wait()                 # (the handlers run here at the latest)
            except KeyboardInterrupt as exc:
                got = exc
            sender.wait()                     # both sent before the handlers are put back
        finally:
            for s, h in old.items():
                signal.signal(s, h)
            order.stop()
        if io.held == [signal.SIGINT]:        # the SIGINT came after the sum: not the case tried here
            continue
        assert io.held == [signal.SIGTERM], io.held   # both pending at once: SIGINT's handler ran first
        assert isinstance(got, Terminated) and got.signum == signal.SIGTERM, repr(got)
        return
    pytest.skip("the second signal came after the C call three times")


# ----------------------------------------------------------------- torn writes
WRITER = textwrap.dedent("""
    import sys, time
    import numpy as np
    from pse_taichi.scenario import Scenario
    from pse_taichi.simulation import Result
    from pse_taichi.io import ResultWriter
    rows, nodes = int(sys.argv[2]), int(sys.argv[3])
    sc = Scenario.load("C")
    names = [f"x{i}" for i in range(20)]
    k = 0
    while True:
        k += 1
        t = np.arange(rows, dtype=float)
        series = {n: np.full(rows, float(k)) for n in names}
        snaps = {"snap_time": t, "snap_offsets": np.arange(rows + 1) * (nodes // rows),
                 "node_r": np.full((nodes, 3), float(k)), "node_p": np.full(nodes, float(k))}
        res = Result(sc, names, t, series, {"energy": np.full(rows, float(k))}, snaps, [], "completed",
                     f"write {k}", {})
        ResultWriter([sys.argv[1] + ".csv", sys.argv[1] + ".npz"])(res)
        print(k, flush=True)
""")


def _whole(base: Path):
    """Both files whole and readable; the write number k each holds."""
    names, data = read_csv(base.with_suffix(".csv"))
    assert data.shape == (400, 21) and np.all(data[:, 1:] == data[0, 1])
    with np.load(base.with_suffix(".npz")) as z:
        assert z["node_r"].shape == (400_000, 3) and str(z["status"]) == "completed"
        k_npz = float(z["x0"][0])
        assert np.all(z["node_r"] == k_npz) and str(z["message"]) == f"write {int(k_npz)}"
    return float(data[0, 1]), k_npz


@pytest.mark.parametrize("kills", matrix([5, 15], default=[5]))
def test_a_writer_killed_mid_write_never_leaves_a_torn_file(tmp_path, kills):
    """SIGKILL a process that rewrites a CSV/NPZ set in a loop, at random moments: every
    time both files load whole; a set split between its renames is flagged by the sidecar
    (at most one in five kills)."""
    script = tmp_path / "writer.py"
    script.write_text(WRITER)
    base = tmp_path / "r"
    rng = np.random.default_rng(1)
    split = 0
    for kill in range(kills):
        p = subprocess.Popen([sys.executable, str(script), str(base), "400", "400000"], env=ENV,
                             stdout=subprocess.PIPE, text=True)
        first = p.stdout.readline()          # one complete set exists
        assert first.strip(), "the writer did not write"
        time.sleep(rng.uniform(0.0, 0.6))
        p.send_signal(signal.SIGKILL)
        p.communicate(timeout=30)
        k_csv, k_npz = _whole(base)
        st = read_status(base.with_suffix(".csv"))
        if st["set_verified"]:               # the sidecar vouches for both files: one run's
            assert k_csv == k_npz and st["message"] == f"write {int(k_csv)}"
        else:                                # a hard kill between two renames: flagged
            split += 1
    print(f"sets split by the kill: {split} of {kills}")
    assert split <= kills // 5
    ResultWriter([base.with_suffix(".csv"), base.with_suffix(".npz")])   # removes the killed writers' temporaries
    assert not list(tmp_path.glob(".r.*.tmp"))


def test_an_interrupted_write_keeps_the_old_file_and_no_temporary(tmp_path, monkeypatch, run_case):
    res = run_case("C", **{"solver.t_end": 20.0})
    out = tmp_path / "r.npz"
    ResultWriter([out])(res)
    before = out.read_bytes()

    import pse_taichi.io as pio

    def interrupted(*_a, **_k):
        raise KeyboardInterrupt
    monkeypatch.setattr(pio.np, "savez_compressed", interrupted)
    with pytest.raises(KeyboardInterrupt):
        ResultWriter([out])(res)
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.npz"]


# ----------------------------------------------------------------- failed run
FAIL_AT_ONCE = ["--t-end", "10", "--set", "solver.max_iterations=1", "--set", "solver.tolerance=1e-15",
                "--set", "solver.max_retries=1"]
# the climbers wait 15 s (one Newton iteration per step at rest), then the first moving step fails
FAIL_AT_15S = ["--t-end", "40", "--output-interval", "5", "--set", "climber.1.delay=15", "--set",
               "climber.2.delay=15", "--set", "solver.max_iterations=1", "--set", "solver.max_retries=0"]


def test_a_failed_run_marks_its_files_failed(tmp_path, capsys):
    csv_, npz = tmp_path / "f.csv", tmp_path / "f.npz"
    rc = main(["run", "C", *FAIL_AT_ONCE, "--out", str(csv_), "--out", str(npz), "--no-progress"])
    assert rc == 3
    for f in (csv_, npz):
        st = read_status(f)
        assert st["status"] == "failed" and "Newton did not converge" in st["message"]
    _names, data = read_csv(csv_)
    assert np.all(np.isfinite(data[:, 1:-2]))  # angles, positions, tensions, separations


def test_a_failed_run_keeps_earlier_files_unless_it_has_rows_of_its_own(tmp_path):
    """Into one pair of files: a good run; then real processes: a run whose first step fails
    (nothing past t = 0) leaves the good files byte for byte; a run that fails in its first
    moving steps after 15 s replaces them with its rows, marked failed (which halved step
    fails first, 15.125 or 15.25 s, depends on the machine's rounding)."""
    files = [tmp_path / "r.csv", tmp_path / "r.csv.json", tmp_path / "r.npz"]
    outs = ["--out", str(files[0]), "--out", str(files[2]), "--no-progress"]

    def run(args):
        p = _pse(["run", "C", *args, *outs], tmp_path)
        out, err = p.communicate(timeout=120)
        return p.returncode, out, err

    assert main(["run", "C", "--t-end", "20", *outs]) == 0      # the good files (in this process)
    good = [f.read_bytes() for f in files]
    rc, out, err = run(FAIL_AT_ONCE)
    assert rc == 3 and "Traceback" not in err, err
    assert "Newton did not converge" in out
    assert [f.read_bytes() for f in files] == good
    assert read_status(files[0])["status"] == "completed"
    rc, out, err = run(FAIL_AT_15S)
    assert rc == 3 and "Traceback" not in err, err
    st_csv, st_npz = read_status(files[0]), read_status(files[2])
    assert st_csv["status"] == st_npz["status"] == "failed" and st_csv["set_verified"]
    _names, data = read_csv(files[0])
    assert data[-1, 0] == st_csv["t_last"] and 15.0 < st_csv["t_last"] <= 15.5, st_csv["t_last"]
    assert list(data[:4, 0]) == [0, 5, 10, 15]


# ----------------------------------------------------------------- checks before the run
def _one_line_2(capsys, argv, match):
    t0 = time.perf_counter()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0], err
    return time.perf_counter() - t0


@pytest.mark.parametrize("extra,match", [
    (["--out", "/proc/r.csv"], "/proc/r.csv: cannot write"),
    (["--out", "{d}/r.csv", "--out", "/proc/version/r.npz"], "/proc/version is not a folder"),
    (["--out", "{d}/r.txt"], "must end in .csv or .npz"),
    (["--out", "{d}"], "must end in .csv or .npz"),
    (["--out", "{d}/sub.csv"], "is a folder"),
    (["--out", "{d}/side.csv"], "its status file"),
    (["--plot", "{d}/r.csv"], "exists and is not a folder"),
    (["--plot", "{d}/figs", "--compare", "nosuchcase"], "--compare nosuchcase: no preset"),
    (["--out", "{d}/r.csv", "--compare", "C"], "needs --plot"),
    (["--out", "{d}/r.csv", "--out", "{d}/r.csv"], "named twice"),
    ([], "nothing to write"),
])
def test_bad_paths_are_refused_before_anything_is_simulated(tmp_path, capsys, extra, match):
    (tmp_path / "r.csv").write_text("earlier\n")
    (tmp_path / "sub.csv").mkdir()
    (tmp_path / "side.csv.json").mkdir()
    argv = ["run", "C", "--no-progress"] + [a.format(d=tmp_path) for a in extra]
    assert _one_line_2(capsys, argv, match) < 2.0   # no equilibrium, no step
    assert (tmp_path / "r.csv").read_text() == "earlier\n"
    assert not (tmp_path / "figs").exists()


def test_plot_without_out_runs(tmp_path, capsys):
    figs = tmp_path / "figs"
    assert main(["run", "C", "--t-end", "50", "--plot", str(figs), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert (figs / "libration_alpha.png").stat().st_size > 0 and "wrote" in out
    assert [p.name for p in figs.iterdir() if p.name.startswith(".")] == []


# ----------------------------------------------------------------- bad inputs
@pytest.fixture
def bad_files(tmp_path):
    (tmp_path / "bin.toml").write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00binary")
    (tmp_path / "latin.toml").write_bytes("name = 'café'\n".encode("latin-1"))
    (tmp_path / "nul.toml").write_bytes(b"name = 'a'\n\x00\n")
    (tmp_path / "dir.toml").mkdir()
    return tmp_path


@pytest.mark.parametrize("args,match", [
    (["{d}/bin.toml"], "not a UTF-8 text file"),
    (["{d}/latin.toml"], "not a UTF-8 text file"),
    (["{d}/nul.toml"], "NUL"),
    (["{d}/dir.toml"], "not a file"),
    (["C", "--set", "orbit.radius=1"], "inside the Earth"),
    (["C", "--set", "tether.youngs_modulus=1e-30"], "strain"),
    (["C", "--set", "climber.1.mass=1e30"], "Earth masses"),
    (["C", "--set", "climber.1.speed=1e6"], "axial wave speed"),
    (["C", "--dt", "1e11", "--output-interval", "1e11"], "steps per orbit"),
    (["C", "--dt", "1e-300"], "solver.dt"),
    (["C", "--set", "tether.spacing_top=1e-9"], "touch at t = 0"),
    (["C", "--set", "satellites.main_mass=1e-30"], "not a satellite"),
    (["C", "--set", "tether.elements=10000", "--set", "mesh.remesh=true"], "initial equilibrium would need"),
    (["C", "--t-end", "1e12"], "output rows"),
])
def test_bad_inputs_get_one_line_and_exit_2(bad_files, capsys, args, match):
    argv = ["run"] + [a.format(d=bad_files) for a in args] + ["--out", str(bad_files / "r.csv")]
    assert _one_line_2(capsys, argv, match) < 5.0
    assert not (bad_files / "r.csv").exists()


def test_light_main_satellites_have_no_side_by_side_equilibrium(capsys, tmp_path):
    """Below ~1e6 kg the equilibrium Newton ends with the support turned radial (the
    tethers one above the other, contact at the first step): refused, with the reason."""
    _one_line_2(capsys, ["run", "C", "--set", "satellites.main_mass=1e5", "--out", str(tmp_path / "r.csv")],
                "support is turned radial")


@pytest.mark.parametrize("override,match", [
    ({"orbit.radius": 7.0e6}, "inside the Earth"),
    ({"orbit.radius": 1e10}, "sphere of influence"),
    ({"climber.1.speed": 7100.0}, "axial wave speed"),
    ({"satellites.sub_mass": 1e-4}, "sub_mass"),
    ({"tether.area": 1e-40}, "strain"),
    ({"solver.dt": 1e-7, "solver.output_interval": 10.0}, "solver.dt"),
])
def test_plausibility_limits(override, match):
    with pytest.raises(ScenarioError, match=match):
        Scenario.load("C").with_overrides(override)


def test_plausibility_limits_accept_the_edges():
    sc = Scenario.load("C")
    period = 2 * math.pi * math.sqrt(sc.data["orbit"]["radius"] ** 3 / 3.986004418e14)
    sc.with_overrides({"climber.1.speed": 7000.0, "climber.2.speed": -7000.0})
    sc.with_overrides({"solver.dt": period / 100 * 0.999, "solver.output_interval": period})
    sc.with_overrides({"tether.youngs_modulus": 7.2e13, "solver.dt": 1e-6})
    Scenario.load("single").with_overrides({"satellites.main_mass": 1e-3})


# ----------------------------------------------------------------- recovery
def test_a_refused_dt_leaves_the_simulation_usable():
    from pse_taichi import Simulation, SimulationStopped

    sc = Scenario.load("C")
    ref, sim = Simulation(sc), Simulation(sc)
    ref.advance(2.0)
    sim.advance(1.0)
    q = sim.q.copy()
    for bad in (1e-300, 0.0, -1.0, math.nan, math.inf, 1e11):
        sim.dt = bad
        with pytest.raises(SimulationStopped, match="internal step"):
            sim.advance(2.0)
        assert sim.t == 1.0 and np.array_equal(sim.q, q)
    sim.dt = 0.5
    with pytest.raises(SimulationStopped, match="not finite"):
        sim.advance(math.inf)
    assert sim.advance(2.0) and sim.t == 2.0
    np.testing.assert_array_equal(sim.q, ref.q)   # as if nothing had been tried


def test_stepping_goes_on_after_a_restart_at_an_absurd_step():
    """A kink applied while dt was 1e-300 leaves h_prev = 1.6e-302 s; with dt corrected the
    next step's multiplier guess would overflow ((0.5 / 1.6e-302)^2): it starts from zero."""
    from pse_taichi import Simulation

    sim = Simulation(Scenario.load("C"))
    sim.advance(1.0)
    sim.dt = 1e-300
    sim.set_climber_speed(0, 40.0)
    sim.velocity_jump()
    sim.dt = 0.5
    assert sim.advance(3.0) and sim.t == pytest.approx(3.0)
    out = sim.outputs()
    assert all(math.isfinite(v) for v in out.values())


# ----------------------------------------------------------------- docs/errors.md
def _errors_table() -> dict[str, tuple[str, str]]:
    """docs/errors.md: input -> (exit code, message)."""
    rows = {}
    for line in (Path(__file__).resolve().parents[2] / "docs" / "errors.md").read_text().splitlines():
        if line.startswith("| ") and "`" in line:
            cells = [c.strip() for c in line.replace("\\|", "\0").split("|")[1:-1]]
            rows[cells[1].strip("`").replace("\0", "|")] = (cells[2], cells[3].replace("\0", "|"))
    return rows


def test_the_errors_table_is_what_the_command_line_says(tmp_path, monkeypatch, capsys):
    """Every row of docs/errors.md refused before any simulation, run again in-process:
    the same exit code and the same line (benchmarks/bad_inputs.py wrote the table)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
    import bad_inputs

    table = _errors_table()
    monkeypatch.chdir(tmp_path)
    bad_inputs.prepare(tmp_path)
    fast = [c for c in bad_inputs.CASES if c.fast]
    assert len(fast) >= 30
    for case in fast:
        key = "pse " + " ".join(case.argv)
        assert key in table, f"{key} is missing from docs/errors.md: rerun benchmarks/bad_inputs.py"
        rc = main(case.argv)
        err = capsys.readouterr().err.strip().splitlines()
        code, message = table[key]
        assert (str(rc), err[-1]) == (code, message), key


def test_the_scenario_reference_lists_the_plausibility_limits_as_enforced():
    from pse_taichi.scenario import limits_markdown

    ref = (Path(__file__).resolve().parents[2] / "docs" / "scenarios.md").read_text()
    assert limits_markdown() in ref


@pytest.mark.slow
def test_a_large_allowed_mesh_shows_the_estimate_and_the_equilibrium_progress(tmp_path, capsys):
    """1000 elements per tether (2004 nodes, above PROGRESS_NODES): the estimate first, then
    one line per equilibrium Newton iteration, then the run."""
    from pse_taichi.core import equilibrium as eq

    assert eq.check_size(2004) is None and eq.size_note(2004) is not None and eq.size_note(2000) is None
    out = tmp_path / "r.npz"
    assert main(["run", "C", "--set", "tether.elements=1000", "--set", "mesh.remesh=true", "--t-end", "0.5",
                 "--output-interval", "0.5", "--out", str(out), "--no-progress"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("pse run: 2004 nodes: the initial equilibrium needs about")
    its = [ln for ln in err if "equilibrium: Newton iteration" in ln]
    assert len(its) >= 2 and its[0].endswith(" m")
    assert read_status(out)["status"] == "completed"
