"""Figures of a run: files written, valid PNGs, robust to short or stopped runs, readable
(plain tick labels, scale factors in the labels, one time unit, no empty beta panel),
compare lines paired by meaning, and written in a fraction of the simulation time."""
from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
from suites import matrix

from pse_taichi import Scenario, simulate
from pse_taichi.plotting import (PLANAR_BETA, figures, pair_lines, parse_output_name, plot_compare_alpha,
                                 plot_geometry, plot_result, time_unit)
from pse_taichi.plotting import _fig_compare_alpha, _scale
from pse_taichi.simulation import Event

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SHORT = {"solver.t_end": 60.0, "solver.output_interval": 10.0}
PLANAR_NAMES = ["libration_alpha.png", "libration_chord.png", "tension.png", "geometry.png", "separation.png", "energy.png"]


@pytest.fixture(scope="module")
def runs():
    main = simulate(Scenario.load("C").with_overrides(SHORT))
    ref = simulate(Scenario.load("single").with_overrides(SHORT))
    return main, ref


def _check_png(path, min_bytes=8_000):
    import matplotlib.image as mpimg

    assert path.is_file(), path
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, path
    assert len(data) > min_bytes, (path, len(data))
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] >= 300 and img.shape[1] >= 300, img.shape
    assert float(np.std(img[..., :3])) > 0.01, "blank image"


def _truncate(result, n_rows: int, status: str, message: str, events=None):
    """A copy of ``result`` that kept only its first n_rows outputs (a run that stopped early)."""
    snap = result.snapshots
    off = snap["snap_offsets"]
    n_nodes = int(off[n_rows])
    snaps = {"snap_time": snap["snap_time"][:n_rows], "snap_offsets": off[:n_rows + 1]}
    for k, v in snap.items():
        if k not in snaps:
            snaps[k] = v[:n_nodes]
    return dataclasses.replace(
        result, time=result.time[:n_rows], series={k: v[:n_rows] for k, v in result.series.items()},
        diagnostics={k: v[:n_rows] for k, v in result.diagnostics.items()}, snapshots=snaps,
        status=status, message=message, events=list(events if events is not None else result.events))


def _stretched(result, factor: float):
    """The same run with every time multiplied by ``factor`` (a longer run, for the time unit)."""
    snaps = dict(result.snapshots, snap_time=result.snapshots["snap_time"] * factor)
    return dataclasses.replace(result, time=result.time * factor, snapshots=snaps)


def _with_beta(result, amplitude: float):
    """The run with an out-of-plane wobble of ``amplitude`` rad added to every beta line."""
    series = dict(result.series)
    for name in result.names:
        p = parse_output_name(name)
        if p is not None and p.quantity == "beta":
            series[name] = series[name] + amplitude * np.sin(result.time / 7.0 + p.index)
    return dataclasses.replace(result, series=series)


def _label_factor(label: str) -> float:
    """The power of ten that an axis label puts on its values ('α (10⁻³ deg)' -> 1e-3)."""
    m = re.search("10([⁻⁰¹²³⁴⁵⁶⁷⁸⁹]+)", label)
    return 10.0 ** int(m.group(1).translate(str.maketrans("⁻⁰¹²³⁴⁵⁶⁷⁸⁹", "-0123456789"))) if m else 1.0


def _drawn(result, **kw) -> dict:
    out = {}
    for name, fig in figures(result, **kw):
        fig.canvas.draw()
        out[name] = fig
    return out


def test_plot_result_with_compare(runs, tmp_path):
    import matplotlib.pyplot as plt

    main, ref = runs
    out = tmp_path / "figs" / "C"           # created by plot_result
    open_before = len(plt.get_fignums())
    files = plot_result(main, out, compare=ref, label="C (parallel)", compare_label="single tether")
    assert len(plt.get_fignums()) == open_before      # nothing left in pyplot's registry
    assert [f.name for f in files] == PLANAR_NAMES
    for f in files:
        assert f.parent == out
        _check_png(f)


def test_single_tether_has_no_separation_figure(runs, tmp_path):
    _main, ref = runs
    files = plot_result(ref, tmp_path)
    assert [f.name for f in files] == [n for n in PLANAR_NAMES if n != "separation.png"]
    for f in files:
        _check_png(f)


