"""Before/after timing of two (or more) commits in one run, on the same machine.

    python benchmarks/ab.py --rev HEAD~1 --rev HEAD --case C --span 2000 --set solver.dt=1
    python benchmarks/ab.py --rev HEAD~1 --rev HEAD --case C --set solver.dt=1 --set solver.integrator=bdf2

Each revision is checked out into a temporary git worktree; the runs alternate between the
revisions (``--repeat`` rounds, each a fresh subprocess that imports that revision's
``pse_taichi``, warms the kernels and times ``simulate()``), so machine load affects all
alike.  Prints the minimum and median stepping wall per revision, the Newton iteration
counts (equal iteration counts mean the same numerics) and the ratio to the first
revision, and the runs per core-hour: 3600 s over the least CPU time (process time,
all threads) of one ``simulate()`` call, set-up included, and its ratio to the first
revision.  Absolute times on a shared machine drift; the ratio within one run is the
number to quote.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

RUN = r"""
import json, sys, time
from pse_taichi import Scenario, simulate
import pse_taichi
case, span, over = sys.argv[1], float(sys.argv[2]), json.loads(sys.argv[3])
simulate(Scenario.load(case).with_overrides({"solver.t_end": 2.0}))   # compile / load the kernels
cpu0 = time.process_time()
r = simulate(Scenario.load(case).with_overrides({**over, "solver.t_end": span}))
cpu = time.process_time() - cpu0
print(json.dumps({"file": pse_taichi.__file__, "stepping": r.stats["wall_time"] - r.stats["setup_time"],
                  "wall": r.stats["wall_time"], "cpu": cpu,
                  "steps": r.stats["steps"], "newton": r.stats["newton_iterations"]}))
"""


def _value(text: str):
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text, text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rev", action="append", required=True, help="git revision (give two or more)")
    ap.add_argument("--case", default="C")
    ap.add_argument("--span", type=float, default=2000.0, help="simulated span, s")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scenario override")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    over = {}
    for item in args.set:
        key, _, val = item.partition("=")
        over[key] = _value(val)
    env = dict(os.environ, TI_SKIP_VERSION_CHECK="ON")
    results: dict[str, list[dict]] = {r: [] for r in args.rev}
    with tempfile.TemporaryDirectory(prefix="pse-ab-") as tmp:
        trees = {}
        for rev in args.rev:
            path = Path(tmp) / rev.replace("/", "_")
            subprocess.run(["git", "worktree", "add", "--detach", str(path), rev], cwd=ROOT, check=True,
                           capture_output=True)
            trees[rev] = path
        try:
            for i in range(args.repeat):
                for rev, path in trees.items():
                    p = subprocess.run([sys.executable, "-c", RUN, args.case, str(args.span), json.dumps(over)],
                                       cwd=tmp, env=dict(env, PYTHONPATH=str(path)), capture_output=True, text=True)
                    if p.returncode != 0:
                        print(p.stderr[-2000:], file=sys.stderr)
                        return 1
                    out = json.loads(p.stdout.strip().splitlines()[-1])
                    assert out["file"].startswith(str(path)), out["file"]
                    results[rev].append(out)
                    print(f"round {i + 1}: {rev:>12s} {out['stepping']:.3f} s", file=sys.stderr, flush=True)
        finally:
            for path in trees.values():
                subprocess.run(["git", "worktree", "remove", "--force", str(path)], cwd=ROOT, capture_output=True)
    print(f"case {args.case}, {args.span:g} s simulated, overrides {over}, {args.repeat} alternating rounds")
    base = min(x["stepping"] for x in results[args.rev[0]])
    base_cpu = min(x["cpu"] for x in results[args.rev[0]])
    for rev, runs in results.items():
        walls = [x["stepping"] for x in runs]
        cpu = min(x["cpu"] for x in runs)
        print(f"{rev:>12s}: stepping min {min(walls):7.3f} s, median {statistics.median(walls):7.3f} s, "
              f"steps {runs[0]['steps']}, Newton {runs[0]['newton']}, min ratio to {args.rev[0]}: "
              f"{min(walls) / base:.3f}; runs per core-hour {3600 / cpu:7.0f} (CPU s of a run, set-up "
              f"included, min {cpu:.3f} s), {base_cpu / cpu:.2f}x {args.rev[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
