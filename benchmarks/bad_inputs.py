"""What each bad input to ``pse`` (run, sweep, design, study) gets: every case below through the real command line
(a subprocess each, in a scratch folder), classified and written as the table of
docs/errors.md.

    python benchmarks/bad_inputs.py                     # prints the counts, rewrites docs/errors.md
    python benchmarks/bad_inputs.py --no-write          # counts and table on stdout only
    python benchmarks/bad_inputs.py --pythonpath DIR    # the same cases against another checkout

Outcome of a case: ``clear`` (exit 2 — or 130/143 for a signal — one line on stderr, no
traceback; where the case names what its line must say, ``match``, that too: a refusal for
another reason is ``unclear``), ``traceback``, ``crash`` (killed by a signal, or an exit code none of these),
``accepted wrongly`` (exit 0, or a run that was still going after the time limit, for
an input that is to be refused), ``accepted`` (exit 0 for a valid control input) and
``refused wrongly`` (a valid control input refused).  tests/cli/test_reliability.py checks
the table's fast rows against the command line as it is.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "errors.md"


@dataclass
class Case:
    kind: str            # the class of input
    argv: list[str]      # after ``pse``
    refuse: bool = True  # False: a valid control input, to be accepted
    signal: int | None = None   # send this signal ...
    after_rows: int = 0  # ... once this many rows were streamed (0: after `delay` s)
    delay: float = 0.0
    fast: bool = True    # refused before any simulation (checked in-process by the tests)
    label: str = ""
    second: float | None = None     # send `signal` again this many s after the first
    first: list[str] | None = None  # a run (argv after ``pse``) made before, into the same files
    expect: int | None = None       # the exit code where it is neither 0 nor that of the signal
    match: str | None = None        # a refusal is clear only if its line says this (the input it is about)


FILES = {  # scratch files the cases name (relative paths: the messages do not depend on the folder)
    "bin.toml": b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR binary",
    "latin1.toml": "name = 'café'\n".encode("latin-1"),
    "nul.toml": b"name = 'a'\n\x00\n",
    "bad.toml": b"[tether\ncount = 2\n",
    "typo.toml": b"[tether]\nlenght = 1e6\n",
    "good.toml": b"[solver]\nt_end = 20.0\n",
    "earlier.csv": b"earlier result\n",
    "deep.toml": b"[tether]\nlength = " + b"[" * 30000 + b"1" + b"]" * 30000 + b"\n",
    "junk.json": b"not a scheduler file\n",
    "bin.csv": b"\x89PNG\r\n\x1a\n\x00\xff\xfe binary",
}
DIRS = ("adir.toml", "figs_file_parent", "out.csv", "A")   # A: a folder with a preset's name
DEEP = "[" * 30000 + "1" + "]" * 30000
NEWTON_FAILS = ["--t-end", "10", "--set", "solver.max_iterations=1", "--set", "solver.tolerance=1e-15", "--set",
                "solver.max_retries=1", "--out", "r.csv", "--out", "r.npz", "--no-progress"]
VARY = ["--vary", "climber.1.delay=0:100", "--out", "d"]
OUT = ["--out", "r.csv"]
SHORT = ["--t-end", "20", "--no-progress"]
GRID = ["--t-end", "20", "--grid", "climber.2.delay=0,600"]
SWEEP = [*GRID, "--out", "s.csv"]

CASES = [
    # scenario files
    Case("files", ["run", "bin.toml", *OUT]),
    Case("files", ["run", "latin1.toml", *OUT]),
    Case("files", ["run", "nul.toml", *OUT]),
    Case("files", ["run", "bad.toml", *OUT]),
    Case("files", ["run", "typo.toml", *OUT]),
    Case("files", ["run", "missing.toml", *OUT]),
    Case("files", ["run", "adir.toml", *OUT]),
    Case("files", ["run", "nosuchcase", *OUT]),
    Case("files", ["run", "good.toml", *OUT, *SHORT], refuse=False, fast=False),
    Case("files", ["run", "deep.toml", *OUT]),
    Case("files", ["run", "A", *OUT, *SHORT], refuse=False, fast=False),   # the preset, not the folder A
    Case("files", ["run", "./A", *OUT]),
    # values out of a key's range
    Case("values", ["run", "C", "--set", "tether.length=-1", *OUT]),
    Case("values", ["run", "C", "--set", "tether.colour=1", *OUT]),
    Case("values", ["run", "C", "--set", "climber.3.speed=1", *OUT]),
    Case("values", ["run", "C", "--set", "climber.1.speed=nan", *OUT]),
    Case("values", ["run", "C", "--set", "climber.1.start=0", *OUT]),
    Case("values", ["run", "C", "--set", "solver.integrator=rk4", *OUT]),
    Case("values", ["run", "C", "--set", "orbit.eccentricity=1", *OUT]),
    Case("values", ["run", "C", "--set", "tether.youngs_modulus=steel", *OUT]),
    Case("values", ["run", "C", "--dt", "0", *OUT]),
    Case("values", ["run", "C", "--dt", "20", *OUT]),
    Case("values", ["run", "C", "--set", "tether.elements=4", *OUT], fast=False),
    # physically impossible: no equilibrium, or out of any physical range
    Case("impossible", ["run", "C", "--set", "orbit.radius=1", *OUT]),
    Case("impossible", ["run", "C", "--set", "orbit.radius=1e10", *OUT]),
    Case("impossible", ["run", "C", "--set", "tether.youngs_modulus=1e-30", *OUT]),
    Case("impossible", ["run", "C", "--set", "tether.area=1e-40", *OUT]),
    Case("impossible", ["run", "C", "--set", "climber.1.mass=1e30", *OUT]),
    Case("impossible", ["run", "C", "--set", "satellites.main_mass=1e5", *OUT], fast=False),
    # nonsense that used to run with exit 0
    Case("nonsense", ["run", "C", "--set", "climber.1.speed=1e6", *OUT]),
    Case("nonsense", ["run", "C", "--dt", "1e11", "--output-interval", "1e11", *OUT]),
    Case("nonsense", ["run", "C", "--dt", "1e-300", *OUT]),
    Case("nonsense", ["run", "C", "--set", "tether.spacing_top=1e-9", *OUT]),
    Case("nonsense", ["run", "C", "--set", "satellites.main_mass=1e-30", *OUT]),
    Case("nonsense", ["run", "C", "--t-end", "1e12", *OUT]),
    Case("nonsense", ["run", "C", "--set", f"tether.length={DEEP}", *OUT], fast=False,
         label="pse run C --set tether.length=[[[...1...]]] (nested 30 000 deep) --out r.csv"),
    Case("nonsense", ["run", "C", "--set", "solver.tolerance=1e-300", "--set", "solver.max_retries=100000", *OUT]),
    Case("nonsense", ["run", "C", "--set", "solver.tolerance=1e30", *OUT]),
    Case("nonsense", ["run", "C", "--set", "solver.max_iterations=1000000000", *OUT]),
    Case("nonsense", ["run", "C", "--set", "solver.max_retries=40", *OUT]),
    Case("nonsense", ["run", "C", "--set", "climber.1.speed=0", "--set", "climber.1.profile=[[0,1e9]]", *OUT]),
    Case("nonsense", ["run", "C", "--set", "orbit.eccentricity=0.999", *OUT]),
    Case("values", ["run", "C", "--set", "climber.1.profile=[[0,0],[100,50]]", *OUT]),
    Case("values", ["run", "C", "--t-end", "20", "--set", "solver.t_end=30", *OUT]),
    # (not checked in-process by the tests: the limit can be the memory available, which varies)
    Case("nonsense", ["run", "C", "--set", "tether.elements=10000", "--set", "mesh.remesh=true", *OUT], fast=False),
    # valid controls near the limits
    Case("controls", ["run", "C", "--set", "tether.youngs_modulus=7.2e13", *OUT, *SHORT], refuse=False, fast=False),
    Case("controls", ["run", "C", "--dt", "2", *OUT, *SHORT], refuse=False, fast=False),
    Case("controls", ["run", "single", "--set", "satellites.main_mass=1", *OUT, *SHORT], refuse=False, fast=False),
    # a nearly massless tether: the rigid limit of tests/physics/test_rigid_limit.py
    Case("controls", ["run", "single", "--set", "tether.density=1.44e-3", *OUT, *SHORT], refuse=False, fast=False),
    # output paths and options, all checked before the run
    Case("paths", ["run", "C", "--out", "/proc/r.csv"]),
    Case("paths", ["run", "C", "--out", "earlier.csv", "--out", "/proc/version/r.npz"]),
    Case("paths", ["run", "C", "--out", "r.txt"]),
    Case("paths", ["run", "C", "--out", "out.csv"]),
    Case("paths", ["run", "C", "--out", "r.csv", "--out", "./r.csv"]),
    Case("paths", ["run", "C", "--plot", "earlier.csv"]),
    Case("paths", ["run", "C", "--plot", "figs", "--compare", "nosuchcase"]),
    Case("paths", ["run", "C", "--out", "r.csv", "--compare", "C"]),
    Case("paths", ["run", "C"]),
    Case("paths", ["run", "C", "--plot", "figs", *SHORT], refuse=False, fast=False),
    # signals sent to a running `pse run`
    Case("signals", ["run", "C", "--out", "r.csv", "--no-progress"], signal=signal.SIGINT, delay=0.5,
         fast=False, label="SIGINT at 0.5 s (imports)"),
    Case("signals", ["run", "C", "--out", "r.csv", "--no-progress"], signal=signal.SIGINT, delay=2.5,
         fast=False, label="SIGINT at 2.5 s (Taichi start)"),
    Case("signals", ["run", "J", "--out", "r.csv", "--out", "r.npz", "--no-progress", "--flush", "0.5"],
         signal=signal.SIGINT, after_rows=30, fast=False, label="SIGINT after 30 rows"),
    Case("signals", ["run", "J", "--out", "r.csv", "--out", "r.npz", "--no-progress", "--flush", "0.5"],
         signal=signal.SIGTERM, after_rows=30, fast=False, label="SIGTERM after 30 rows"),
    Case("signals", ["run", "C", "--t-end", "10", "--set", "solver.max_iterations=1", "--set",
                     "solver.tolerance=1e-15", "--set", "solver.max_retries=1", "--out", "r.csv", "--out", "r.npz",
                     "--no-progress"], refuse=False, fast=False, label="Newton fails (exit 3)"),
    Case("signals", ["run", "C", *NEWTON_FAILS], refuse=False, fast=False, expect=3,
         first=["run", "C", "--t-end", "20", "--out", "r.csv", "--out", "r.npz", "--no-progress"],
         label="Newton fails at the first step, after a good run into the same files (exit 3)"),
    # one tether (no contact) and t_end far off: the run is still going when both signals come
    *[Case("signals", ["run", "single", "--t-end", "640000", "--out", "r.npz", "--out", "r.csv", "--no-progress",
                       "--flush", "0.5"], signal=signal.SIGINT, after_rows=30, second=gap, fast=False,
           label=f"SIGINT after 30 rows, a second one {1000 * gap:g} ms later") for gap in (0.002, 0.01, 0.02)],
    # other commands (pse sweep, design, study): refused before a cluster starts or a run is made;
    # each names a table to write, so that the refusal is the one of the input tried
    Case("commands", ["sweep", "C", *SWEEP, "--scheduler", "junk.json"], fast=False, match="junk.json"),
    Case("commands", ["sweep", "C", *SWEEP, "--scheduler", "nosuch.json"], fast=False, match="nosuch.json"),
    Case("commands", ["sweep", "C", *SWEEP, "--scheduler", "http://127.0.0.1:8786"], fast=False,
         match="http://127.0.0.1:8786"),
    Case("commands", ["sweep", "C", *SWEEP, "--scheduler", "tcp://127.0.0.1:1"], fast=False, match="127.0.0.1:1"),
    Case("commands", ["sweep", "C", *GRID, "--out", "/proc/s.csv"], fast=False, match="/proc/s.csv"),
    Case("commands", ["sweep", "C", *GRID, "--out", "out.csv"], fast=False, match="out.csv"),
    Case("commands", ["sweep", "C", *GRID, "--resume", "--out", "bin.csv"], fast=False, match="bin.csv"),
    Case("commands", ["sweep", "C", *SWEEP, "--plot", "earlier.csv"], fast=False, match="earlier.csv"),
    Case("commands", ["sweep", "C", *GRID], fast=False, match="nothing to write"),
    Case("commands", ["sweep", "C", *SWEEP, "--members", "2", "--eps", "1e30"], fast=False, match="--eps"),
    Case("commands", ["sweep", "C", *SWEEP, "--members", "10000000"], fast=False, match="10000000"),
    Case("commands", ["sweep", "C", *SWEEP, "--grid", "climber.2.delay=0:100:100000000"], fast=False,
         match="100000000"),
    Case("commands", ["sweep", "C", *SWEEP, "--sample", "climber.2.delay=0:100", "--samples", "100000000"],
         fast=False, match="100000000"),
    Case("commands", ["sweep", "C", *SWEEP, "--grid", "climber.2.delay=0:600"], fast=False, match="lo:hi:n"),
    Case("commands", ["design", "C", *VARY, "--tol", "nan"], fast=False, match="--tol"),
    Case("commands", ["design", "C", *VARY, "--local", "-1"], fast=False, match="--local"),
    Case("commands", ["design", "C", "--vary", "climber.1.delay=0:100", "--out", "/proc/d"], fast=False,
         match="/proc/d"),
    Case("commands", ["design", "C", "--vary", "climber.1.delay=0:100", "--out", "earlier.csv"], fast=False,
         match="earlier.csv"),
    Case("commands", ["design", "C", *VARY, "--scheduler", "tcp://127.0.0.1:1"], fast=False, match="127.0.0.1:1"),
    Case("commands", ["design", "C", "--vary", "climber.1.colour=0:1", "--out", "d"], fast=False, match="colour"),
    Case("commands", ["design", "single", "--vary", "climber.1.decel=0.005:0.05", "--out", "d"], fast=False,
         match="accel"),
    Case("commands", ["study", "mesh", "--out", "/proc/x.csv"], fast=False, match="/proc/x.csv"),
    # the default 16 000 s: checked after the reference run, these would take minutes
    Case("commands", ["study", "timestep", "--dts", "0"], fast=False, match="solver.dt = 0"),
    Case("commands", ["study", "timestep", "--integrators", "rk4"], fast=False, match="rk4"),
]


def prepare(folder: Path) -> None:
    for name, data in FILES.items():
        (folder / name).write_bytes(data)
    for d in DIRS:
        (folder / d).mkdir(exist_ok=True)


def _streamed_rows(folder: Path) -> int:
    try:
        return json.loads((folder / "r.csv.json").read_text())["rows"]
    except (OSError, ValueError, KeyError):
        return 0


def files_note(folder: Path) -> str:
    """What the run left in r.csv / r.npz (status, rows, matching run ids)."""
    sys.path.insert(0, str(ROOT))
    from pse_taichi.io import read_status

    notes = []
    for name in ("r.csv", "r.npz"):
        f = folder / name
        if f.exists():
            st = read_status(f)
            notes.append(f"{name}: {st['status']}, {st['rows']} rows" + ("" if st["verified"] in (True, None)
                                                                         else ", NOT the CSV its sidecar describes"))
    return "; ".join(notes) or "no result file"


def run_case(case: Case, python: str, env: dict, timeout: float) -> dict:
    with tempfile.TemporaryDirectory(prefix="pse-bad-") as tmp:
        folder = Path(tmp)
        prepare(folder)
        if case.first:
            subprocess.run([python, "-m", "pse_taichi.cli", *case.first], cwd=folder, env=env, capture_output=True,
                           timeout=timeout)
        cmd = [python, "-m", "pse_taichi.cli", *case.argv]
        t0 = time.perf_counter()
        # a background child of a non-interactive shell inherits SIGINT ignored: restore
        # the default, as a terminal's Ctrl-C finds it
        p = subprocess.Popen(cmd, cwd=folder, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        hung = False
        if case.signal is not None:
            if case.after_rows:
                while p.poll() is None and _streamed_rows(folder) < case.after_rows and time.perf_counter() - t0 < timeout:
                    time.sleep(0.05)
            else:
                time.sleep(case.delay)
            if p.poll() is None:
                p.send_signal(case.signal)
                if case.second is not None:
                    time.sleep(case.second)
                    if p.poll() is None:
                        p.send_signal(case.signal)
        try:
            out, err = p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            out, err = p.communicate()
            hung = True
        wall = time.perf_counter() - t0
        note = files_note(folder) if case.kind == "signals" else ""
    rc = p.returncode
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    expected_rc = {None: 2, signal.SIGINT: 130, signal.SIGTERM: 143}[case.signal] if case.refuse or case.signal else 0
    if case.label == "Newton fails (exit 3)":
        expected_rc = 3
    if case.expect is not None:
        expected_rc = case.expect
    tb = "Traceback" in err
    if hung:
        outcome = "accepted wrongly" if case.refuse else "hang"
    elif tb:
        outcome = "traceback"
    elif rc < 0 or rc not in (0, 1, 2, 3, 130, 143):
        outcome = "crash"
    elif case.signal is not None or expected_rc == 3:
        outcome = "clear" if rc == expected_rc and len(lines) <= 1 else "unclear"
    elif case.refuse:
        said = case.match is None or (len(lines) == 1 and case.match in lines[0])
        outcome = "clear" if rc == 2 and len(lines) == 1 and said else ("accepted wrongly" if rc == 0 else "unclear")
    else:
        outcome = "accepted" if rc == 0 else "refused wrongly"
    if case.refuse or case.signal:
        message = lines[-1] if lines else ""
    else:
        message = (out.strip().splitlines() or [""])[-1]
    return {"kind": case.kind, "input": case.label or "pse " + " ".join(case.argv), "rc": rc if not hung else "timeout",
            "message": message, "outcome": outcome, "wall": wall, "files": note}


def table(rows: list[dict]) -> str:
    def esc(s):
        return str(s).replace("|", "\\|")
    out = ["| class | input | exit | message (stderr; stdout's last line for accepted runs) | outcome |",
           "|---|---|---|---|---|"]
    for r in rows:
        msg = r["message"] if len(r["message"]) <= 400 else r["message"][:400] + " …"
        files = f" — files: {r['files']}" if r["files"] else ""
        out.append(f"| {r['kind']} | `{esc(r['input'])}` | {r['rc']} | {esc(msg)}{esc(files)} | {r['outcome']} |")
    return "\n".join(out)


OUTCOMES = ("clear", "accepted", "traceback", "hang", "crash", "accepted wrongly", "unclear", "refused wrongly")


def counts(rows: list[dict]) -> dict:
    """How many cases were tried and how many had each outcome (0 included: the defects
    are counted where there are none too)."""
    c = {"tried": len(rows), **dict.fromkeys(OUTCOMES, 0)}
    for r in rows:
        c[r["outcome"]] += 1
    return c


HEADER = """# What a bad input gets