def test_one_row_and_stopped_runs_still_plot(runs, tmp_path):
    main, ref = runs
    one = _truncate(main, 1, "failed", "Newton did not converge at t = 1 s")
    files = plot_result(one, tmp_path / "one", compare=_truncate(ref, 1, "failed", "x"))
    assert len(files) == 6
    for f in files:
        _check_png(f, min_bytes=4_000)
    # a compare run that stopped before the run: its curves are shorter
    short = _truncate(ref, 3, "failed", "x")
    files = plot_result(main, tmp_path / "short_ref", compare=short)
    assert len(files) == 6
    # its configuration only at the snapshot times it reached, not its last one repeated
    geo = dict(figures(main, compare=short))["geometry.png"].axes[0]
    dashed = [ln for ln in geo.get_lines() if ln.get_linestyle() == "--"]
    shown = [t.get_text() for t in geo.get_legend().get_texts()]
    n_times = sum(t.startswith("t = ") for t in shown)
    assert shown[:n_times] == ["t = 0 s", "t = 20 s", "t = 40 s", "t = 60 s"]
    assert len(dashed) == 2 and "single (2 of the times)" in shown, shown   # it reached t = 20 s
    # a run stopped at a (made-up) contact: the event is marked on the separation figure
    ev = Event(float(main.time[3]), "contact", {"tethers": "1-2", "p_a": 5e5, "p_b": 5.1e5, "distance": 1e-3,
                                                 "passed_through": True})
    stopped = _truncate(main, 4, "contact", f"stopped at the first contact: {ev}", events=[ev])
    files = plot_result(stopped, tmp_path / "contact", compare=ref)
    assert (tmp_path / "contact" / "separation.png") in files
    for f in files:
        _check_png(f)


def test_geometry_without_cm_diagnostics(runs, tmp_path):
    """Snapshots alone (e.g. an NPZ without diag.cm_*): the CoM is rebuilt from the nodes."""
    main, _ref = runs
    diag = {k: v for k, v in main.diagnostics.items() if not k.startswith("cm_")}
    res = dataclasses.replace(main, diagnostics=diag)
    path = plot_geometry(res, tmp_path / "geometry.png")
    _check_png(path)


def test_plot_compare_alpha(runs, tmp_path):
    main, ref = runs
    path = plot_compare_alpha({"dt = 1 s": main, "single": ref}, tmp_path / "sub" / "alpha.png")
    assert path == tmp_path / "sub" / "alpha.png"
    _check_png(path)


# ----- readable at a glance ---------------------------------------------------------------
def test_no_offset_text_and_plain_tick_labels(runs):
    """Small drifts (H_z ~1e-12) and large energies (~1e7 J) would get matplotlib's offset
    text ('1e-12' / '1e7') over their axes; the scale sits in the label instead and every
    tick label is a plain number."""
    main, ref = runs
    for name, fig in _drawn(_with_beta(main, 3e-6), compare=ref).items():
        for ax in fig.axes:
            for axis in (ax.xaxis, ax.yaxis):
                assert axis.get_offset_text().get_text() == "", (name, ax.get_title(), axis.get_offset_text())
                for t in axis.get_ticklabels():
                    s = t.get_text()
                    assert "e" not in s.lower() and "10" + "⁻" not in s and "×" not in s, (name, ax.get_title(), s)
    energy = _drawn(main)["energy.png"]
    drift_ax = energy.axes[0]
    f = _label_factor(drift_ax.get_ylabel())      # the drift's power of ten, e.g. '(10⁻¹⁵)'
    assert f <= 1e-9, drift_ax.get_ylabel()
    ys = np.concatenate([ln.get_ydata() for ln in drift_ax.get_lines()])
    assert 1.0 <= np.max(np.abs(ys)) < 1e3   # plotted in the units of its label
    h = main.diagnostics["angular_momentum_z"]
    assert np.max(np.abs(ys)) * f == pytest.approx(np.max(np.abs((h - h[0]) / h[0])))


def test_scale_factors():
    assert _scale([1.2e7, -3.0], "J") == (1e6, "MJ")
    assert _scale([1773.0], "N") == (1.0, "N")           # four digits are kept
    assert _scale([2.5e4], "N") == (1e3, "kN")
    assert _scale([1.6e-3], "m") == (1e-3, "mm")
    f, u = _scale([-9.9e-12], "")
    assert f == pytest.approx(1e-12) and u == "10⁻¹²"
    assert _scale([7.0], "deg") == (1.0, "deg")
    f, u = _scale([3e-5], "deg")
    assert f == pytest.approx(1e-6) and u == "10⁻⁶ deg"
    assert _scale([0.0], "N") == (1.0, "N")


@pytest.mark.parametrize("span, unit", [(60.0, "s"), (900.0, "s"), (3000.0, "min"), (10800.0, "min"),
                                        (16000.0, "h")])
