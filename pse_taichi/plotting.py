"""PNG figures of a run, like the paper's: libration angles, tensions, geometric configuration.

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
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .core.observables import orbital_frame

__all__ = ["plot_result", "plot_compare_alpha", "plot_geometry", "plot_ensemble"]

DPI = 120
_LINE_RE = re.compile(r"^tether\[(\d+)\]\.(alpha|beta)\[(\d+)\]$")
_COLORS = ["C0", "C1", "C2", "C3", "C4", "C5", "C6", "C7", "C8", "C9"]


# ----- small helpers --------------------------------------------------------
def _new_figure(nrows: int = 1, ncols: int = 1, width: float = 9.0, height_per_row: float = 3.0,
                sharex: bool = True):
    fig = Figure(figsize=(width, max(3.2, 0.9 + height_per_row * nrows)), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
    return fig, axes


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    fig.clear()
    return path


def _time_scale(*results) -> tuple[float, str]:
    """Seconds per displayed unit and its label: hours for runs longer than 2 h."""
    return _time_unit(max((float(np.max(r.time)) for r in results if r is not None and len(r.time)), default=0.0))


def _time_unit(t_max: float) -> tuple[float, str]:
    return (3600.0, "h") if t_max > 7200.0 else (1.0, "s")


def _clip(result, compare):
    """Time and a series getter of ``compare`` restricted to the time range of ``result``."""
    t_end = float(result.time[-1]) if len(result.time) else 0.0
    keep = compare.time <= t_end + 1e-9 * max(1.0, abs(t_end))
    return compare.time[keep], (lambda name: compare.series[name][keep])


def _status_text(result) -> str:
    st = getattr(result, "status", "?")
    if st == "completed":
        return "completed"
    t_last = float(result.time[-1]) if len(result.time) else float("nan")
    return f"{st} at t = {t_last:.1f} s"


def _title(result, what: str, compare=None, compare_label: str | None = None) -> str:
    name = result.scenario.name
    s = f"{what} — case {name} ({_status_text(result)})"
    if compare is not None:
        s += f"\nsolid: {name}, dashed: {compare_label or compare.scenario.name}"
    return s


def _style(n: int) -> dict:
    """Markers for very short series, so that a single output row is still visible."""
    return {"marker": "o", "markersize": 4} if n <= 3 else {}


def _libration_lines(result, kind: str) -> dict[int, list[int]]:
    """{tether: [line indices]} for the alpha or beta outputs of a result."""
    out: dict[int, list[int]] = {}
    for name in result.names:
        m = _LINE_RE.match(name)
        if m and m.group(2) == kind:
            out.setdefault(int(m.group(1)), []).append(int(m.group(3)))
    return {j: sorted(v) for j, v in sorted(out.items())}


def _n_tethers(result) -> int:
    return int(result.scenario.data["tether"]["count"])


def _compare_tether(result, compare, j: int) -> int | None:
    """Tether of ``compare`` matched with tether j of ``result``: tether 1 of a single tether."""
    if compare is None:
        return None
    nc = _n_tethers(compare)
    if nc == 1:
        return 1
    return j if j <= nc else None


def _finish_time_axis(ax, unit: str) -> None:
    ax.set_xlabel(f"time ({unit})")


def _no_offset(ax) -> None:
    try:
        ax.ticklabel_format(axis="y", useOffset=False)
    except AttributeError:  # log axes
        pass


def _small_range(ax, values_list, floor: float, unit: str) -> None:
    """Keep an axis readable when all curves are ~0: fixed symmetric range and a note."""
    vals = np.concatenate([np.abs(np.asarray(v, float)).ravel() for v in values_list]) if values_list else np.zeros(0)
    vals = vals[np.isfinite(vals)]
    vmax = float(vals.max()) if vals.size else 0.0
    if vmax < floor:
        ax.set_ylim(-floor, floor)
        ax.text(0.01, 0.97, f"max |value| = {vmax:.2g} {unit} (planar motion)", transform=ax.transAxes,
                va="top", ha="left", fontsize=8, color="0.35")


# ----- libration angles -------------------------------------------------------
def _plot_libration(result, kind: str, path: Path, compare=None, label=None, compare_label=None) -> Path:
    lines = _libration_lines(result, kind)
    tethers = list(lines) or [1]
    fig, axes = _new_figure(len(tethers), 1)
    scale, unit = _time_scale(result)
    sym = r"\alpha" if kind == "alpha" else r"\beta"
    label = label or result.scenario.name
    clabel = compare_label or (compare.scenario.name if compare is not None else "")
    for row, j in enumerate(tethers):
        ax = axes[row, 0]
        shown = []
        jc = _compare_tether(result, compare, j)
        if compare is not None:
            tc, get_c = _clip(result, compare)
        for i in lines.get(j, []):
            col = _COLORS[(i - 1) % len(_COLORS)]
            y = np.degrees(result.series[f"tether[{j}].{kind}[{i}]"])
            shown.append(y)
            ax.plot(result.time / scale, y, color=col, label=rf"${sym}_{{{i},{j}}}$ {label}", **_style(len(y)))
            cname = f"tether[{jc}].{kind}[{i}]" if jc is not None else None
            if cname is not None and cname in compare.series:
                yc = np.degrees(get_c(cname))
                shown.append(yc)
                ax.plot(tc / scale, yc, color=col, ls="--", lw=1.2,
                        label=rf"${sym}_{{{i},{jc}}}$ {clabel}", **_style(len(yc)))
        if not lines.get(j):
            ax.text(0.5, 0.5, "no libration outputs", transform=ax.transAxes, ha="center")
        ax.set_ylabel(rf"${sym}_{{i,{j}}}$ (deg)")
        ax.set_title(f"tether {j}", fontsize=10, loc="left")
        ax.grid(True, alpha=0.3)
        _no_offset(ax)
        if kind == "beta":
            _small_range(ax, shown, 1e-3, "deg")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, ncol=2, loc="best")
    _finish_time_axis(axes[-1, 0], unit)
    what = "in-plane libration angles α" if kind == "alpha" else "out-of-plane libration angles β"
    fig.suptitle(_title(result, what, compare, clabel), fontsize=11)
    return _save(fig, path)


# ----- tensions ---------------------------------------------------------------
def _plot_tension(result, path: Path, compare=None, label=None, compare_label=None) -> Path:
    n = _n_tethers(result)
    fig, axes = _new_figure(n, 2, width=11.0)
    scale, unit = _time_scale(result)
    if compare is not None:
        tc, get_c = _clip(result, compare)
    label = label or result.scenario.name
    clabel = compare_label or (compare.scenario.name if compare is not None else "")
    for j in range(1, n + 1):
        jc = _compare_tether(result, compare, j)
        for col, end in enumerate(("top", "bottom")):
            ax = axes[j - 1, col]
            name = f"tether[{j}].tension_{end}"
            if name in result.series:
                y = result.series[name]
                ax.plot(result.time / scale, y, color="C0", label=label, **_style(len(y)))
            if jc is not None and f"tether[{jc}].tension_{end}" in compare.series:
                yc = get_c(f"tether[{jc}].tension_{end}")
                ax.plot(tc / scale, yc, color="C3", ls="--", label=f"{clabel} (tether {jc})",
                        **_style(len(yc)))
            where = "at the main satellite (top)" if end == "top" else "at the sub-satellite (bottom)"
            ax.set_title(f"tether {j}: tension {where}", fontsize=10, loc="left")
            ax.set_ylabel("tension (N)")
            ax.grid(True, alpha=0.3)
            _no_offset(ax)
            ax.legend(fontsize=8, loc="best")
    for col in range(2):
        _finish_time_axis(axes[-1, col], unit)
    fig.suptitle(_title(result, "tether tension at the end satellites", compare, clabel), fontsize=11)
    return _save(fig, path)


# ----- geometric configuration --------------------------------------------------
def _snapshot_frame(result, k: int):
    """Node arrays of snapshot k in the orbital frame (km, relative to the CoM)."""
    snap = result.snapshots
    o = snap["snap_offsets"]
    sl = slice(int(o[k]), int(o[k + 1]))
    r = snap["node_r"][sl]
    tether = snap["node_tether"][sl]
    mass = snap["node_mass"][sl]
    d = result.diagnostics
    if all(f"cm_{c}" in d and len(d[f"cm_{c}"]) == len(snap["snap_time"]) for c in ("x", "y", "z", "vx", "vy", "vz")):
        r_cm = np.array([d["cm_x"][k], d["cm_y"][k], d["cm_z"][k]])
        v_cm = np.array([d["cm_vx"][k], d["cm_vy"][k], d["cm_vz"][k]])
    else:  # fallback: lumped masses plus tether mass at element midpoints (no ALE term)
        rhoA = result.scenario.data["tether"]["density"] * result.scenario.data["tether"]["area"]
        p, v = snap["node_p"][sl], snap["node_v"][sl]
        w = mass.astype(float).copy()
        same = tether[1:] == tether[:-1]
        me = np.where(same, rhoA * np.abs(np.diff(p)), 0.0)
        w[:-1] += 0.5 * me
        w[1:] += 0.5 * me
        r_cm, v_cm = w @ r / w.sum(), w @ v / w.sum()
    R = orbital_frame(r_cm, v_cm)
    Xo = (r - r_cm) @ R.T / 1e3
    return Xo, tether, mass


def _snapshot_indices(n_snap: int, count: int) -> list[int]:
    if n_snap <= 0:
        return []
    return sorted({int(round(x)) for x in np.linspace(0, n_snap - 1, min(count, n_snap))})


def _draw_configuration(ax, result, indices, cmap, norm, scale, ls="-", lw=1.4, markers=True):
    snap_t = result.snapshots["snap_time"]
    for k in indices:
        Xo, tether, mass = _snapshot_frame(result, k)
        col = cmap(norm(snap_t[k] / scale))
        for j in np.unique(tether):
            idx = np.flatnonzero(tether == j)
            ax.plot(Xo[idx, 0], Xo[idx, 2], ls=ls, lw=lw, color=col)
            if markers:
                ax.plot(Xo[idx[0], 0], Xo[idx[0], 2], "s", color=col, ms=6, mec="k", mew=0.5)
                ax.plot(Xo[idx[-1], 0], Xo[idx[-1], 2], "^", color=col, ms=6, mec="k", mew=0.5)
                inner = idx[1:-1]
                cl = inner[mass[inner] > 0]
                ax.plot(Xo[cl, 0], Xo[cl, 2], "o", color=col, ms=6, mec="k", mew=0.5)


def plot_geometry(result, path, compare=None, label=None, compare_label=None, count: int = 6) -> Path:
    """Tether polylines at ``count`` evenly spaced snapshot times in the orbital frame (km)."""
    path = Path(path)
    fig = Figure(figsize=(8.0, 8.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    scale, unit = 1.0, "s"   # snapshot times are round numbers of seconds
    snap_t = result.snapshots["snap_time"]
    indices = _snapshot_indices(len(snap_t), count)
    cmap = _get_cmap("viridis")
    t_sel = snap_t[indices] / scale if indices else np.zeros(1)
    lo, hi = float(t_sel.min()), float(t_sel.max())
    norm = Normalize(lo, hi if hi > lo else lo + 1.0)
    _draw_configuration(ax, result, indices, cmap, norm, scale)
    clabel = compare_label or (compare.scenario.name if compare is not None else "")
    handles = [Line2D([], [], color="0.3", lw=1.4, label=label or result.scenario.name)]
    if compare is not None and len(compare.snapshots.get("snap_time", [])):
        ct = compare.snapshots["snap_time"]
        cidx = sorted({int(np.argmin(np.abs(ct - snap_t[k]))) for k in indices})
        _draw_configuration(ax, compare, cidx, cmap, norm, scale, ls="--", lw=1.0, markers=False)
        handles.append(Line2D([], [], color="0.3", lw=1.0, ls="--", label=clabel))
    handles += [Line2D([], [], ls="", marker="s", color="0.6", mec="k", label="main satellite"),
                Line2D([], [], ls="", marker="^", color="0.6", mec="k", label="sub-satellite"),
                Line2D([], [], ls="", marker="o", color="0.6", mec="k", label="climber")]
    ax.legend(handles=handles, fontsize=8, loc="best")
    if len(indices) > 1:
        sm = ScalarMappable(norm=norm, cmap=cmap)
        cb = fig.colorbar(sm, ax=ax, shrink=0.85)
        cb.set_label(f"snapshot time ({unit})")
        cb.set_ticks(t_sel)
        cb.set_ticklabels([f"{t:.0f}" if abs(t) >= 100 else f"{t:.3g}" for t in t_sel])
    elif indices:
        ax.text(0.01, 0.01, f"t = {snap_t[indices[0]]:.4g} s", transform=ax.transAxes, fontsize=9)
    else:
        ax.text(0.5, 0.5, "no snapshots", transform=ax.transAxes, ha="center")
    ax.set_xlabel(r"$X_o$ along-track (km)  [axes not to scale: $X_o$ stretched]")
    ax.set_ylabel(r"$Z_o$ radial, relative to the centre of mass (km)")
    ax.set_aspect("auto")
    ax.grid(True, alpha=0.3)
    _no_offset(ax)
    ax.ticklabel_format(axis="x", useOffset=False)
    fig.suptitle(_title(result, "geometric configuration in the orbital frame", compare, clabel), fontsize=11)
    return _save(fig, path)


def _get_cmap(name: str):
    try:
        from matplotlib import colormaps
        return colormaps[name]
    except ImportError:  # matplotlib < 3.5
        from matplotlib import cm
        return cm.get_cmap(name)


# ----- separation ---------------------------------------------------------------
def _along_track_gaps(result, j: int) -> tuple[np.ndarray, np.ndarray]:
    """Smallest and largest along-track gap x_{j+1} - x_j at equal radial height, per snapshot, km.

    The separation output is the minimum polyline distance, which never exceeds the
    spacing of the rigid end supports; the largest gap shows how far the tethers bow apart.
    """
    n_snap = len(result.snapshots.get("snap_time", []))
    gmin, gmax = np.full(n_snap, np.nan), np.full(n_snap, np.nan)
    for k in range(n_snap):
        Xo, tether, _m = _snapshot_frame(result, k)
        a, b = Xo[tether == j - 1], Xo[tether == j]   # node_tether is 0-based, top to bottom
        if len(a) < 2 or len(b) < 2:
            continue
        za, xa, zb, xb = a[::-1, 2], a[::-1, 0], b[::-1, 2], b[::-1, 0]
        if not (np.all(np.diff(za) > 0) and np.all(np.diff(zb) > 0)):
            continue
        lo, hi = max(za[0], zb[0]), min(za[-1], zb[-1])
        if lo >= hi:
            continue
        zs = np.concatenate([za, zb, [lo, hi]])
        zs = zs[(zs >= lo) & (zs <= hi)]
        g = np.interp(zs, zb, xb) - np.interp(zs, za, xa)
        gmin[k], gmax[k] = g.min(), g.max()
    return gmin, gmax


def _mark_contact(ax, ev, scale: float, t_max: float, text: bool) -> None:
    tc = ev.time / scale
    ax.axvline(tc, color="r", lw=1.2, ls="--")
    if not text:
        return
    det = ev.detail or {}
    parts = [f"first contact t = {ev.time:.1f} s"]
    if "tethers" in det:
        parts.append(f"tethers {det['tethers']}")
    if "p_a" in det and "p_b" in det:
        parts.append(f"at p = {det['p_a'] / 1e3:.1f} / {det['p_b'] / 1e3:.1f} km")
    if det.get("passed_through"):
        parts.append("(passed through)")
    right = t_max > 0 and tc < 0.4 * t_max   # room on the right of the line
    ax.annotate("\n".join(parts), xy=(tc, 0.55), xycoords=("data", "axes fraction"),
                xytext=(8 if right else -8, 0), textcoords="offset points", ha="left" if right else "right",
                va="center", fontsize=8, color="r", bbox=dict(boxstyle="round", fc="white", ec="r", alpha=0.85))


def _plot_separation(result, path: Path) -> Path:
    n = _n_tethers(result)
    fig, axes = _new_figure(2, 1, height_per_row=3.2)
    scale, unit = _time_scale(result)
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
        ax.axhline(cd / 1e3, color="0.5", lw=0.8, label=f"contact distance ({cd:.3g} m)")
    if ev is not None:
        _mark_contact(ax, ev, scale, t_max, text=True)
    ax.set_ylabel("distance (km)")
    ax.set_ylim(bottom=0.0)
    ax.set_title("minimum distance between the polylines of adjacent tethers", fontsize=10, loc="left")
    ax.legend(fontsize=8, loc="lower left")
    ax = axes[1, 0]
    ts = result.snapshots.get("snap_time", np.zeros(0)) / scale
    for j in range(1, n):
        gmin, gmax = _along_track_gaps(result, j)
        col = _COLORS[(j - 1) % 10]
        ax.plot(ts, gmax, color=col, label=f"largest gap, tethers {j}-{j + 1}", **_style(len(ts)))
        ax.plot(ts, gmin, color=col, ls="--", label=f"smallest gap, tethers {j}-{j + 1}", **_style(len(ts)))
    ax.axhline(0.0, color="0.5", lw=0.8)
    if ev is not None:
        _mark_contact(ax, ev, scale, t_max, text=False)
    ax.set_ylabel("gap (km)")
    ax.set_title(r"along-track gap $X_{o,j+1} - X_{o,j}$ at equal radial height (< 0: passed through)",
                 fontsize=10, loc="left")
    ax.legend(fontsize=8, loc="best")
    for row in range(2):
        axes[row, 0].grid(True, alpha=0.3)
        _no_offset(axes[row, 0])
    _finish_time_axis(axes[-1, 0], unit)
    fig.suptitle(_title(result, "separation of adjacent tethers"), fontsize=11)
    return _save(fig, path)


# ----- conservation diagnostics ---------------------------------------------------
def _plot_energy(result, path: Path) -> Path:
    fig, axes = _new_figure(3, 1, height_per_row=2.6)
    scale, unit = _time_scale(result)
    t = result.time / scale
    d = result.diagnostics
    ax = axes[0, 0]
    if "angular_momentum_z" in d and len(d["angular_momentum_z"]):
        h = np.asarray(d["angular_momentum_z"], float)
        ax.plot(t, (h - h[0]) / h[0], color="C0", **_style(len(h)))
    ax.set_ylabel(r"$(H_z - H_{z,0}) / H_{z,0}$")
    ax.set_title("relative drift of the angular momentum about the Earth's axis", fontsize=10, loc="left")
    ax = axes[1, 0]
    if "energy" in d and len(d["energy"]):
        e = np.asarray(d["energy"], float)
        ax.plot(t, e - e[0], color="C0", label=r"$E - E_0$", **_style(len(e)))
        if "climber_work" in d:
            w = np.asarray(d["climber_work"], float)
            ax.plot(t, w, color="C1", ls="--", label=r"$W$ climber drives", **_style(len(w)))
        ax.legend(fontsize=8, loc="best")
    ax.set_ylabel("energy (J)")
    ax.set_title("change of total energy and work done by the climber drives", fontsize=10, loc="left")
    ax = axes[2, 0]
    if "energy" in d and len(d["energy"]):
        e = np.asarray(d["energy"], float)
        w = np.asarray(d.get("climber_work", np.zeros_like(e)), float)
        ax.plot(t, e - e[0] - w, color="C2", **_style(len(e)))
    ax.set_ylabel(r"$E - E_0 - W$ (J)")
    damping = result.scenario.data["tether"].get("damping", 0.0)
    note = "" if not damping else f" (damping = {damping:g}: dissipation included)"
    ax.set_title("energy balance residual" + note, fontsize=10, loc="left")
    for row in range(3):
        axes[row, 0].grid(True, alpha=0.3)
        _no_offset(axes[row, 0])
    _finish_time_axis(axes[-1, 0], unit)
    fig.suptitle(_title(result, "conservation diagnostics"), fontsize=11)
    return _save(fig, path)


# ----- public API -----------------------------------------------------------------
def plot_result(result, out_dir, compare=None, label: str | None = None,
                compare_label: str | None = None) -> list[Path]:
    """Write the standard figures of a run into ``out_dir``; returns their paths.

    ``compare`` (another Result, e.g. the single-tether reference) is drawn dashed: every
    tether against tether 1 of a single-tether compare run, otherwise tether by tether.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = [
        _plot_libration(result, "alpha", out / "libration_alpha.png", compare, label, compare_label),
        _plot_libration(result, "beta", out / "libration_beta.png", compare, label, compare_label),
        _plot_tension(result, out / "tension.png", compare, label, compare_label),
        plot_geometry(result, out / "geometry.png", compare, label, compare_label),
    ]
    if _n_tethers(result) >= 2:
        files.append(_plot_separation(result, out / "separation.png"))
    files.append(_plot_energy(result, out / "energy.png"))
    return files


