"""PNG figures of a run, like the paper's: libration angles (of the lines and of the
tethers' chords), tensions, geometric configuration.

Headless: every figure is a :class:`matplotlib.figure.Figure` rendered by the Agg canvas
(no pyplot, no GUI backend, no global figure registry), dropped after saving.

    >>> from pse_taichi import Scenario, simulate
    >>> from pse_taichi.plotting import plot_result
    >>> res = simulate(Scenario.load("C"))
    >>> ref = simulate(Scenario.load("single"))
    >>> plot_result(res, "results/C", compare=ref)

Conventions (SPEC 3): angles are stored in rad and shown in deg; the orbital frame has
its origin at the PSE centre of mass, X_o along-track, Z_o radial outward; line i of
tether j joins the i-th and (i+1)-th mass point counted from the main satellite.

Reading rules shared by all figures of one call:
- one time unit for the whole set, chosen from the run's length (:func:`time_unit`);
- every scale factor sits in the axis label ("energy (MJ)", "drift (10⁻¹²)"); tick
  labels are plain numbers, never an offset or a "1e7" above the axis;
- a planar run (every |beta| below :data:`PLANAR_BETA` rad) gets no beta figure: one
  line of text on the alpha figure says so and gives the largest |beta|;
- a compare run is paired by meaning, not by index (:func:`pair_lines`): tether j with
  tether j (every tether with tether 1 of a single-tether run), and libration line with
  the line of that tether that joins the same kind of end points.

Output names (SPEC 5) are read by one function, :func:`parse_output_name`.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from . import outputs
from .core.observables import along_track_gap_range, orbital_frame

__all__ = ["plot_result", "figures", "plot_compare_alpha", "plot_geometry", "plot_ensemble",
           "parse_output_name", "line_ends", "pair_lines", "time_unit", "new_figure", "save_figure", "PLANAR_BETA"]

DPI = 100
PLANAR_BETA = 1e-9          # rad: below this on every line a run counts as planar
_COLORS = ["C0", "C1", "C2", "C3", "C4", "C5", "C6", "C7", "C8", "C9"]


# ----- output names (SPEC 5) --------------------------------------------------------
class OutputName(NamedTuple):
    """A parsed output name: quantity, 1-based tether (or adjacent pair) and index."""
    quantity: str            # alpha, beta, pitch, roll, climber_position, tension_top,
                             # tension_bottom, separation, separation_min, contact
    tether: int | None = None
    index: int | None = None


def parse_output_name(name: str) -> OutputName | None:
    """``tether[2].alpha[3]`` -> OutputName('alpha', 2, 3); None for a name outside SPEC 5
    (read with the output table, :func:`pse_taichi.outputs.parse`)."""
    p = outputs.parse(name)
    if p is None or p.kind not in outputs.OUTPUTS:
        return None
    kind = "climber_position" if p.kind == "position" else p.kind
    return OutputName(kind, p.tether, p.line if p.line is not None else p.climber)


def _libration_lines(result, kind: str) -> dict[int, list[int]]:
    """{tether: [line indices]} for the alpha or beta outputs of a result."""
    out: dict[int, list[int]] = {}
    for name in result.names:
        p = parse_output_name(name)
        if p is not None and p.quantity == kind:
            out.setdefault(p.tether, []).append(p.index)
    return {j: sorted(v) for j, v in sorted(out.items())}


# ----- what a libration line joins, and the pairing of two runs' lines ---------------
_END_TEXT = {"main": "main sat.", "climber": "climber", "sub": "sub-sat."}


def line_ends(i: int, n_lines: int) -> tuple[str, str]:
    """Kinds of the two end points of line i (1-based) of a tether with n_lines lines.

    Lines are counted from the main satellite (SPEC 3): line 1 starts at the main
    satellite, line n_lines ends at the sub-satellite, every other end is a climber.
    """
    if not 1 <= i <= n_lines:
        raise ValueError(f"line {i} of a tether with {n_lines} lines")
    return ("main" if i == 1 else "climber"), ("sub" if i == n_lines else "climber")


def _line_text(i: int, n_lines: int) -> str:
    a, b = line_ends(i, n_lines)
    return f"{_END_TEXT[a]}–{_END_TEXT[b]}"


def _line_key(i: int, n_lines: int) -> tuple:
    """Lines of two runs are the same line when their keys are equal.

    The end-point kinds, and for the climber-climber lines between them their place
    and their number, so that those pair only between tethers with as many climbers.
    """
    ends = line_ends(i, n_lines)
    return ends + ((i, n_lines) if ends == ("climber", "climber") else ())


def pair_lines(lines: list[int], other: list[int]) -> dict[int, int | None]:
    """{line of this tether: the line of the other tether joining the same kind of ends}.

    Rule: the top line (main satellite - first climber) pairs with the top line, the
    bottom line (last climber - sub-satellite) with the bottom line, a line from main
    satellite to sub-satellite (no climber) with its like; a middle line (climber -
    climber) pairs only with the same middle line of a tether with as many climbers,
    otherwise it stays unpaired (None).  Example: case L (3 lines) against J (2 lines):
    {1: 1, 2: None, 3: 2}.
    """
    n, m = len(lines), len(other)
    theirs = {_line_key(k + 1, m): line for k, line in enumerate(sorted(other))}
    return {line: theirs.get(_line_key(k + 1, n)) for k, line in enumerate(sorted(lines))}


def _n_tethers(result) -> int:
    return result.scenario.tether.count


def _compare_tether(result, compare, j: int) -> int | None:
    """Tether of ``compare`` matched with tether j of ``result``: tether 1 of a single tether."""
    if compare is None:
        return None
    nc = _n_tethers(compare)
    if nc == 1:
        return 1
    return j if j <= nc else None


# ----- time unit and scale factors ---------------------------------------------------
def time_unit(span: float) -> tuple[float, str]:
    """Seconds per displayed unit and its name, from a run's length in s.

    Up to 15 min: s; up to 3 h: min; longer: h.
    """
    if not math.isfinite(span) or span <= 900.0:
        return 1.0, "s"
    if span <= 3 * 3600.0:
        return 60.0, "min"
    return 3600.0, "h"


def _span(*results) -> float:
    return max((float(np.max(r.time)) for r in results if r is not None and len(r.time)), default=0.0)


_SI = {-9: "n", -6: "µ", -3: "m", 0: "", 3: "k", 6: "M", 9: "G", 12: "T"}


def _scale(values, unit: str) -> tuple[float, str]:
    """A factor to divide ``values`` (an array or a list of arrays of any lengths) by, and the
    unit text for the label: 'MJ', '10⁻¹²'.

    SI units get a prefix (up to 4 digits before the point are kept: 1773 N, not
    1.77 kN); degrees and pure numbers outside 0.01 .. 10^4 get a power of ten.
    """
    parts = values if isinstance(values, (list, tuple)) else [values]
    v = np.abs(np.concatenate([np.asarray(x, float).ravel() for x in parts] or [np.zeros(0)]))
    v = v[np.isfinite(v)]
    vmax = float(v.max()) if v.size else 0.0
    if vmax == 0.0:
        return 1.0, unit
    e = math.floor(math.log10(vmax))
    k3 = 3 * (e // 3)
    if e > 0 and e % 3 == 0:
        k3 -= 3
    if unit in ("N", "J", "m") and k3 in _SI:
        return 10.0 ** k3, _SI[k3] + unit
    if -2 <= e < 4:
        return 1.0, unit
    power = "10" + str(k3).translate(_SUP)
    return 10.0 ** k3, (f"{power} {unit}" if unit else power)


# Unicode sub- and superscripts instead of mathtext: the same look, without its parser
_SUB = str.maketrans("0123456789", "₀₁₂₃₄₅₆₇₈₉")
_SUP = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")


def _sub(line, tether) -> str:
    """Subscript 'line,tether' as in the paper's alpha_{i,j}."""
    return f"{line}".translate(_SUB) + "," + f"{tether}".translate(_SUB)


