"""``pse design --search de|cmaes|tpe`` on the same budget of candidates: the best score
(the objectives scaled by the scenario as given; lower is better) after 25, 50 and 100 %
of the budget, per method and seed, with the simulations run (a candidate that cannot be
built runs none) and the best schedule.  Serial: every simulation in this process; a run
that raises counts as a failed run (an infeasible candidate) and is listed at the end.

Problem 1 (single tether, 6 variables, the chord's residual libration; ~0.5 s a run):
popsize 4 (24 candidates a generation), 11 generations after the first: 288 candidates.
Problem 2 (case J, moving mesh, two accelerations, residual + time, 4 members; ~2.5 s a
run): popsize 2 (5 a generation), 2 generations after the first: 15 candidates, 60 runs.

    python benchmarks/design_search.py                  # both problems, seeds 0,1,2 / 0
    python benchmarks/design_search.py --problem 1 --seeds 0 --methods de,cmaes
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")

# name: (make_problem arguments, popsize, maxiter, default seeds)
PROBLEMS = {
    "1": (dict(scenario="single", dt=4.0, objectives=["residual"], max_time=28000.0, max_accel=0.08,
               vary=["climber.1.speed=40:100", "climber.1.accel=0.005:0.08", "climber.1.decel=0.005:0.08",
                     "climber.1.reverse_at=0:20000", "climber.1.reverse_for=0:20000",
                     "climber.1.reverse_speed=-40:100"]), 4, 11, "0,1,2"),
    "2": (dict(scenario="J", objectives=["residual", "time"], min_separation=2000.0, members=4, max_time=20000.0,
               vary=["climber.1.accel=0.02:0.1", "climber.2.accel=0.02:0.1"]), 2, 2, "0"),
}


def best_after(scores: list[float], k: int) -> float:
    return min(scores[:max(k, 1)])


RAISED = []


def _failed() -> dict:
    nan = float("nan")
    return {"status": "failed", "contact_time": nan, "min_separation": nan, "peak_alpha": nan, "residual": nan,
            "climber_residual": nan, "swing": nan, "steps": 0, "wall": 0.0}


def guarded(fn):
    """``fn`` (``evaluate_run`` of a task, or ``evaluate_batch`` of a list of them), with a
    run that raises (a simulator error) counted as failed runs, an infeasible candidate, so
    that one candidate does not end the comparison."""
    def run(item):
        try:
            return fn(item)
        except Exception as exc:  # noqa: BLE001 -- any simulator error; listed at the end
            RAISED.append(f"{type(exc).__name__}: {exc}"[:120])
            return [_failed() for _ in item] if isinstance(item, list) else _failed()
    return run


def serial(fn, items):
    return map(guarded(fn), items)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--problem", default="1,2", help="comma-separated: 1, 2 (default both)")
    p.add_argument("--seeds", help="comma-separated seeds (default 0,1,2 for problem 1, 0 for problem 2)")
    p.add_argument("--methods", default="de,cmaes,tpe")
    a = p.parse_args()
    import warnings

    from pse_taichi.analysis import design as dz

    warnings.filterwarnings("ignore", ".*energy balance is off", RuntimeWarning)
    t_all = time.perf_counter()
    for name in a.problem.split(","):
        kw, popsize, maxiter, seeds = PROBLEMS[name]
        print(f"problem {name}: pse design {kw['scenario']} popsize {popsize}, maxiter {maxiter}")
        print(f"{'method':>6s} {'seed':>4s} {'cands':>5s} {'sims':>5s} {'best@25%':>9s} {'best@50%':>9s} "
              f"{'best@100%':>9s} {'wall s':>7s}  best x")
        for seed in [int(s) for s in (a.seeds or seeds).split(",")]:
            for method in a.methods.split(","):
                prob = dz.make_problem(seed=seed, **kw)
                t0 = time.perf_counter()
                raised = len(RAISED)
                d = dz.run_design(prob, serial, popsize=popsize, maxiter=maxiter, tol=0.0, search=method)
                wall = time.perf_counter() - t0
                scores = [r["score"] for r in d.candidates]
                n = len(scores)
                b = [best_after(scores, round(f * n)) for f in (0.25, 0.5, 1.0)]
                x = ",".join(f"{v:.4g}" for v in d.best["x"])
                print(f"{method:>6s} {seed:4d} {n:5d} {d.simulations:5d} {b[0]:9.4g} {b[1]:9.4g} {b[2]:9.4g} "
                      f"{wall:7.0f}  {x}" + (f"  ({len(RAISED) - raised} runs raised)" if len(RAISED) > raised else ""),
                      flush=True)
    print(f"total wall {time.perf_counter() - t_all:.0f} s")
    for text in sorted(set(RAISED)):
        print(f"a run raised {RAISED.count(text)} times: {text}")


if __name__ == "__main__":
    main()