Every input below was given to `pse` as a separate process in a scratch folder
holding the files it names (`python benchmarks/bad_inputs.py` runs them and rewrites this
page; tests/cli/test_reliability.py checks the rows refused before any simulation against
the command line).  Exit codes: 0 done, 2 bad input (one line on stderr, before anything
is simulated), 3 the run failed (Newton gave up; the files say `failed`), 130 / 143
interrupted by SIGINT / SIGTERM, whichever came first (the rows simulated are kept, marked
`interrupted`; a further signal while they are written, or while the process ends, is
ignored).
The plausibility limits are listed in the README (*Scenarios*); the result files and
their status markers in the README (*Outputs and files*).

"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pythonpath", help="run the cases against the package in this folder")
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds per case (default 120)")
    ap.add_argument("--no-write", action="store_true", help="do not rewrite docs/errors.md")
    ap.add_argument("--only", help="comma-separated classes to run")
    a = ap.parse_args(argv)
    env = {**os.environ, "TI_SKIP_VERSION_CHECK": "ON", "PYTHONUNBUFFERED": "1"}
    if a.pythonpath:
        env["PYTHONPATH"] = a.pythonpath
    cases = [c for c in CASES if not a.only or c.kind in a.only.split(",")]
    rows = []
    for c in cases:
        r = run_case(c, sys.executable, env, a.timeout)
        print(f"{r['outcome']:17s} {r['rc']!s:>7} {r['wall']:6.1f} s  {r['input']}", flush=True)
        rows.append(r)
    summary = counts(rows)
    print(json.dumps(summary))
    text = (HEADER + table(rows) + "\n\nCounts (`python benchmarks/bad_inputs.py`): "
            + ", ".join(f"{k} {v}" for k, v in summary.items()) + "\n")
    if a.no_write or a.pythonpath or a.only:
        print(text)
    else:
        DOC.write_text(text)
        print(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
