"""The numbers of a change that should keep them: libration angles of full transfers and every
preset's fingerprint, saved from one commit and compared from another within tolerances.

    python benchmarks/same_numbers.py --save base.npz                 # at the old commit
    python benchmarks/same_numbers.py --compare base.npz              # at the new one
    python benchmarks/same_numbers.py --compare base.npz --fingerprint fp.npz   # also the presets

The runs: cases C and D over the whole transfer (their preset t_end) and J up to 1000 s
(it is chaotic after, README *Accuracy and speed*).  ``--compare`` prints the largest
|alpha - alpha_saved| of each (rad, over all ``tether[j].alpha[i]`` series and output
times) and fails (exit 1) above ``--tol`` (1e-10 rad).  ``--fingerprint`` compares every
preset with a file of ``benchmarks/fingerprint.py --save`` (same span, ``--t-end``): the
largest alpha difference and the largest difference of any output or diagnostic relative
to that series' largest magnitude, and whether the events and step counts are the same
(a reordered floating-point sum may move a Newton iteration or a factorization).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

RUNS = (("C", None), ("D", None), ("J", 1000.0))   # (case, t_end; None: the preset's)
TOL = 1e-10


def alpha_runs() -> dict[str, np.ndarray]:
    from pse_taichi.scenario import Scenario
    from pse_taichi.simulation import simulate

    out = {}
    for case, t_end in RUNS:
        res = simulate(Scenario.load(case), t_end=t_end)
        out[f"{case}/time"] = res.time
        for n in res.names:
            if ".alpha[" in n:
                out[f"{case}/{n}"] = res.series[n]
    return out


def compare_alpha(new: dict, old: dict, tol: float) -> bool:
    ok = True
    for case, t_end in RUNS:
        keys = [k for k in old if k.startswith(case + "/") and ".alpha[" in k]
        if not np.array_equal(new[f"{case}/time"], old[f"{case}/time"]) or set(keys) != {
                k for k in new if k.startswith(case + "/") and ".alpha[" in k}:
            print(f"{case}: output times or names differ")
            ok = False
            continue
        worst = max(float(np.max(np.abs(new[k] - old[k]))) for k in keys)
        span = f"{old[f'{case}/time'][-1]:g} s"
        good = worst <= tol
        ok &= good
        print(f"{case} over {span:>8s}: max |dalpha| {worst:.3e} rad ({'within' if good else 'ABOVE'} {tol:g})")
    return ok


def compare_fingerprint(path: str, t_end: float) -> None:
    from fingerprint import fingerprint  # benchmarks/fingerprint.py

    with np.load(path) as f:
        old = dict(f)
    cases = sorted({k.split("/")[0] for k in old})
    new = fingerprint(cases, t_end)
    print(f"fingerprint against {path} ({t_end:g} s): max |dalpha| rad, max |diff| / max |series| of any "
          "output or diagnostic, events and step counts")
    for case in cases:
        meta_new, meta_old = json.loads(str(new[f"{case}/meta"])), json.loads(str(old[f"{case}/meta"]))
        keys = [k for k in old if k.startswith(case + "/") and not k.endswith("/meta")]
        da, rel, worst_key = 0.0, 0.0, ""
        for k in keys:
            a, b = np.asarray(new[k], float), np.asarray(old[k], float)
            if a.shape != b.shape:
                rel, worst_key = np.inf, k + " (shape)"
                continue
            d = np.abs(a - b)
            d[np.isnan(a) & np.isnan(b)] = 0.0
            if ".alpha[" in k:
                da = max(da, float(np.max(d)))
            scale = float(np.nanmax(np.abs(b))) if b.size else 0.0
            r = float(np.max(d)) / scale if scale > 0 else float(np.max(d))
            if r > rel:
                rel, worst_key = r, k.split("/", 1)[1]
        events = "same" if meta_new["events"] == meta_old["events"] else "differ"
        stats = {k: (meta_old["stats"][k], meta_new["stats"][k]) for k in meta_old["stats"]
                 if meta_old["stats"][k] != meta_new["stats"][k]}
        print(f"{case:7s} alpha {da:.2e}  rel {rel:.2e} ({worst_key or '-'})  events {events}  "
              f"stats {'same' if not stats else stats}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--save", metavar="FILE.npz")
    g.add_argument("--compare", metavar="FILE.npz")
    p.add_argument("--tol", type=float, default=TOL, help="rad (default 1e-10)")
    p.add_argument("--fingerprint", metavar="FP.npz", help="also compare every preset with this fingerprint")
    p.add_argument("--t-end", type=float, default=3000.0, help="span of the fingerprint file, s")
    a = p.parse_args(argv)
    if a.save:
        np.savez_compressed(a.save, **alpha_runs())
        print(f"wrote {a.save}")
        return 0
    with np.load(a.compare) as f:
        old = dict(f)
    ok = compare_alpha(alpha_runs(), old, a.tol)
    if a.fingerprint:
        compare_fingerprint(a.fingerprint, a.t_end)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