def test_time_unit_follows_the_span(span, unit):
    assert time_unit(span)[1] == unit


@pytest.mark.parametrize("factor, unit", matrix([(1.0, "s"), (100.0, "min"), (300.0, "h")],
                                                 default=[(1.0, "s"), (300.0, "h")]))
def test_one_time_unit_per_figure_set(runs, factor, unit):
    """60 s, 6000 s and 18000 s runs: every time axis (and the snapshot legend) in s, min or h."""
    main, ref = runs
    figs = _drawn(_stretched(main, factor), compare=_stretched(ref, factor))
    labels = {ax.get_xlabel() for fig in figs.values() for ax in fig.axes if ax.get_xlabel().startswith("time")}
    assert labels == {f"time ({unit})"}
    geo = figs["geometry.png"].axes[0].get_legend()
    times = [t.get_text() for t in geo.get_texts() if t.get_text().startswith("t = ")]
    assert len(times) >= 2 and all(t.endswith(f" {unit}") for t in times), times
    for fig in figs.values():    # the plotted time ends at the run's end in that unit
        for ax in fig.axes:
            if ax.get_xlabel().startswith("time") and ax.get_lines():
                t_end = max(np.max(ln.get_xdata()) for ln in ax.get_lines() if len(ln.get_xdata()) > 3)
                assert t_end == pytest.approx(main.time[-1] * factor / time_unit(main.time[-1] * factor)[0])


def test_planar_beta_is_one_line_of_text(runs):
    main, _ref = runs
    assert max(np.max(np.abs(main.series[n])) for n in main.names if ".beta[" in n) < PLANAR_BETA
    figs = _drawn(main)
    assert "libration_beta.png" not in figs
    texts = [t.get_text() for t in figs["libration_alpha.png"].texts]
    assert any("planar" in t and "β" in t for t in texts), texts
    # an out-of-plane motion gets its beta figure, one panel per tether, the wobble drawn
    figs = _drawn(_with_beta(main, 1e-4))
    assert list(figs)[:2] == ["libration_alpha.png", "libration_beta.png"]
    beta = figs["libration_beta.png"]
    assert len(beta.axes) == 2
    amp = max(np.max(np.abs(ln.get_ydata())) for ax in beta.axes for ln in ax.get_lines())
    assert all("10⁻³ deg" in ax.get_ylabel() for ax in beta.axes), [ax.get_ylabel() for ax in beta.axes]
    assert amp * 1e-3 == pytest.approx(np.degrees(1e-4), rel=0.05)   # 5.7e-3 deg drawn as 5.7
    assert not any("planar" in t.get_text() for t in figs["libration_alpha.png"].texts)


# ----- compare: lines paired by meaning ----------------------------------------------------
def test_parse_output_name():
    assert parse_output_name("tether[2].alpha[3]") == ("alpha", 2, 3)
    assert parse_output_name("tether[1].beta[12]") == ("beta", 1, 12)
    assert parse_output_name("tether[2].climber[1].position") == ("climber_position", 2, 1)
    assert parse_output_name("tether[1].tension_top") == ("tension_top", 1, None)
    assert parse_output_name("tether[1].tension_bottom") == ("tension_bottom", 1, None)
    assert parse_output_name("separation[1]") == ("separation", 1, None)
    assert parse_output_name("separation_min") == ("separation_min", None, None)
    assert parse_output_name("contact") == ("contact", None, None)
    for bad in ("time", "tether[1].alpha", "tether[x].alpha[1]", "tether[1].alpha[1].x", "energy"):
        assert parse_output_name(bad) is None, bad


def test_pair_lines_by_end_points():
    assert pair_lines([1, 2, 3], [1, 2]) == {1: 1, 2: None, 3: 2}        # L against J
    assert pair_lines([1, 2], [1, 2, 3]) == {1: 1, 2: 3}                 # J against L
    assert pair_lines([1, 2, 3], [1, 2, 3]) == {1: 1, 2: 2, 3: 3}
    assert pair_lines([1, 2, 3, 4], [1, 2, 3]) == {1: 1, 2: None, 3: None, 4: 3}
    assert pair_lines([1], [1, 2]) == {1: None}                          # no climber: main-sub
    assert pair_lines([1, 2], []) == {1: None, 2: None}


