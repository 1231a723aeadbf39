"""Every preset's outputs, diagnostics, events and step counts over a span, saved or
compared bit for bit: the check that a change of code structure left the numbers alone.

    python benchmarks/fingerprint.py --t-end 3000 --save before.npz
    python benchmarks/fingerprint.py --t-end 3000 --compare before.npz

``--compare`` prints, per preset, the largest absolute difference of any output or
diagnostic, the largest difference relative to the series' largest magnitude, and
whether the events and step statistics are identical; it exits 1 if any preset differs
by more than ``--rtol`` (default 0: bit for bit) or in its events and statistics.
Outputs derived from a state by another summation order differ at round-off
(``--rtol 1e-13``) while the trajectory is the same.
"""
from __future__ import annotations

import argparse
import json
import os
import sys

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")

import numpy as np  # noqa: E402

STAT_KEYS = ("steps", "newton_iterations", "factorizations", "retries", "rejected_steps")


def fingerprint(cases, t_end: float) -> dict[str, np.ndarray]:
    """{case/name: array} for every output and diagnostic, plus events and stats as JSON."""
    from pse_taichi.scenario import Scenario
    from pse_taichi.simulation import simulate

    out = {}
    for case in cases:
        res = simulate(Scenario.load(case), t_end=t_end)
        out[f"{case}/time"] = res.time
        for n in res.names:
            out[f"{case}/{n}"] = res.series[n]
        for n, v in res.diagnostics.items():
            out[f"{case}/diag:{n}"] = v
        meta = {"status": res.status, "events": [str(e) for e in res.events],
                "stats": {k: res.stats.get(k) for k in STAT_KEYS}}
        out[f"{case}/meta"] = np.array(json.dumps(meta))
    return out


def compare(new: dict, old: dict, cases, rtol: float = 0.0) -> bool:
    same = True
    for case in cases:
        keys = sorted(k for k in set(new) | set(old) if k.startswith(case + "/") and not k.endswith("/meta"))
        missing = [k for k in keys if k not in new or k not in old]
        worst = rel = 0.0
        for k in keys:
            if k in missing:
                continue
            a, b = np.asarray(new[k], float), np.asarray(old[k], float)
            if a.shape != b.shape:
                missing.append(k)
                continue
            diff = np.abs(a - b)
            both_nan = np.isnan(a) & np.isnan(b)
            diff[both_nan] = 0.0
            worst = max(worst, float(np.nanmax(diff, initial=0.0)) if diff.size else 0.0)
            scale = float(np.nanmax(np.abs(b), initial=0.0)) if b.size else 0.0
            if scale > 0:
                rel = max(rel, float(np.nanmax(diff, initial=0.0)) / scale)
            if np.isnan(diff).any():
                worst = rel = np.inf
        meta_same = str(new[f"{case}/meta"]) == str(old[f"{case}/meta"])
        ok = (worst == 0.0 if rtol == 0.0 else rel <= rtol) and not missing and meta_same
        same &= ok
        word = "identical" if worst == 0.0 and ok else ("within rtol" if ok else "DIFFERS")
        print(f"{case:7s} {word}: max |diff| {worst:.3g}, relative {rel:.3g}, "
              f"events+stats {'same' if meta_same else 'differ'}"
              + (f", names differ: {missing[:4]}" if missing else ""))
    return same


def main(argv=None) -> int:
    from pse_taichi.scenario import list_cases

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--t-end", type=float, default=3000.0, help="simulated span per preset, s")
    p.add_argument("--cases", nargs="*", help="presets (default: all)")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--save", metavar="FILE.npz")
    g.add_argument("--compare", metavar="FILE.npz")
    p.add_argument("--rtol", type=float, default=0.0,
                   help="with --compare: allowed difference relative to each series' largest magnitude (default 0)")
    a = p.parse_args(argv)
    cases = a.cases or list(list_cases())
    new = fingerprint(cases, a.t_end)
    if a.save:
        np.savez_compressed(a.save, **new)
        print(f"wrote {a.save}: {len(cases)} presets over {a.t_end:g} s")
        return 0
    with np.load(a.compare) as f:
        old = dict(f)
    return 0 if compare(new, old, cases, a.rtol) else 1


if __name__ == "__main__":
    sys.exit(main())
