"""The documents' numbers, each read from its document and made again by its command.

    python docs/check_numbers.py --list              # every registered number, its document and command
    python docs/check_numbers.py --check             # the cheap ones (seconds)
    python docs/check_numbers.py --check --all       # and the long ones (full transfers, ensembles; minutes)
    python docs/check_numbers.py --check --only cases-A-G

A registered number is found in its document by a pattern (so an edit of the text that
drops it fails the check as much as a change of the code that moves it) and compared
with a fresh run in the way its kind allows:

- ``digits``: a quantity of the physics that every correct rounding gives to the digits
  shown (fixed-mesh libration, separations, contact of D): within one unit of the last
  digit shown, which is what two roundings on either side of a printed digit can differ by;
- ``round-off``: a difference that is itself rounding (small steps agreeing to 1e-13):
  the documented bound must hold and the shown value must be of the same order
  (within 10x either way), since another machine rounds otherwise;
- ``count``: contacts k of N of a chaotic ensemble: the fresh count must be consistent
  with the documented one (Fisher's exact test, two-sided p >= 0.01), never equal to it.

Exit status 1 if any check fails, 2 if a document no longer holds a registered number.
tests/cli/test_numbers.py runs the cheap checks in the default suite and all of them in
the slow one.
"""
from __future__ import annotations

import argparse
import math
import os
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


@dataclass(frozen=True)
class Number:
    """One group of numbers in a document: ``pattern`` (a regex whose groups are the
    numbers, in order) found in ``doc``; ``compute()`` gives the fresh values in the same
    order; ``kind`` says how they are compared (module docstring)."""
    name: str
    doc: str
    command: str
    pattern: str
    compute: Callable[[], list[float]]
    kind: str = "digits"
    slow: bool = False
    bound: float | None = None     # round-off: the documented bound the value must stay below


class Missing(Exception):
    """A document no longer holds a registered number."""


def shown(entry: Number) -> list[str]:
    """The numbers as the document shows them (strings, in pattern order)."""
    text = (ROOT / entry.doc).read_text()
    m = re.search(entry.pattern, text, re.MULTILINE)
    if m is None:
        raise Missing(f"{entry.doc}: {entry.name}: no text matches {entry.pattern!r}")
    return [g.replace(" ", "").replace("\u2009", "") for g in m.groups()]


def _last_digit(text: str) -> float:
    """One unit of the last digit of a decimal shown as ``text`` (8.08 -> 0.01, 2065 -> 1)."""
    mant = text.lower().split("e")[0]
    exp = int(text.lower().split("e")[1]) if "e" in text.lower() else 0
    decimals = len(mant.split(".")[1]) if "." in mant else 0
    return 10.0 ** (exp - decimals)


def compare(entry: Number, texts: list[str], fresh: list[float]) -> list[str]:
    """The failures of one entry (empty when it holds), each naming the value."""
    bad = []
    if entry.kind == "count":
        from scipy.stats import fisher_exact

        for i in range(0, len(texts), 2):
            k, n = int(texts[i]), int(texts[i + 1])
            k2, n2 = int(fresh[i]), int(fresh[i + 1])
            p = fisher_exact([[k, n - k], [k2, n2 - k2]]).pvalue
            if p < 0.01:
                bad.append(f"{k}/{n} documented, {k2}/{n2} now: Fisher p = {p:.3g} < 0.01")
        return bad
    for text, value in zip(texts, fresh, strict=True):
        if text in ("–", "-"):
            if not math.isnan(value):
                bad.append(f"documented none, now {value:g}")
            continue
        doc_value = float(text)
        if entry.kind == "round-off":
            if entry.bound is not None and not value < entry.bound:
                bad.append(f"{value:.3g} is not below the documented bound {entry.bound:g}")
            if not (doc_value / 10 <= value <= doc_value * 10):
                bad.append(f"documented {text}, now {value:.3g}: not of the same order")
        elif not abs(value - doc_value) <= _last_digit(text) * 1.0000001:
            bad.append(f"documented {text}, now {value:.6g} (more than one unit of the last digit)")
    return bad


# ----- the computations -----------------------------------------------------------
def _cases(cases: str) -> Callable[[], list[float]]:
    def run() -> list[float]:
        from pse_taichi.analysis.studies import cases_table

        out = []
        for row in cases_table(tuple(cases)):
            out += [row["final_alpha_deg"], row["peak_alpha_deg"], row["min_separation_km"], row["contact_time_s"]]
        return out
    return run


