"""Member transfers per core-hour: an ensemble run as one batch (pse_taichi.analysis.batch)
against the same members run one by one (simulate), in alternating blocks, in one process.

    python benchmarks/batch_throughput.py                        # 16 members of C, full transfer, 3 repeats
    python benchmarks/batch_throughput.py --case examples/J-designed.toml   # remeshing, contact-free J
    python benchmarks/batch_throughput.py --members 4 --t-end 2000 --repeats 2
    python benchmarks/batch_throughput.py --case examples/J-designed.toml --solver dense

The members are ``pse study ensemble``'s (member 0 as given, member k its first climber
nudged by ``--eps`` m, seeded).  Each repeat times the unbatched side (``simulate`` of each
member in turn) and the batched side (``run_batch`` of all), in alternating order (repeat
r starts with the unbatched side when r is even), as process time (CPU seconds of this
process: core-hours, not wall, so the shared machine's other load does not count), set-up
of every Simulation included.  Member transfers per core-hour = members * 3600 / CPU s.
Prints both per repeat, the ratio batched / unbatched of each repeat and its range, and
the largest |alpha_batch - alpha_single| over the members, lines and output times (rad;
with ``--solver superlu``, the default, a batch's members are their single runs bit for
bit, so 0; with ``--solver dense``, each member's own dense inverse, their difference),
the statuses (equal or not) and, for a remeshing case, the batches the members were
regrouped into.  The kernels are compiled or loaded before any timing.

``--floor``: then one batched run more, with its linear algebra (the stacked SuperLU
solves and factorizations, SuperLU's or the dense inverses') and its step-kernel launches timed (process time; the row
launches are not counted): the floor of a batched step, which a batch cannot go below
however little its Python costs, and the ratio it bounds, the last repeat's unbatched CPU
time over that floor.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", default="C", help="preset or scenario TOML")
    ap.add_argument("--members", type=int, default=16)
    ap.add_argument("--t-end", type=float, default=None, help="simulated span, s (default: the scenario's)")
    ap.add_argument("--eps", type=float, default=1e-3, help="nudge length, m")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--solver", default="superlu",
                    help="the batch's linear solver, superlu (the default: each member its single run bit for "
                         "bit) or dense")
    ap.add_argument("--floor", action="store_true",
                    help="then time one batched run's solves, factorizations and step launches (its floor)")
    ap.add_argument("--profile", type=int, default=0, metavar="N",
                    help="then profile one batched run (cProfile) and print its N costliest functions")
    args = ap.parse_args(argv)
    from pse_taichi.analysis.batch import batchable, run_batch
    from pse_taichi.analysis.ensemble import eps_problem, nudges
    from pse_taichi.scenario import Scenario, ScenarioError
    from pse_taichi.simulation import Simulation, simulate

    if args.members < 1 or args.repeats < 1:
        print(f"batch_throughput.py: --members and --repeats must be >= 1, got {args.members}, {args.repeats}",
              file=sys.stderr)
        return 2
    from pse_taichi.core.blocks import check_solver
    try:
        check_solver(args.solver, "--solver")
    except ValueError as exc:
        print(f"batch_throughput.py: {exc}", file=sys.stderr)
        return 2
    if problem := eps_problem(args.eps):
        print(f"batch_throughput.py: --eps {problem}", file=sys.stderr)
        return 2
    try:
        sc = Scenario.load(args.case)
    except (ScenarioError, OSError) as exc:
        print(f"batch_throughput.py: --case {args.case}: {exc}", file=sys.stderr)
        return 2
    if why := batchable([Simulation(sc) for _ in range(2)]):
        print(f"batch_throughput.py: --case {args.case} does not batch: {why}", file=sys.stderr)
        return 2
    t_end = sc.solver.t_end if args.t_end is None else args.t_end
    prepares = [lambda s, d=d: s.nudge_climber(0, d) for d in nudges(args.members, args.eps)]
    simulate(sc, 2.0)                                  # compile / load the kernels

    def unbatched():
        return [simulate(sc, t_end, prepare=p) for p in prepares]

    def batched():
        results, info = run_batch(sc, prepares, t_end, solver=args.solver)
        if not info["batched"]:          # (a stacked run that stopped: its members ran singly)
            raise SystemExit(f"batch_throughput.py: the batch of {args.case} ran singly: {info['reason']}")
        return results

    def alphas(r):
        return np.array([r.series[n] for n in r.names if ".alpha" in n])

    print(f"{args.case}: {args.members} members over {t_end:g} s; member transfers per core-hour "
          "(process CPU time, set-up included)")
    print(f"{'repeat':>6s} {'unbatched/h':>12s} {'batched/h':>10s} {'ratio':>6s} {'max|dalpha| rad':>16s} "
          f"{'statuses':>9s} {'batches':>8s}")
    ratios = []
    for rep in range(args.repeats):
        cpu = {}
        out = {}
        for side in (("unbatched", "batched") if rep % 2 == 0 else ("batched", "unbatched")):
            c0 = time.process_time()
            out[side] = (unbatched if side == "unbatched" else batched)()
            cpu[side] = time.process_time() - c0
        rate = {side: args.members * 3600.0 / cpu[side] for side in cpu}
        ratios.append(rate["batched"] / rate["unbatched"])
        err = max(float(np.abs(alphas(a) - alphas(b)).max()) for a, b in zip(out["unbatched"], out["batched"]))
        same = [r.status for r in out["unbatched"]] == [r.status for r in out["batched"]]
        print(f"{rep + 1:6d} {rate['unbatched']:12.0f} {rate['batched']:10.0f} {ratios[-1]:6.2f} {err:16.3g} "
              f"{'equal' if same else 'DIFFER':>9s} {out['batched'][0].stats.get('batches', 1):8d}")
    print(f"ratio batched / unbatched: {min(ratios):.2f} - {max(ratios):.2f} over {args.repeats} repeats")
    if args.floor:
        floor_report(batched, cpu)
    if args.profile > 0:     # where a batched run's time goes: the solves, the launches, the Python
        import cProfile
        import pstats

        prof = cProfile.Profile()
        prof.enable()
        batched()
        prof.disable()
        pstats.Stats(prof, stream=sys.stdout).sort_stats("tottime").print_stats(args.profile)
    return 0


def floor_report(batched, cpu: dict) -> None:
    """One batched run with its floor timed: the stacked solves and factorizations and the
    step kernel's launches (wrapped for this run only), against the run's CPU time and
    the last repeat's unbatched one."""
    from pse_taichi.core import blocks, step_kernel

    spent = {"solve": 0.0, "factorize": 0.0, "step launches": 0.0}
    calls = dict.fromkeys(spent, 0)
    clock = time.process_time

    def timed(name, f):
        def run(*a):
            t0 = clock()
            try:
                return f(*a)
            finally:
                spent[name] += clock() - t0
                calls[name] += 1
        return run

    solves = {cls: cls.solve for cls in (blocks.BlockLU, blocks.DenseBlockLU)}
    factorize, init = blocks.BlockNewton.factorize, step_kernel.StepKernel.__init__

    def kernel_init(self, *a, **k):
        init(self, *a, **k)
        self.launch = timed("step launches", self.launch)

    for cls, solve in solves.items():
        cls.solve = timed("solve", solve)
    blocks.BlockNewton.factorize = timed("factorize", factorize)
    step_kernel.StepKernel.__init__ = kernel_init
    try:
        c0 = clock()
        batched()
        total = clock() - c0
    finally:
        for cls, solve in solves.items():
            cls.solve = solve
        blocks.BlockNewton.factorize, step_kernel.StepKernel.__init__ = factorize, init
    floor = sum(spent.values())
    print(f"floor of the batched run (process time; {total:.3f} s in all, timers included):")
    for name, s in spent.items():
        print(f"  {name:14s} {s:8.3f} s  {calls[name]:7d} calls  {100 * s / total:5.1f} %")
    print(f"  floor {floor:.3f} s = {100 * floor / total:.1f} % of the batched run; the unbatched side's "
          f"{cpu['unbatched']:.3f} s over it: at most {cpu['unbatched'] / floor:.2f}x however little the rest costs")


if __name__ == "__main__":
    sys.exit(main())