def plot_compare_alpha(results: dict, out_path, title: str | None = None) -> Path:
    """Overlay the in-plane angles of several runs, one subplot per (tether, line)."""
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    keys = sorted({(j, i) for r in results.values() for j, ls in _libration_lines(r, "alpha").items() for i in ls})
    if not keys:
        keys = [(1, 1)]
    n = len(keys)
    ncols = 2 if n > 1 else 1
    nrows = math.ceil(n / ncols)
    fig, axes = _new_figure(nrows, ncols, width=6.0 * ncols, height_per_row=2.8)
    scale, unit = _time_scale(*results.values())
    for idx, (j, i) in enumerate(keys):
        ax = axes[idx // ncols, idx % ncols]
        for c, (lab, r) in enumerate(results.items()):
            name = f"tether[{j}].alpha[{i}]"
            if name in r.series:
                y = np.degrees(r.series[name])
                ax.plot(r.time / scale, y, color=_COLORS[c % 10], ls=["-", "--", "-.", ":"][c % 4], lw=1.2,
                        label=f"{lab}" + ("" if r.status == "completed" else f" [{r.status}]"), **_style(len(y)))
        ax.set_title(rf"$\alpha_{{{i},{j}}}$ (tether {j}, line {i})", fontsize=10, loc="left")
        ax.set_ylabel("deg")
        ax.grid(True, alpha=0.3)
        _no_offset(ax)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="best")
    for idx in range(n, nrows * ncols):
        axes[idx // ncols, idx % ncols].set_visible(False)
    for col in range(ncols):
        last = max(r for r in range(nrows) if r * ncols + col < n) if any(r * ncols + col < n for r in range(nrows)) else nrows - 1
        _finish_time_axis(axes[last, col], unit)
        axes[last, col].xaxis.set_tick_params(labelbottom=True)
    fig.suptitle(title or "in-plane libration angles: " + ", ".join(results), fontsize=11)
    return _save(fig, out_path)


def plot_ensemble(ens, out_path) -> Path:
    """An ensemble (:mod:`pse_taichi.analysis.ensemble`): the libration line with the largest peak
    |alpha|, for every member, one colour per time step, contacts marked; below, the spread
    of alpha over the members against the horizon bound (log scale)."""
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = _new_figure(2, 1, width=9.0, height_per_row=3.2)
    scale, unit = _time_unit(max(float(m["time"][-1]) for runs in ens.runs.values() for m in runs))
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
    m_ = _LINE_RE.match(name)
    label = rf"$\alpha_{{{m_.group(3)},{m_.group(1)}}}$" if m_ else name
    top.set_ylabel(f"{label} deg")
    top.legend(handles=handles + [Line2D([], [], ls="", marker="x", color="k", label="first contact")],
               fontsize=8, loc="best")
    bottom.axhline(ens.bound, color="k", ls="--", lw=0.8)
    bottom.text(0.01, ens.bound, f" {ens.bound:g} rad", transform=bottom.get_yaxis_transform(),
                va="bottom", fontsize=8)
    bottom.set_ylabel("spread of alpha, rad")
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
    _finish_time_axis(bottom, unit)
    fig.suptitle(f"{ens.source}: ensemble of {len(ens.displacements)} runs, nudges of {ens.eps:g} m "
                 "(spread: max over lines of the std over members)", fontsize=10)
    return _save(fig, out_path)