def test_compare_L_against_J_pairs_top_with_top_and_bottom_with_bottom(run_case):
    """Case L (2 climbers, 3 lines per tether) against J (1 climber, 2 lines): J's bottom
    line is drawn against L's bottom line (3), never against the middle line (2)."""
    L = run_case("L", **SHORT)
    J = run_case("J", **SHORT)
    fig = dict(figures(L, compare=J))["libration_alpha.png"]
    for row, j in enumerate((1, 2)):
        ax = fig.axes[row]
        solid = {ln.get_color(): ln for ln in ax.get_lines() if ln.get_linestyle() == "-"}
        dashed = {ln.get_color(): ln for ln in ax.get_lines() if ln.get_linestyle() == "--"}
        assert len(solid) == 3 and len(dashed) == 2
        f = _label_factor(ax.get_ylabel())   # 60 s of libration: 10^-k deg
        by_line = {}
        for col, ln in solid.items():
            i = next(i for i in (1, 2, 3) if np.allclose(ln.get_ydata() * f, np.degrees(L[f"tether[{j}].alpha[{i}]"])))
            by_line[i] = col
        assert sorted(by_line) == [1, 2, 3]
        for i_L, i_J in ((1, 1), (3, 2)):
            np.testing.assert_allclose(dashed[by_line[i_L]].get_ydata() * f, np.degrees(J[f"tether[{j}].alpha[{i_J}]"]))
        assert by_line[2] not in dashed
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert any("climber–climber, unpaired" in t for t in labels), labels
    assert "top with top, bottom with bottom" in fig._suptitle.get_text()


def test_plot_compare_alpha_panels_by_kind_of_line(run_case, tmp_path):
    """L and J overlaid: one row per tether, panels top / middle / bottom line; J's bottom
    line (2) shares the panel of L's bottom line (3), L's middle line is alone."""
    import matplotlib.image as mpimg

    L = run_case("L", **SHORT)
    J = run_case("J", **SHORT)
    path = plot_compare_alpha({"L": L, "J": J}, tmp_path / "alpha.png")
    img = mpimg.imread(path)
    assert img.shape[1] > img.shape[0]          # 3 panels wide, 2 rows
    fig = _fig_compare_alpha({"L": L, "J": J})
    panels = {ax.get_title(loc="left"): sorted(t.get_text() for t in ax.get_legend().get_texts())
              for ax in fig.axes if ax.get_visible()}
    assert panels == {f"tether {j}, {kind}": labels for j in (1, 2) for kind, labels in (
        ("main sat.–climber", ["J (line 1)", "L (line 1)"]), ("climber–climber", ["L (line 2)"]),
        ("climber–sub-sat.", ["J (line 2)", "L (line 3)"]))}