def _single_orbit_readings() -> list[float]:
    from pse_taichi.analysis.studies import cases_table

    radius = cases_table(("single",))[0]["peak_alpha_deg"]
    altitude = cases_table(("single",), overrides={"orbit.radius": 49542137.0})[0]["peak_alpha_deg"]
    return [radius, altitude]


def _small_steps() -> list[float]:
    import numpy as np

    from pse_taichi import Scenario, simulate

    r = [simulate(Scenario.load("C").with_overrides({"solver.t_end": 5.0, "solver.output_interval": 0.1,
                                                     "solver.dt": dt})) for dt in (0.001, 0.0005)]
    return [max(float(np.max(np.abs(r[0][n] - r[1][n]))) for n in r[0].names if ".alpha[" in n)]


def _c_accuracy() -> list[float]:
    from pse_taichi import Scenario, simulate
    from pse_taichi.analysis.studies import alpha_error

    preset, fine = (simulate(Scenario.load("C").with_overrides({"solver.dt": dt})) for dt in (0.5, 0.125))
    return [alpha_error(preset, fine)]


def _contacts(source: str, members: int, dts: tuple, seed: int) -> Callable[[], list[float]]:
    """Contacts k and members n at each of ``dts`` (s) of an ensemble of ``source``
    (pse study ensemble, 1 um nudges of ``seed``), in the order of ``dts``."""
    def run() -> list[float]:
        from pse_taichi.analysis.ensemble import run_ensemble

        ens = run_ensemble(source, members=members, eps=1e-6, dts=dts, seed=seed, jobs=2, echo=lambda *_: None)
        out = []
        for dt in dts:
            runs = ens.runs[dt]
            out += [sum(1 for m in runs if not math.isnan(m["contact_time"])), len(runs)]
        return out
    return run


def _chord_residuals(example: str, constant_speed: bool = True) -> Callable[[], list[float]]:
    """The chord's residual libration (deg) at dt 0.5 s of case single at constant speed
    (``constant_speed``) and of ``examples/<example>.toml`` (where every drive is at rest),
    as benchmarks/design_check.py measures it."""
    def run() -> list[float]:
        from pse_taichi.analysis.design import evaluate_run
        from pse_taichi.analysis.metrics import settle_time
        from pse_taichi.scenario import Scenario

        out = []
        for name in ("single",) * constant_speed + (str(ROOT / "examples" / f"{example}.toml"),):
            sc = Scenario.load(name).with_overrides({"solver.dt": 0.5})
            dto = sc.solver.output_interval
            r = evaluate_run({"toml": sc.to_toml(), "t_end": max(settle_time(sc), dto) + 2 * dto, "nudge": None})
            out.append(math.degrees(r["residual"]))
        return out
    return run


def _case_row(case: str) -> str:
    cell = r"\s*([0-9.]+|–)\s*"
    return rf"^\| {case}(?: \([^)]*\))? \|{cell}\|{cell}\|{cell}\|{cell}\|"


