"""The held-out check of a schedule as it is written (``pse design --holdout``'s, without
a search): N members of a seed that no search used, nudged and with their draws of the
uncertain values, at the design step and at half of it, on a Dask runner of W worker
processes, each task a batch of members (``--batch``: members per task; 1: one task per
run).  Prints the held-out rows (contacts with the 95 % bound, least separation, the
tether's residual and its spread) and the wall time; ``--out DIR`` writes holdout.csv and
holdout_members.csv there.

    python benchmarks/holdout_check.py examples/single-reel-designed.toml --members 64 --seed 1 \\
        --uncertain climber.1.mass=1425:1575 --uncertain satellites.sub_mass=9500:10500 \\
        --uncertain schedule.time_scale=0.99:1.01 --workers 2
    python benchmarks/holdout_check.py examples/J-designed.toml --members 64 --min-separation 2000 \\
        --workers 2 --batch 1        # one task per run, to time against the batched check
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", help="preset or scenario TOML (the schedule to check)")
    ap.add_argument("--members", type=int, default=64, help="held-out members (default 64)")
    ap.add_argument("--seed", type=int, default=1, help="their seed (default 1; a search's default is 0)")
    ap.add_argument("--uncertain", action="append", default=[], metavar="KEY=LO:HI",
                    help="a scenario key (or schedule.time_scale) drawn per member, as pse design takes it")
    ap.add_argument("--min-separation", type=float, default=0.0, help="separation margin, m (default 0)")
    ap.add_argument("--dt", type=float, default=None, help="design step, s (default the scenario's)")
    ap.add_argument("--eps", type=float, default=1e-6, help="nudge, m (default 1e-6)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--batch", type=int, default=None, help="members per task (default: split over the workers)")
    ap.add_argument("--batch-solver", default="superlu",
                    help="the batches' linear solver, superlu or dense (pse_taichi.analysis.batch.run_batch; "
                         "default superlu)")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="scenario override")
    ap.add_argument("--out", default=None, help="folder for holdout.csv and holdout_members.csv")
    a = ap.parse_args(argv)
    from pse_taichi.analysis import design as dz
    from pse_taichi.analysis.runner import Runner
    from pse_taichi.core.blocks import check_solver
    from pse_taichi.io import write_rows
    from pse_taichi.scenario import ScenarioError

    try:
        check_solver(a.batch_solver, "--batch-solver")
        # (no search: any seed but the held-out one stands for the search's)
        prob = dz.holdout_problem(a.scenario, a.uncertain, a.min_separation, a.dt, a.eps, a.seed + 1, a.set)
    except (dz.DesignError, ScenarioError, ValueError) as exc:
        print(f"holdout_check.py: {exc}", file=sys.stderr)
        return 2
    members: list = []
    t0 = time.perf_counter()
    with Runner(a.workers) as runner:
        ready = time.perf_counter()
        rows = dz.holdout(prob, prob.base(), a.members, a.seed, runner.map, member_rows=members, batch=a.batch,
                          batch_solver=a.batch_solver)
        done = time.perf_counter()
    for r in rows:
        print("held out, " + dz.holdout_line(r))
    print(f"{2 * a.members} runs on {a.workers} workers, batch {a.batch or 'auto'} ({a.batch_solver}): {done - ready:.1f} s wall "
          f"(the cluster's start {ready - t0:.1f} s more)")
    if a.out:
        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        print("wrote", write_rows(rows, out / "holdout.csv"), write_rows(members, out / "holdout_members.csv"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
