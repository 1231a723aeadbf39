"""Figures of a run: files written, valid PNGs, robust to short or stopped runs."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pse_taichi import Scenario, simulate
from pse_taichi.plotting import plot_compare_alpha, plot_geometry, plot_result
from pse_taichi.simulation import Event

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SHORT = {"solver.t_end": 60.0, "solver.output_interval": 10.0}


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


def test_plot_result_with_compare(runs, tmp_path):
    import matplotlib.pyplot as plt

    main, ref = runs
    out = tmp_path / "figs" / "C"           # created by plot_result
    open_before = len(plt.get_fignums())
    files = plot_result(main, out, compare=ref, label="C (parallel)", compare_label="single tether")
    assert len(plt.get_fignums()) == open_before      # nothing left in pyplot's registry
    names = [f.name for f in files]
    assert names == ["libration_alpha.png", "libration_beta.png", "tension.png", "geometry.png",
                     "separation.png", "energy.png"]
    for f in files:
        assert f.parent == out
        _check_png(f)


def test_single_tether_has_no_separation_figure(runs, tmp_path):
    _main, ref = runs
    files = plot_result(ref, tmp_path)
    assert "separation.png" not in [f.name for f in files]
    assert len(files) == 5
    for f in files:
        _check_png(f)


def test_one_row_and_stopped_runs_still_plot(runs, tmp_path):
    main, ref = runs
    one = _truncate(main, 1, "failed", "Newton did not converge at t = 1 s")
    files = plot_result(one, tmp_path / "one", compare=_truncate(ref, 1, "failed", "x"))
    assert len(files) == 6
    for f in files:
        _check_png(f, min_bytes=4_000)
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