def test_cli_run_L_compare_J_writes_the_paired_figures(tmp_path, capsys):
    """`pse run L --plot DIR --compare J`: the command line hands both runs to plot_result."""
    from pse_taichi.cli import main

    rc = main(["run", "L", "--t-end", "30", "--out", str(tmp_path / "L.csv"), "--plot", str(tmp_path / "figs"),
               "--compare", "J"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "compare run J: completed" in out
    for name in PLANAR_NAMES:
        assert f"wrote {tmp_path / 'figs' / name}" in out
        _check_png(tmp_path / "figs" / name)


# ----- time -------------------------------------------------------------------------------------
_FIGURES_AND_REFERENCE = """
import sys, time
import numpy as np
from matplotlib.figure import Figure
from pse_taichi import Scenario, simulate
from pse_taichi.plotting import DPI, plot_result
out = sys.argv[1]
res = simulate(Scenario.load("C"))
n = len(res.time)


def reference():
    t = np.linspace(0.0, 1.0, n)
    for f in range(6):
        fig = Figure(figsize=(10.0, 8.0), dpi=DPI)
        for a in range(4):
            ax = fig.add_subplot(2, 2, a + 1)
            for k in range(4):
                ax.plot(t, np.sin((k + 1) * 7.0 * t + f + a))
            ax.set_xlabel("time")
            ax.set_ylabel("value")
            ax.grid(True)
        fig.savefig(f"{out}/reference{f}.png", dpi=DPI, pil_kwargs={"compress_level": 3})


reference()                       # matplotlib's fonts and renderer loaded
t_ref, t_plot = [], []
for _ in range(3):
    t0 = time.perf_counter()
    reference()
    t_ref.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    files = plot_result(res, out)
    t_plot.append(time.perf_counter() - t0)
print(len(files), min(t_ref), min(t_plot))
"""


@pytest.mark.slow
def test_figures_cost_what_plain_figures_of_their_size_cost(tmp_path):
    """Case C's six figures over its full transfer (16 000 s, 1 601 rows), against six
    plain matplotlib figures of their size and dpi, four panels of four lines of as many
    points each, in one fresh process (the least of three alternating rounds each).  Both
    are matplotlib's Agg drawing, so their ratio travels between machines (one against
    the transfer's own wall would not: on a machine whose kernels run faster than its
    matplotlib draws, the figures' share of a run grows without their getting dearer).
    The standard figures cost 0.5-0.85 of the reference; the bound fails on figures about
    twice as dear."""
    import os
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-c", _FIGURES_AND_REFERENCE, str(tmp_path)], capture_output=True,
                       text=True, timeout=600, env=dict(os.environ, MPLBACKEND="Agg"))
    assert p.returncode == 0, p.stderr[-3000:]
    n, t_ref, t_plot = p.stdout.split()[-3:]
    t_ref, t_plot = float(t_ref), float(t_plot)
    assert int(n) == 6
    assert t_plot <= 1.5 * t_ref, f"figures {t_plot:.2f} s vs the plain figures' {t_ref:.2f} s"


# ----------------------------------------------------------------- labels kept, empty panels said
def _label_box(fig, ax):
    fig.canvas.draw()
    return ax.yaxis.label.get_window_extent(fig.canvas.get_renderer()), ax.yaxis.get_tightbbox()


@pytest.mark.parametrize("words", [6, 12, 30])
def test_a_long_y_label_stays_inside_the_figure(tmp_path, words):
    """The design's convergence.png: "score (residual in rad, peak in rad, time in s:
    unscaled)" ran past the top and bottom of a 2.8 in panel; it is wrapped, and the panel
    moves right where the lines would reach past the left edge."""
    from pse_taichi.analysis.design import _figure
    from pse_taichi.plotting import save_figure

    fig, ax = _figure(axes_h=2.8)
    ax.semilogy([1, 2, 3], [1e-12, 1e-3, 1.0])
    text = " ".join(["residual in rad"] * words)
    ax.set_ylabel(text)
    save_figure(fig, tmp_path / "c.png")
    label, axis = _label_box(fig, ax)
    w, h = fig.get_figwidth() * fig.dpi, fig.get_figheight() * fig.dpi
    assert 0 <= label.y0 and label.y1 <= h and 0 <= axis.x0 and label.x1 < w
    assert ax.yaxis.label.get_text().replace("\n", " ") == text          # wrapped, not cut


def test_a_label_that_fits_is_left_alone(tmp_path):
    from pse_taichi.analysis.design import _figure
    from pse_taichi.plotting import save_figure

    fig, ax = _figure(axes_h=2.8)
    ax.plot([1, 2], [1, 2])
    ax.set_ylabel("score (objectives / their values as given)")
    left = ax.get_position().x0
    save_figure(fig, tmp_path / "c.png")
    assert ax.yaxis.label.get_text() == "score (objectives / their values as given)"
    assert ax.get_position().x0 == left


def test_an_empty_sweep_panel_says_no_data(tmp_path):
    """A sweep whose runs never touch: its contact-time panel has no point to draw."""
    from pse_taichi.analysis.sweep import METRICS_PLOTTED, plot_sweep
    from pse_taichi.plotting import new_figure, save_figure

    rows = [{"climber.1.delay": d, "climber.2.delay": 2 * d,
             **{m: (1.0 + d if "contact" not in m else "") for m, _l in METRICS_PLOTTED}} for d in (0.0, 10.0, 20.0)]
    import matplotlib.image as mpimg

    files = plot_sweep(rows, ["climber.1.delay", "climber.2.delay"], tmp_path)   # the contact map: colour bars
    assert [f.name for f in files] == ["sweep_vs_climber.1.delay.png", "sweep_vs_climber.2.delay.png",
                                       "contact_map.png"]
    assert all(mpimg.imread(f).shape[0] > 300 for f in files)
    fig, axes = new_figure(2, 1)
    axes[0, 0].plot([0, 1], [np.nan, np.nan], "o")
    axes[1, 0].plot([0, 1], [0, 1])
    save_figure(fig, tmp_path / "e.png")
    assert [t.get_text() for t in axes[0, 0].texts] == ["no data"] and not axes[1, 0].texts


def test_the_figures_of_a_run_have_no_empty_panel(runs):
    for name, fig in figures(runs[0]):
        from pse_taichi.plotting import _mark_empty

        _mark_empty(fig)
        assert not [t for ax in fig.axes for t in ax.texts if t.get_text() == "no data"], name