def _label(what: str, unit: str) -> str:
    return f"{what} ({unit})" if unit else what


def _plain(ax) -> None:
    """Tick labels as plain numbers: no offset and no scientific multiplier on linear axes."""
    for axis in ("x", "y"):
        if getattr(ax, f"get_{axis}scale")() == "linear":
            ax.ticklabel_format(axis=axis, style="plain", useOffset=False)


# ----- figure frame: fixed margins, no layout engine ----------------------------------
def new_figure(nrows: int = 1, ncols: int = 1, width: float = 9.0, axes_h: float = 2.3,
                title_lines: int = 1, note: bool = False, sharex: bool = True, left: float = 0.85,
                wgap: float = 0.9, right: float = 0.2, gap: float = 0.5):
    """A figure with fixed margins in inches (a layout engine costs more than the drawing)."""
    top = 0.45 + 0.2 * title_lines
    bottom = 0.55 + (0.3 if note else 0.0)
    height = top + bottom + nrows * axes_h + (nrows - 1) * gap
    axes_w = (width - left - right - (ncols - 1) * wgap) / ncols
    fig = Figure(figsize=(width, height), dpi=DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False, gridspec_kw=dict(
        left=left / width, right=1 - right / width, top=1 - top / height, bottom=bottom / height,
        hspace=gap / axes_h, wspace=wgap / axes_w))
    return fig, axes


def _suptitle(fig: Figure, text: str) -> None:
    fig.suptitle(text, fontsize=11, y=1 - 0.1 / fig.get_figheight(), va="top")


def _note(fig: Figure, text: str) -> None:
    """One line of text at the bottom of a figure (made with ``note=True``)."""
    fig.text(0.01, 0.08 / fig.get_figheight(), text, fontsize=9, color="0.25", va="bottom", ha="left")


def save_figure(fig: Figure, path: Path) -> Path:
    """Write ``fig`` as PNG, its y labels kept inside it (:func:`_fit_ylabels`) and every
    panel with nothing to show saying so (:func:`_mark_empty`)."""
    _fit_ylabels(fig)
    _mark_empty(fig)
    # zlib level 3 instead of PIL's 6: case C's five PNGs encode in 0.6x the time, 12 % larger
    fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": 3})
    return path


def _fit_ylabels(fig: Figure) -> None:
    """Keep every y label inside the figure, whose margins are fixed (:func:`new_figure`):
    a label longer than its panel is tall goes onto as few lines as fit (broken at spaces),
    and the panels of a grid move right where those lines and the tick labels would reach
    past the figure's left edge."""
    import textwrap

    renderer = fig.canvas.get_renderer()
    pad = 0.05 * fig.dpi
    top = fig.get_figheight() * fig.dpi - pad
    wrapped = []
    for ax in fig.axes:
        label = ax.yaxis.label
        text = label.get_text()
        box = ax.get_window_extent(renderer)
        centre = 0.5 * (box.y0 + box.y1)
        room = 2.0 * min(centre - pad, top - centre)    # the label is centred on its panel
        spec = ax.get_subplotspec()
        grid = spec.get_topmost_subplotspec().get_gridspec() if spec is not None else None
        if grid is not None and grid.nrows > 1:   # and meets its neighbours' halfway
            room = min(room, box.height * (1.0 + (getattr(grid, "hspace", None) or 0.0)))
        if not text or label.get_window_extent(renderer).height <= room:
            continue
        lines = 2
        while True:
            width = math.ceil(len(text) / lines)
            label.set_text(textwrap.fill(text, width=width))
            if label.get_window_extent(renderer).height <= room or width <= 12:
                break
            lines += 1
        wrapped.append(ax)
    if not wrapped:
        return
    past = max(pad - ax.yaxis.get_tightbbox(renderer).x0 for ax in wrapped)
    if past > 0:   # GridSpec.update moves only pyplot's figures' axes: place them here
        grids = {}
        for ax in fig.axes:
            spec = ax.get_subplotspec()
            if spec is not None:
                grids.setdefault(id(spec.get_topmost_subplotspec().get_gridspec()), []).append(ax)
        for axes in grids.values():
            gs = axes[0].get_subplotspec().get_topmost_subplotspec().get_gridspec()
            gs.left += past / (fig.get_figwidth() * fig.dpi)
            for ax in axes:
                ax.set_position(ax.get_subplotspec().get_position(fig))