NUMBERS = [
    Number("cases-A-G", "docs/validation.md", "pse study cases --cases A,B,C,D,E,F,G",
           "".join(rf"{_case_row(c)}[^\n]*\n" for c in "ABCDEFG"),
           _cases("ABCDEFG"), slow=True),
    Number("orbit-reading", "README.md", "pse study cases --cases single (and --set orbit.radius=49542137)",
           r"peak \|alpha\| falls from ([0-9.]+)° to ([0-9.]+)°", _single_orbit_readings),
    Number("small-steps", "docs/validation.md", "the Python block of section 2 (C over 5 s at dt 0.001 and 0.0005 s)",
           r"differs by ([0-9.e-]+) rad\s+in alpha", _small_steps, kind="round-off", bound=1e-11),
    Number("C-accuracy", "docs/validation.md", "python benchmarks/bench.py --only main,settings (gα 0.5 s against 0.125 s)",
           r"\*\*the preset's accuracy is ([0-9.e-]+) rad\*\*", _c_accuracy, slow=True),
    Number("reel-design", "docs/design.md",
           "python benchmarks/design_check.py single examples/single-reel-designed.toml --dts 0.5",
           r"^\| single, no reel \(0\.5 s\) \| [0-9.]+ \| ([0-9.]+) \|[^\n]*\n(?:[^\n]*\n){2}"
           r"\| designed reel \(0\.5 s\) \| [0-9.]+ \| ([0-9.]+) \|", _chord_residuals("single-reel-designed")),
    Number("reel-robust", "docs/design.md",
           "python benchmarks/design_check.py single examples/single-reel-robust.toml --dts 0.5",
           r"^\| robust reel \(0\.5 s\) \| [0-9.]+ \| ([0-9.]+) \|", _chord_residuals("single-reel-robust", False)),
    Number("reel-feedback", "docs/design.md",
           "python benchmarks/design_check.py single examples/single-reel-feedback.toml --dts 0.5",
           r"^\| feedback reel \(0\.5 s\) \| [0-9.]+ \| ([0-9.]+) \|", _chord_residuals("single-reel-feedback", False)),
    Number("single-design", "docs/design.md",
           "python benchmarks/design_check.py single examples/single-designed.toml --dts 0.5",
           r"^\| constant 50 m/s, instantaneous \| 0\.5 \| ([0-9.]+) \|[^\n]*\n(?:[^\n]*\n){4}"
           r"\| \*\*designed within 1\.75x\*\*, 16 members \([^)]*\) \| 0\.5 \| ([0-9.]+) \|",
           _chord_residuals("single-designed")),
    *(Number(f"{n}-design-contacts", "docs/design.md",
             f"pse study ensemble examples/{n}-designed.toml --members 64 --seed 1 --dts 0.5,0.25 --workers 2",
             rf"^\| {n} designed: [^|]*\| 0\.5 \| \*\*(\d+)/(\d+)\*\*[^\n]*\n\| {n} designed \| 0\.25 \| \*\*(\d+)/(\d+)\*\*",
             _contacts(str(ROOT / "examples" / f"{n}-designed.toml"), 64, (0.5, 0.25), 1), kind="count", slow=True)
      for n in ("J", "L")),
    Number("J-contacts", "docs/validation.md", "pse study ensemble J --members 16 --dts 0.25,0.5 --workers 2",
           r"^\s*\| 0\.25 \| (\d+)/(\d+) [^\n]*\n\s*\| \*\*0\.5\*\* \| (\d+)/(\d+) ", _contacts("J", 16, (0.25, 0.5), 0),
           kind="count", slow=True),
]


def run(entries: list[Number], out=sys.stdout) -> int:
    """Check ``entries``; print a line each; 0 if all hold, 1 if a value moved, 2 if a
    document lost a number."""
    status = 0
    for e in entries:
        try:
            texts = shown(e)
        except Missing as exc:
            print(f"MISSING {exc}", file=out)
            status = 2
            continue
        t0 = time.perf_counter()
        fresh = e.compute()
        bad = compare(e, texts, fresh)
        verdict = "ok  " if not bad else "FAIL"
        print(f"{verdict} {e.name} ({e.doc}; {e.command}; {e.kind}; {time.perf_counter() - t0:.0f} s): "
              f"documented {', '.join(texts)}; now {', '.join(f'{v:.4g}' for v in fresh)}", file=out)
        for b in bad:
            print(f"     {b}", file=out)
        if bad and status == 0:
            status = 1
    return status


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="rerun the numbers and compare them with the documents")
    ap.add_argument("--all", action="store_true", help="with --check: the long ones too")
    ap.add_argument("--only", action="append", metavar="NAME", help="only these entries (repeatable)")
    ap.add_argument("--list", action="store_true", help="list the registered numbers")
    a = ap.parse_args(argv)
    names = {e.name for e in NUMBERS}
    for n in a.only or []:
        if n not in names:
            print(f"check_numbers.py: error: --only {n}: no such entry (there are {', '.join(sorted(names))})", file=sys.stderr)
            return 2
    chosen = [e for e in NUMBERS if (not a.only or e.name in a.only) and (a.all or a.only or not e.slow)]
    if a.list or not a.check:
        for e in NUMBERS:
            print(f"{e.name:16s} {e.doc:22s} {e.kind:9s} {'slow' if e.slow else 'fast'}  {e.command}")
        return 0
    return run(chosen)


if __name__ == "__main__":
    sys.exit(main())
