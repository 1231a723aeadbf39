"""The one table of output names (SPEC 5): what each output is, its unit, how it is numbered.

Every place that names, reads or describes an output (the API's ``Result``, the CSV
and NPZ files, the plots, the FMU's variables) takes it from here, so a name is built
in one place and never re-parsed by substring.

Numbering: tethers ``j = 1..m`` from the trailing side (-X_o) to the leading side;
climbers ``k = 1..`` per tether from the top (the main satellite) down, i.e. in order
of their material coordinate p at the start, which the schedules keep (climbers never
pass each other); libration lines ``i = 1..w+1`` per tether, line 1 from the main
satellite to the first climber, line w+1 from the last climber to the sub-satellite.
The chord of tether j runs from its main satellite to its sub-satellite, past the climbers:
its angles (``pitch``, ``roll``) are the tether's rigid-body libration, which a climber's
swing between the two lines around it leaves alone.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass


@dataclass(frozen=True)
class Quantity:
    """One kind of output: its name pattern, SI unit, display unit, range and meaning."""
    kind: str                  # key of OUTPUTS
    pattern: str               # the name with {j} (tether), {i} (line), {k} (climber)
    unit: str | None           # SI unit as the FMU's unit definitions name it
    display_unit: str | None   # e.g. 'deg' for angles
    vmin: float | None
    vmax: float | None
    description: str


OUTPUTS: dict[str, Quantity] = {q.kind: q for q in (
    Quantity("alpha", "tether[{j}].alpha[{i}]", "rad", "deg", -math.pi / 2, math.pi / 2,
             "in-plane libration angle of line i of tether j (paper eq. 7)"),
    Quantity("beta", "tether[{j}].beta[{i}]", "rad", "deg", -math.pi / 2, math.pi / 2,
             "out-of-plane libration angle of line i of tether j (paper eq. 7)"),
    Quantity("pitch", "tether[{j}].pitch", "rad", "deg", -math.pi / 2, math.pi / 2,
             "in-plane libration angle of the chord main satellite - sub-satellite of tether j "
             "(paper eq. 7): the tether's rigid-body libration"),
    Quantity("roll", "tether[{j}].roll", "rad", "deg", -math.pi / 2, math.pi / 2,
             "out-of-plane libration angle of the chord main satellite - sub-satellite of tether j (paper eq. 7)"),
    Quantity("position", "tether[{j}].climber[{k}].position", "m", None, 0.0, None,
             "climber position: material coordinate p (unstretched arc length from the main satellite)"),
    Quantity("tension_top", "tether[{j}].tension_top", "N", None, 0.0, None,
             "tension in the element at the main satellite"),
    Quantity("tension_bottom", "tether[{j}].tension_bottom", "N", None, 0.0, None,
             "tension in the element at the sub-satellite"),
    Quantity("length", "tether[{j}].length", "m", None, 0.0, None,
             "free (unstretched) length p_N - p_0 of tether j, which its reel changes (an output of the tethers "
             "with a [[reel]])"),
    Quantity("separation", "separation[{j}]", "m", None, 0.0, None,
             "minimum distance between tether j and tether j+1 (segment to segment)"),
    Quantity("separation_min", "separation_min", "m", None, 0.0, None,
             "minimum separation of adjacent tethers over the steps since the last output"),
    Quantity("contact", "contact", None, None, None, None,
             "true once two adjacent tethers have come closer than the contact distance"),
)}

INPUT_SPEED = Quantity("speed", "tether[{j}].climber[{k}].speed", "m/s", None, None, None,
                       "climber speed along the tether, positive upward (toward the main satellite)")
# the FMU's inputs of the reels (one per end of a tether with a [[reel]] there)
INPUT_REEL_RATES: dict[str, Quantity] = {q.kind: q for q in (
    Quantity(f"reel_rate_{end}", f"tether[{{j}}].reel_rate_{end}", "m/s", None, None, None,
             f"rate of the reel at the {where} of tether j: unstretched length paid out per second "
             "(negative: reeled in)")
    for end, where in (("top", "main satellite"), ("bottom", "sub-satellite")))}
INPUTS: dict[str, Quantity] = {INPUT_SPEED.kind: INPUT_SPEED, **INPUT_REEL_RATES}


def quantity(kind: str) -> Quantity:
    """The :class:`Quantity` of an output or input ``kind``."""
    return OUTPUTS[kind] if kind in OUTPUTS else INPUTS[kind]


@dataclass(frozen=True)
class OutputName:
    """A parsed output name: its kind and numbers (1-based; None where not numbered)."""
    kind: str
    tether: int | None = None
    line: int | None = None
    climber: int | None = None

    @property
    def quantity(self) -> Quantity:
        return quantity(self.kind)

    def __str__(self) -> str:
        return name(self.kind, self.tether, self.line, self.climber)


def name(kind: str, tether: int | None = None, line: int | None = None, climber: int | None = None) -> str:
    """The output (or input) name of ``kind`` for tether j, line i or climber k (1-based)."""
    q = quantity(kind)
    return q.pattern.format(j=tether, i=line, k=climber)


def _regex(q: Quantity) -> re.Pattern:
    text = re.escape(q.pattern)
    for field in ("j", "i", "k"):
        text = text.replace(re.escape("{" + field + "}"), rf"(?P<{field}>\d+)")
    return re.compile(text + "$")


_PARSERS = [(q, _regex(q)) for q in (*OUTPUTS.values(), *INPUTS.values())]


def parse(text: str) -> OutputName | None:
    """The :class:`OutputName` of an output (or input) name, None if it is none."""
    for q, rx in _PARSERS:
        m = rx.match(text)
        if m:
            g = {k: int(v) for k, v in m.groupdict().items()}
            return OutputName(q.kind, g.get("j"), g.get("i"), g.get("k"))
    return None


def of_kind(names, kind: str) -> list[str]:
    """The names in ``names`` that are outputs of ``kind`` (order kept)."""
    out = []
    for n in names:
        p = parse(n)
        if p is not None and p.kind == kind:
            out.append(n)
    return out


def tether_names(lines_per_tether: list[int], reeled=()) -> list[list[str]]:
    """Per tether (in order), its output names in the order of a result's columns: alpha
    of each line, beta of each line, pitch and roll of the chord, each climber's position,
    top and bottom tension, and for the tethers ``reeled`` (0-based) the free length."""
    out = []
    for j, nl in enumerate(lines_per_tether, start=1):
        out.append([name("alpha", j, i) for i in range(1, nl + 1)]
                   + [name("beta", j, i) for i in range(1, nl + 1)]
                   + [name("pitch", j), name("roll", j)]
                   + [name("position", j, climber=k) for k in range(1, nl)]
                   + [name("tension_top", j), name("tension_bottom", j)]
                   + ([name("length", j)] if j - 1 in reeled else []))
    return out


def result_names(lines_per_tether: list[int], reeled=()) -> list[str]:
    """All output names of a model whose tethers have these numbers of libration lines
    (climbers + 1 each) and reels on the tethers ``reeled`` (0-based), in the order of the
    CSV columns after ``time``."""
    m = len(lines_per_tether)
    return ([n for names in tether_names(lines_per_tether, reeled) for n in names]
            + [name("separation", j) for j in range(1, m)] + [name("separation_min"), name("contact")])


def unit(text: str) -> str | None:
    """SI unit of an output or input name (None for Booleans and unknown names)."""
    p = parse(text)
    return None if p is None else p.quantity.unit


def description(text: str) -> str:
    """One-line meaning of an output name, with its unit."""
    p = parse(text)
    if p is None:
        return text
    q = p.quantity
    return q.description + (f", {q.unit}" if q.unit else "")


def climber_numbering(climber_tether, climber_start) -> list[tuple[int, int]]:
    """(j, k), both 1-based, of each climber in scenario order: tether j, k-th from the top.

    ``climber_tether`` is 0-based per climber, ``climber_start`` the initial p (m)."""
    out = [None] * len(climber_tether)
    for j in sorted(set(climber_tether)):
        mine = sorted((i for i, t in enumerate(climber_tether) if t == j), key=lambda i: climber_start[i])
        for k, i in enumerate(mine, start=1):
            out[i] = (j + 1, k)
    return out


def markdown_table() -> str:
    """The outputs as a Markdown table (README / docs)."""
    rows = ["| name | unit | meaning |", "|---|---|---|"]
    for q in (*OUTPUTS.values(), INPUT_SPEED):
        u = q.unit or "Boolean"
        if q.display_unit:
            u += f" (shown in {q.display_unit})"
        rows.append(f"| `{q.pattern.format(j='j', i='i', k='k')}` | {u} | {q.description} |")
    return "\n".join(rows)