def _has_data(ax) -> bool:
    """Whether a panel draws any finite point: a line, a scatter, an image, a bar or patch."""
    if ax.images or ax.patches:
        return True
    for line in ax.lines:
        if np.any(np.all(np.isfinite(np.asarray(line.get_xydata(), float)), axis=-1)):
            return True
    for c in ax.collections:
        offsets = np.asarray(c.get_offsets(), float)
        if len(c.get_paths()) and (offsets.size == 0 or np.any(np.all(np.isfinite(offsets), axis=-1))):
            return True
    return False


def _mark_empty(fig: Figure) -> None:
    """"no data" across every visible panel that draws nothing and says nothing (a sweep's
    metric that no run has, a figure of an empty table), so that it reads as empty, not
    as a figure that failed to draw."""
    for ax in fig.axes:
        if ax.axison and not ax.texts and not _has_data(ax):
            ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", va="center", color="0.4")


def _status_text(result) -> str:
    st = getattr(result, "status", "?")
    if st == "completed":
        return "completed"
    t_last = float(result.time[-1]) if len(result.time) else float("nan")
    return f"{st} at t = {t_last:.1f} s"


def _title(result, what: str, compare=None, compare_label: str | None = None, extra: str = "",
           label: str | None = None) -> str:
    name = result.scenario.name
    s = f"{what} — case {name} ({_status_text(result)})"
    if compare is not None:
        s += f"\nsolid: {label or name}, dashed: {compare_label or compare.scenario.name}{extra}"
    return s


def _style(n: int) -> dict:
    """Markers for very short series, so that a single output row is still visible."""
    return {"marker": "o", "markersize": 4} if n <= 3 else {}


def _clip(result, compare):
    """Time and a series getter of ``compare`` restricted to the time range of ``result``."""
    t_end = float(result.time[-1]) if len(result.time) else 0.0
    keep = compare.time <= t_end + 1e-9 * max(1.0, abs(t_end))
    return compare.time[keep], (lambda name: compare.series[name][keep])


def _axes_title(ax, text: str) -> None:
    # a fixed y: matplotlib would otherwise measure every tick label to place the title
    ax.set_title(text, fontsize=10, loc="left", y=1.0, pad=5)


def _finish(ax) -> None:
    ax.grid(True, alpha=0.3)
    _plain(ax)
    # about six ticks per axis: enough to read values off, and each tick costs (a
    # deep copy of its markers in matplotlib) more than all the curves together
    for axis, scale in ((ax.xaxis, ax.get_xscale()), (ax.yaxis, ax.get_yscale())):
        if scale == "linear":
            axis.set_major_locator(MaxNLocator(nbins=6, steps=[1, 2, 2.5, 5, 10]))


def _legend(ax, **kw) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, **{"loc": "upper left", **kw})


# ----- libration angles -----------------------------------------------------------------
def _max_abs(result, kind: str) -> float:
    vals = [np.max(np.abs(result.series[f"tether[{j}].{kind}[{i}]"]), initial=0.0)
            for j, lines in _libration_lines(result, kind).items() for i in lines]
    return float(max(vals, default=0.0))


def _is_planar(result, compare=None) -> bool:
    """Every |beta| of the run (and of the compare run) below PLANAR_BETA rad."""
    return all(_max_abs(r, "beta") < PLANAR_BETA for r in (result, compare) if r is not None)


_PAIRING_TEXT = "; lines paired by their end points (top with top, bottom with bottom)"


def _fig_libration(result, kind: str, scale: float, unit: str, compare=None, label=None,
                   compare_label=None, note: str | None = None) -> Figure:
    """One panel per tether: its lines solid, the paired lines of ``compare`` dashed in the
    same colour (rule: :func:`pair_lines`)."""
    lines = _libration_lines(result, kind)
    tethers = list(lines) or [1]
    # the legend sits right of the panels, where it hides no curve
    fig, axes = new_figure(len(tethers), 1, width=11.5, right=2.9, title_lines=1 if compare is None else 2,
                            note=note is not None)
    sym = "α" if kind == "alpha" else "β"
    clabel = compare_label or (compare.scenario.name if compare is not None else "")
    clines = _libration_lines(compare, kind) if compare is not None else {}
    if compare is not None:
        tc, get_c = _clip(result, compare)
    curves = []  # (axes, x, y, style) collected first: one angle scale for the whole figure
    for row, j in enumerate(tethers):
        ax = axes[row, 0]
        n = len(lines.get(j, []))
        jc = _compare_tether(result, compare, j)
        pairs = pair_lines(lines.get(j, []), clines.get(jc, [])) if jc is not None else {}
        nc = len(clines.get(jc, []))
        for k, i in enumerate(lines.get(j, [])):
            col = _COLORS[k % len(_COLORS)]
            y = np.degrees(result.series[f"tether[{j}].{kind}[{i}]"])
            text = f"{sym}{_sub(i, j)} {_line_text(i, n)}"
            ic = pairs.get(i)
            if compare is not None and ic is None:
                text += ", unpaired"
            curves.append((ax, result.time, y, dict(color=col, lw=1.5, label=text, **_style(len(y)))))
            if ic is not None:
                yc = np.degrees(get_c(f"tether[{jc}].{kind}[{ic}]"))
                curves.append((ax, tc, yc, dict(color=col, ls="--", lw=1.2, label=f"{sym}{_sub(ic, jc)} {clabel}",
                                                **_style(len(yc)))))
        if not n:
            ax.text(0.5, 0.5, "no libration outputs", transform=ax.transAxes, ha="center")
        _axes_title(ax, f"tether {j}" + (f" (dashed: {clabel} tether {jc})" if jc is not None and nc else ""))
    factor, yunit = _scale([c[2] for c in curves] or [0.0], "deg")
    for ax, x, y, st in curves:
        ax.plot(x / scale, y / factor, **st)
    for row, j in enumerate(tethers):
        ax = axes[row, 0]
        ax.set_ylabel(_label(sym, yunit))   # which line: the legend; which tether: the title
        _finish(ax)
        _legend(ax, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    axes[-1, 0].set_xlabel(f"time ({unit})")
    what = "in-plane libration angles α" if kind == "alpha" else "out-of-plane libration angles β"
    _suptitle(fig, _title(result, what, compare, clabel, _PAIRING_TEXT, label))
    if note:
        _note(fig, note)
    return fig


def _planar_note(result, compare=None) -> str:
    b = max(_max_abs(r, "beta") for r in (result, compare) if r is not None)
    size = "β = 0" if b == 0.0 else f"|β| ≤ {b:.1e} rad"
    return f"out of plane: {size} on every line of every tether{' of both runs' if compare is not None else ''} " \
           "(planar motion), so no β figure"


# ----- the chords: the tethers' rigid-body libration ------------------------------------
def _fig_chord(result, scale: float, unit: str, compare=None, label=None, compare_label=None,
               planar: bool = False) -> Figure:
    """The chord angles of every tether (the line main satellite - sub-satellite): pitch in
    one panel, roll in a second unless the motion is planar, one colour per tether, each
    panel on its own angle scale (the roll may be orders below the pitch).  A compare run
    is dashed in the colour of the tether it is matched with (:func:`_compare_tether`);
    the one tether of a single-tether compare run once, in grey."""
    kinds = ("pitch",) if planar else ("pitch", "roll")
    fig, axes = new_figure(len(kinds), 1, width=11.5, right=2.9, title_lines=1 if compare is None else 2,
                            note=planar)
    clabel = compare_label or (compare.scenario.name if compare is not None else "")
    if compare is not None:
        tc, get_c = _clip(result, compare)
    n = _n_tethers(result)
    one = compare is not None and _n_tethers(compare) == 1 and n > 1
    for row, kind in enumerate(kinds):
        ax = axes[row, 0]
        sym = "θ" if kind == "pitch" else "φ"
        curves = []
        for j in range(1, n + 1):
            col = _COLORS[(j - 1) % len(_COLORS)]
            name = outputs.name(kind, j)
            if name in result.series:
                y = np.degrees(result.series[name])
                curves.append((result.time, y, dict(color=col, lw=1.5, label=f"{sym}{_sub_tether(j)} tether {j}",
                                                    **_style(len(y)))))
            jc = _compare_tether(result, compare, j)
            cname = outputs.name(kind, jc) if jc is not None and not (one and j > 1) else None
            if cname is not None and cname in compare.series:
                yc = np.degrees(get_c(cname))
                curves.append((tc, yc, dict(color="0.4" if one else col, ls="--", lw=1.2,
                                            label=f"{sym}{_sub_tether(jc)} {clabel}", **_style(len(yc)))))
        factor, yunit = _scale([c[1] for c in curves] or [0.0], "deg")
        for x, y, st in curves:
            ax.plot(x / scale, y / factor, **st)
        what = "in-plane" if kind == "pitch" else "out-of-plane"
        _axes_title(ax, f"{kind} {sym}: {what} angle of the chord main sat.–sub-sat. (paper eq. 7)")
        ax.set_ylabel(_label(sym, yunit))
        _finish(ax)
        _legend(ax, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    axes[-1, 0].set_xlabel(f"time ({unit})")
    _suptitle(fig, _title(result, "chord libration: the tethers' rigid-body libration", compare, clabel,
                          " (its one tether, grey)" if one else "", label))
    if planar:
        _note(fig, f"out of plane: the motion is planar (every |β| below {PLANAR_BETA:g} rad), so no roll panel")
    return fig


def _sub_tether(j: int) -> str:
    """Subscript of a tether number (θ₁ for tether 1)."""
    return f"{j}".translate(_SUB)


# ----- tensions ---------------------------------------------------------------------
def _fig_tension(result, scale: float, unit: str, compare=None, label=None, compare_label=None) -> Figure:
    n = _n_tethers(result)
    fig, axes = new_figure(n, 2, width=11.0, title_lines=1 if compare is None else 2)
    if compare is not None:
        tc, get_c = _clip(result, compare)
    label = label or result.scenario.name
    clabel = compare_label or (compare.scenario.name if compare is not None else "")
    curves = []
    for j in range(1, n + 1):
        jc = _compare_tether(result, compare, j)
        for col, end in enumerate(("top", "bottom")):
            ax = axes[j - 1, col]
            name = f"tether[{j}].tension_{end}"
            if name in result.series:
                y = result.series[name]
                curves.append((ax, result.time, y, dict(color="C0", label=label, **_style(len(y)))))
            if jc is not None and f"tether[{jc}].tension_{end}" in compare.series:
                yc = get_c(f"tether[{jc}].tension_{end}")
                curves.append((ax, tc, yc, dict(color="C3", ls="--", label=f"{clabel} (tether {jc})",
                                                **_style(len(yc)))))
            where = "at the main satellite (top)" if end == "top" else "at the sub-satellite (bottom)"
            _axes_title(ax, f"tether {j}: tension {where}")
    factor, yunit = _scale([c[2] for c in curves] or [0.0], "N")
    for ax, x, y, st in curves:
        ax.plot(x / scale, y / factor, **st)
    for ax in axes.ravel():   # no legend: the title says which run is solid and which dashed
        ax.set_ylabel(_label("tension", yunit))
        _finish(ax)
    for col in range(2):
        axes[-1, col].set_xlabel(f"time ({unit})")
    one = compare is not None and _n_tethers(compare) == 1 and n > 1
    _suptitle(fig, _title(result, "tether tension at the end satellites", compare, clabel,
                          " (its one tether in every row)" if one else "", label))
    return fig


# ----- geometric configuration --------------------------------------------------------
def _has_cm(result) -> bool:
    d, n = result.diagnostics, len(result.snapshots["snap_time"])
    return all(f"cm_{c}" in d and len(d[f"cm_{c}"]) == n for c in ("x", "y", "z", "vx", "vy", "vz"))


def _centre(result, k: int, has_cm: bool):
    """Position and velocity of the centre of mass at snapshot k (m, m/s)."""
    d = result.diagnostics
    if has_cm:
        return (np.array([d["cm_x"][k], d["cm_y"][k], d["cm_z"][k]]),
                np.array([d["cm_vx"][k], d["cm_vy"][k], d["cm_vz"][k]]))
    # fallback: lumped masses plus tether mass at element midpoints (no ALE term)
    snap = result.snapshots
    sl = slice(int(snap["snap_offsets"][k]), int(snap["snap_offsets"][k + 1]))
    tether, mass = snap["node_tether"][sl], snap["node_mass"][sl]
    rhoA = result.scenario.tether.density * result.scenario.tether.area
    p, r, v = snap["node_p"][sl], snap["node_r"][sl], snap["node_v"][sl]
    w = mass.astype(float).copy()
    me = np.where(tether[1:] == tether[:-1], rhoA * np.abs(np.diff(p)), 0.0)
    w[:-1] += 0.5 * me
    w[1:] += 0.5 * me
    return w @ r / w.sum(), w @ v / w.sum()


def _snapshot_frame(result, k: int):
    """Node arrays of snapshot k in the orbital frame (km, relative to the CoM)."""
    snap = result.snapshots
    sl = slice(int(snap["snap_offsets"][k]), int(snap["snap_offsets"][k + 1]))
    r_cm, v_cm = _centre(result, k, _has_cm(result))
    Xo = (snap["node_r"][sl] - r_cm) @ orbital_frame(r_cm, v_cm).T / 1e3
    return Xo, snap["node_tether"][sl], snap["node_mass"][sl]


def _orbital_coords(result) -> np.ndarray:
    """Every node of every snapshot in the orbital frame of its snapshot (km), (N, 3)."""
    snap = result.snapshots
    n_snap = len(snap["snap_time"])
    has_cm = _has_cm(result)
    centres = [_centre(result, k, has_cm) for k in range(n_snap)]
    R = np.array([orbital_frame(rc, vc) for rc, vc in centres]).reshape(n_snap, 3, 3)
    rc = np.array([c[0] for c in centres]).reshape(n_snap, 3)
    owner = np.repeat(np.arange(n_snap), np.diff(snap["snap_offsets"]).astype(int))
    return np.einsum("nij,nj->ni", R[owner], snap["node_r"] - rc[owner]) / 1e3


def _snapshot_indices(snap_t: np.ndarray, count: int, scale: float) -> list[int]:
    """Snapshots nearest to round times of the display unit (0, 1, 2 ... h), and the last."""
    n = len(snap_t)
    if n <= 2 or count <= 2:
        return list(range(min(n, max(count, 1))))
    lo, hi = float(snap_t[0]) / scale, float(snap_t[-1]) / scale
    ticks = MaxNLocator(nbins=count - 1, steps=[1, 2, 2.5, 5, 10]).tick_values(lo, hi)
    ticks = [t for t in ticks if lo - 1e-9 <= t <= hi + 1e-9]
    step = ticks[1] - ticks[0] if len(ticks) > 1 else hi - lo
    if not ticks or hi - ticks[-1] > 0.25 * step:
        ticks.append(hi)
    else:
        ticks[-1] = hi
    return sorted({int(np.argmin(np.abs(snap_t / scale - t))) for t in ticks})


def _fmt_time(t: float, scale: float, unit: str) -> str:
    return f"t = {t / scale:.3g} {unit}" if scale != 1.0 else f"t = {t:.4g} s"


def _draw_configuration(ax, result, indices, colors, ls="-", lw=1.4, markers=True):
    for k, col in zip(indices, colors):
        Xo, tether, mass = _snapshot_frame(result, k)
        for j in np.unique(tether):
            idx = np.flatnonzero(tether == j)
            ax.plot(Xo[idx, 0], Xo[idx, 2], ls=ls, lw=lw, color=col)
            if markers:
                inner = idx[1:-1]
                cl = inner[mass[inner] > 0]
                for sel, mk in (([idx[0]], "s"), ([idx[-1]], "^"), (cl, "o")):
                    ax.plot(Xo[sel, 0], Xo[sel, 2], mk, color=col, ms=6, mec="k", mew=0.5, ls="")


def _fig_geometry(result, scale: float, unit: str, compare=None, label=None, compare_label=None,
                  count: int = 6) -> Figure:
    fig = Figure(figsize=(10.0, 8.0), dpi=DPI)
    FigureCanvasAgg(fig)
    top = 0.45 + 0.2 * (1 if compare is None else 2)
    fig.subplots_adjust(left=0.9 / 10.0, right=1 - 2.8 / 10.0, top=1 - top / 8.0, bottom=0.6 / 8.0)
    ax = fig.add_subplot()
    snap_t = result.snapshots.get("snap_time", np.zeros(0))
    indices = _snapshot_indices(snap_t, count, scale)
    cmap = _get_cmap("viridis")
    colors = [cmap(x) for x in (np.linspace(0.0, 0.9, len(indices)) if len(indices) > 1 else [0.0])]
    _draw_configuration(ax, result, indices, colors)
    clabel = compare_label or (compare.scenario.name if compare is not None else "")
    handles = [Line2D([], [], color=c, lw=2.0, label=_fmt_time(snap_t[k], scale, unit)) for k, c in zip(indices, colors)]
    if compare is not None and len(compare.snapshots.get("snap_time", [])):
        # the compare snapshot at the same time: none where the compare run had stopped
        ct = compare.snapshots["snap_time"]
        tol = 0.5 * float(np.median(np.diff(ct))) if len(ct) > 1 else 0.0
        pairs = [(int(np.argmin(np.abs(ct - snap_t[k]))), c) for k, c in zip(indices, colors)]
        pairs = [(kc, c) for (kc, c), k in zip(pairs, indices) if abs(ct[kc] - snap_t[k]) <= tol + 1e-9]
        _draw_configuration(ax, compare, [p[0] for p in pairs], [p[1] for p in pairs], ls="--", lw=1.0,
                            markers=False)
        handles.append(Line2D([], [], color="0.3", lw=1.0, ls="--", label=f"{clabel} ({len(pairs)} of the times)"
                              if len(pairs) < len(indices) else clabel))
    handles += [Line2D([], [], ls="", marker="s", color="0.6", mec="k", label="main satellite"),
                Line2D([], [], ls="", marker="^", color="0.6", mec="k", label="sub-satellite"),
                Line2D([], [], ls="", marker="o", color="0.6", mec="k", label="climber")]
    ax.legend(handles=handles, fontsize=9, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0,
              title=label or result.scenario.name, title_fontsize=9)
    if not indices:
        ax.text(0.5, 0.5, "no snapshots", transform=ax.transAxes, ha="center")
    ax.set_xlabel("Xₒ along-track (km; stretched, axes not to scale)")
    ax.set_ylabel("Zₒ radial, from the centre of mass (km)")
    _finish(ax)
    _suptitle(fig, _title(result, "geometric configuration in the orbital frame", compare, clabel, label=label))
    return fig


def _get_cmap(name: str):
    try:
        from matplotlib import colormaps
        return colormaps[name]
    except ImportError:  # matplotlib < 3.5
        from matplotlib import cm
        return cm.get_cmap(name)


# ----- separation -----------------------------------------------------------------------
def _along_track_gaps(result, j: int) -> tuple[np.ndarray, np.ndarray]:
    """Smallest and largest along-track gap x_{j+1} - x_j at equal radial height, per snapshot, km.

    The separation output is the minimum polyline distance, which never exceeds the
    spacing of the rigid end supports; the largest gap shows how far the tethers bow apart.
    """
    n_snap = len(result.snapshots.get("snap_time", []))
    gmin, gmax = np.full(n_snap, np.nan), np.full(n_snap, np.nan)
    if not n_snap:
        return gmin, gmax
    X_all = _orbital_coords(result)
    off, tether_all = result.snapshots["snap_offsets"], result.snapshots["node_tether"]
    for k in range(n_snap):
        Xo, tether = X_all[int(off[k]):int(off[k + 1])], tether_all[int(off[k]):int(off[k + 1])]
        a, b = Xo[tether == j - 1], Xo[tether == j]   # node_tether is 0-based, top to bottom
        if len(a) < 2 or len(b) < 2:
            continue
        gmin[k], gmax[k] = along_track_gap_range(a[:, 0], a[:, 2], b[:, 0], b[:, 2])
    return gmin, gmax


def _fmt_quantity(x: float, unit: str) -> str:
    f, u = _scale([x], unit)
    return f"{x / f:.3g} {u}"


def _mark_contact(ax, ev, scale: float, unit: str, t_max: float, text: bool) -> None:
    tc = ev.time / scale
    ax.axvline(tc, color="r", lw=1.2, ls="--")
    if not text:
        return
    det = ev.detail or {}
    parts = [f"first contact {_fmt_time(ev.time, scale, unit)}" + (f" ({ev.time:.1f} s)" if scale != 1.0 else "")]
    if "tethers" in det:
        parts.append(f"tethers {det['tethers']}")
    if "p_a" in det and "p_b" in det:
        parts.append(f"at p = {det['p_a'] / 1e3:.1f} / {det['p_b'] / 1e3:.1f} km")
    if det.get("passed_through"):
        parts.append("(passed through)")
    right = t_max > 0 and tc < 0.4 * t_max   # room on the right of the line
    # high in the panel: the separation is falling towards zero just left of the line
    ax.annotate("\n".join(parts), xy=(tc, 0.8), xycoords=("data", "axes fraction"),
                xytext=(8 if right else -8, 0), textcoords="offset points", ha="left" if right else "right",
                va="center", fontsize=8, color="r", bbox=dict(boxstyle="round", fc="white", ec="r", alpha=0.85))


def _fig_separation(result, scale: float, unit: str) -> Figure:
    n = _n_tethers(result)
    fig, axes = new_figure(2, 1, axes_h=2.6)
    t = result.time / scale
    t_max = float(t.max()) if len(t) else 0.0
    ev = result.first_contact() if hasattr(result, "first_contact") else None
    ax = axes[0, 0]
    for j in range(1, n):
        name = f"separation[{j}]"
        if name in result.series:
            y = result.series[name] / 1e3
            ax.plot(t, y, color=_COLORS[(j - 1) % 10], label=f"separation[{j}] (tethers {j}-{j + 1}), at output times",
                    **_style(len(y)))
    if "separation_min" in result.series:
        y = result.series["separation_min"] / 1e3
        ax.plot(t, y, color="k", ls=":", lw=1.5, label="separation_min (over the steps since the last output)",
                **_style(len(y)))
    try:
        cd = result.scenario.contact_distance()
    except Exception:  # noqa: BLE001 - a scenario without the helper
        cd = None
    if cd:
        ax.axhline(cd / 1e3, color="0.5", lw=0.8, label=f"contact distance ({_fmt_quantity(cd, 'm')})")
    if ev is not None:
        _mark_contact(ax, ev, scale, unit, t_max, text=True)
    ax.set_ylabel("distance (km)")
    ax.set_ylim(bottom=0.0)
    _axes_title(ax, "minimum distance between the polylines of adjacent tethers")
    _legend(ax, loc="best")
    ax = axes[1, 0]
    ts = result.snapshots.get("snap_time", np.zeros(0)) / scale
    for j in range(1, n):
        gmin, gmax = _along_track_gaps(result, j)
        col = _COLORS[(j - 1) % 10]
        ax.plot(ts, gmax, color=col, label=f"largest gap, tethers {j}-{j + 1}", **_style(len(ts)))
        ax.plot(ts, gmin, color=col, ls="--", label=f"smallest gap, tethers {j}-{j + 1}", **_style(len(ts)))
    ax.axhline(0.0, color="0.5", lw=0.8)
    if ev is not None:
        _mark_contact(ax, ev, scale, unit, t_max, text=False)
    ax.set_ylabel("gap (km)")
    _axes_title(ax, "along-track gap Xₒ(tether j+1) − Xₒ(tether j) at equal radial height (< 0: passed through)")
    _legend(ax, loc="best")
    for row in range(2):
        _finish(axes[row, 0])
    axes[-1, 0].set_xlabel(f"time ({unit})")
    _suptitle(fig, _title(result, "separation of adjacent tethers"))
    return fig


# ----- conservation diagnostics ------------------------------------------------------------
def _fig_energy(result, scale: float, unit: str) -> Figure:
    fig, axes = new_figure(3, 1, axes_h=2.1)
    t = result.time / scale
    d = result.diagnostics
    has_e = "energy" in d and len(d["energy"])
    ax = axes[0, 0]
    label = "(H − H₀) / H₀"
    if "angular_momentum_z" in d and len(d["angular_momentum_z"]):
        h = np.asarray(d["angular_momentum_z"], float)
        drift = (h - h[0]) / h[0]
        f, u = _scale(drift, "")
        ax.plot(t, drift / f, color="C0", **_style(len(h)))
        label = _label(label, u)
    ax.set_ylabel(label)
    _axes_title(ax, "relative drift of the angular momentum H about the Earth's axis")
    ax = axes[1, 0]
    ax.set_ylabel("energy (J)")
    if has_e:
        e = np.asarray(d["energy"], float)
        w = np.asarray(d["climber_work"], float) if "climber_work" in d else None
        f, u = _scale([e - e[0]] + ([w] if w is not None else []), "J")
        ax.plot(t, (e - e[0]) / f, color="C0", label="E − E₀", **_style(len(e)))
        if w is not None:
            ax.plot(t, w / f, color="C1", ls="--", label="W climber drives", **_style(len(w)))
        ax.set_ylabel(_label("energy", u))
        _legend(ax)
    _axes_title(ax, "change of total energy and work done by the climber drives")
    ax = axes[2, 0]
    ax.set_ylabel("E − E₀ − W (J)")
    if has_e:
        e = np.asarray(d["energy"], float)
        w = np.asarray(d.get("climber_work", np.zeros_like(e)), float)
        res = e - e[0] - w
        f, u = _scale(res, "J")
        ax.plot(t, res / f, color="C2", **_style(len(e)))
        ax.set_ylabel(_label("E − E₀ − W", u))
        w_max = float(np.max(np.abs(w)))
        share = f": at most {100 * np.max(np.abs(res)) / w_max:.2g} % of max |W|" if w_max > 0 else ""
    else:
        share = ""
    damping = result.scenario.tether.damping
    note = share + ("" if not damping else f" (damping = {damping:g}: dissipation included)")
    _axes_title(ax, "energy balance residual" + note)
    for row in range(3):
        _finish(axes[row, 0])
    axes[-1, 0].set_xlabel(f"time ({unit})")
    _suptitle(fig, _title(result, "conservation diagnostics"))
    return fig


# ----- public API ---------------------------------------------------------------------------
def figures(result, compare=None, label: str | None = None, compare_label: str | None = None):
    """The standard figures of a run, one at a time: (file name, Figure).

    libration_alpha.png, libration_beta.png (only for a non-planar run; a planar run's
    alpha figure says so in one line), libration_chord.png (the chords' pitch, and roll
    for a non-planar run), tension.png, geometry.png, separation.png (two or more
    tethers), energy.png.  All share one time unit (:func:`time_unit` of the run).
    """
    scale, unit = time_unit(_span(result))
    planar = _is_planar(result, compare)
    kw = dict(compare=compare, label=label, compare_label=compare_label)
    yield "libration_alpha.png", _fig_libration(result, "alpha", scale, unit, **kw,
                                                note=_planar_note(result, compare) if planar else None)
    if not planar:
        yield "libration_beta.png", _fig_libration(result, "beta", scale, unit, **kw)
    yield "libration_chord.png", _fig_chord(result, scale, unit, **kw, planar=planar)
    yield "tension.png", _fig_tension(result, scale, unit, **kw)
    yield "geometry.png", _fig_geometry(result, scale, unit, **kw)
    if _n_tethers(result) >= 2:
        yield "separation.png", _fig_separation(result, scale, unit)
    yield "energy.png", _fig_energy(result, scale, unit)


def plot_result(result, out_dir, compare=None, label: str | None = None,
                compare_label: str | None = None) -> list[Path]:
    """Write the standard figures of a run (:func:`figures`) into ``out_dir``; returns their paths.

    ``compare`` (another Result, e.g. the single-tether reference) is drawn dashed: every
    tether against tether 1 of a single-tether compare run, otherwise tether by tether;
    libration lines are paired by their end points (:func:`pair_lines`), never by index.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [save_figure(fig, out / name) for name, fig in figures(result, compare, label, compare_label)]


def plot_geometry(result, path, compare=None, label=None, compare_label=None, count: int = 6) -> Path:
    """Tether polylines at about ``count`` round snapshot times in the orbital frame (km)."""
    scale, unit = time_unit(_span(result))
    return save_figure(_fig_geometry(result, scale, unit, compare, label, compare_label, count), Path(path))


def _line_order(key: tuple) -> int:
    """Place of a line along the tether: top line first, bottom line last."""
    if key[0] == "main":
        return 0
    return key[2] if key[1] == "climber" else 1 << 20


def plot_compare_alpha(results: dict, out_path, title: str | None = None) -> Path:
    """Overlay the in-plane angles of several runs ({label: Result}): one row per tether, one
    panel per line, top line left; lines of different runs share a panel when they are on
    the same tether and join the same kind of end points (:func:`pair_lines`)."""
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    return save_figure(_fig_compare_alpha(results, title), out_path)


def _fig_compare_alpha(results: dict, title: str | None = None) -> Figure:
    panels: dict[tuple, str] = {}
    members: dict[tuple, list] = {}
    for lab, r in results.items():
        for j, lines in _libration_lines(r, "alpha").items():
            for k, i in enumerate(lines):
                key = (j, _line_key(k + 1, len(lines)))
                panels.setdefault(key, f"tether {j}, {_line_text(k + 1, len(lines))}")
                members.setdefault(key, []).append((lab, r, f"tether[{j}].alpha[{i}]", i))
    rows: dict[int, list] = {}
    for key in sorted(panels, key=lambda k: (k[0], _line_order(k[1]))):
        rows.setdefault(key[0], []).append(key)
    grid = list(rows.values()) or [[(1, ())]]
    nrows, ncols = len(grid), max(len(r) for r in grid)
    fig, axes = new_figure(nrows, ncols, width=0.85 + 4.9 * ncols, axes_h=2.3, sharex=False, gap=0.85, wgap=0.85)
    scale, unit = time_unit(_span(*results.values()))
    order = {lab: c for c, lab in enumerate(results)}
    for row, keys in enumerate(grid):
        for col in range(ncols):
            ax = axes[row, col]
            if col >= len(keys):
                ax.set_visible(False)
                continue
            key = keys[col]
            for lab, r, name, i in members.get(key, []):
                c = order[lab]
                y = np.degrees(r.series[name])
                ax.plot(r.time / scale, y, color=_COLORS[c % 10], ls=["-", "--", "-.", ":"][c % 4], lw=1.2,
                        label=f"{lab} (line {i})" + ("" if r.status == "completed" else f" [{r.status}]"),
                        **_style(len(y)))
            _axes_title(ax, panels.get(key, "no libration outputs"))
            ax.set_ylabel("α (deg)")
            ax.set_xlabel(f"time ({unit})")
            _finish(ax)
            _legend(ax, loc="best")
    _suptitle(fig, title or "in-plane libration angles: " + ", ".join(results))
    return fig


def plot_ensemble(ens, out_path) -> Path:
    """An ensemble (:mod:`pse_taichi.analysis.ensemble`): the libration line with the largest peak
    |alpha|, for every member, one colour per time step, contacts marked; below, the spread
    of alpha over the members against the horizon bound (log scale)."""
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = new_figure(2, 1, width=9.0, axes_h=2.6)
    scale, unit = time_unit(max(float(m["time"][-1]) for runs in ens.runs.values() for m in runs))
    top, bottom = axes[0, 0], axes[1, 0]
    first = next(iter(ens.runs.values()))
    line = int(np.argmax(np.max([np.max(np.abs(m["alpha"]), axis=1) for m in first], axis=0)))
    handles = []
    for c, (dt, runs) in enumerate(ens.runs.items()):
        color = _COLORS[c % 10]
        for m in runs:
            y = np.degrees(m["alpha"][line])
            top.plot(m["time"] / scale, y, color=color, lw=0.7, alpha=0.6)
            if math.isfinite(m["contact_time"]):
                top.plot(m["contact_time"] / scale, y[-1], "x", color=color, ms=6)
        t, s = ens.spread(dt)
        pos = s > 0
        bottom.semilogy(t[pos] / scale, s[pos], color=color, lw=1.2)
        handles.append(Line2D([], [], color=color, label=f"dt = {dt:g} s ({len(runs)} members)"))
    name = first[0]["alpha_names"][line]
    p = parse_output_name(name)
    label = f"α{_sub(p.index, p.tether)}" if p is not None and p.quantity == "alpha" else name
    top.set_ylabel(f"{label} (deg)")
    top.legend(handles=handles + [Line2D([], [], ls="", marker="x", color="k", label="first contact")],
               fontsize=8, loc="upper left")
    bottom.axhline(ens.bound, color="k", ls="--", lw=0.8)
    bottom.text(0.01, ens.bound, f" {ens.bound:g} rad", transform=bottom.get_yaxis_transform(),
                va="bottom", fontsize=8)
    bottom.set_ylabel("spread of α (rad)")
    for ax in (top, bottom):
        _finish(ax)
    bottom.set_xlabel(f"time ({unit})")
    _suptitle(fig, f"{ens.source}: ensemble of {len(ens.displacements)} runs, nudges of {ens.eps:g} m "
                   "(spread: max over lines of the std over members)")
    return save_figure(fig, out_path)
