"""libration_chord.png: the tethers' chord angles, pitch and (out of plane) roll."""
import dataclasses

import numpy as np
import pytest

from pse_taichi import Scenario, simulate
from pse_taichi.plotting import figures

SHORT = {"solver.t_end": 300.0, "solver.output_interval": 10.0}


@pytest.fixture(scope="module")
def runs():
    return simulate(Scenario.load("C").with_overrides(SHORT)), simulate(Scenario.load("single").with_overrides(SHORT))


def _factor(label: str) -> float:
    """The power of ten an axis label puts on its values ('θ (10⁻³ deg)' -> 1e-3)."""
    import re

    m = re.search("10([⁻⁰¹²³⁴⁵⁶⁷⁸⁹]+)", label)
    return 10.0 ** int(m.group(1).translate(str.maketrans("⁻⁰¹²³⁴⁵⁶⁷⁸⁹", "-0123456789"))) if m else 1.0


def test_a_planar_run_draws_the_pitch_of_every_tether(runs):
    main, _ref = runs
    figs = dict(figures(main))
    names = list(figs)
    assert names.index("libration_chord.png") == names.index("libration_alpha.png") + 1
    fig = figs["libration_chord.png"]
    assert len(fig.axes) == 1 and any("planar" in t.get_text() for t in fig.texts)
    ax = fig.axes[0]
    f = _factor(ax.get_ylabel())
    lines = ax.get_lines()
    assert len(lines) == 2
    for j, ln in enumerate(lines, start=1):
        np.testing.assert_allclose(ln.get_ydata() * f, np.degrees(main[f"tether[{j}].pitch"]), rtol=1e-12)
        assert f"tether {j}" in ln.get_label()


def test_an_out_of_plane_run_gets_a_roll_panel_on_its_own_scale(runs):
    main, _ref = runs
    series = dict(main.series)
    for j in (1, 2):           # the tethers out of the orbit plane: their lines and their chord
        wobble = 1e-5 * np.sin(main.time / 50.0 + j)
        series.update({f"tether[{j}].beta[{i}]": wobble for i in (1, 2)}, **{f"tether[{j}].roll": wobble})
    fig = dict(figures(dataclasses.replace(main, series=series)))["libration_chord.png"]
    pitch, roll = fig.axes
    assert "pitch" in pitch.get_title(loc="left") and "roll" in roll.get_title(loc="left")
    f = _factor(roll.get_ylabel())
    assert f == 1e-6 and _factor(pitch.get_ylabel()) == 1e-3  # 5.7e-4 deg drawn as 573, the pitch in 10^-3 deg
    for j, ln in enumerate(roll.get_lines(), start=1):
        np.testing.assert_allclose(ln.get_ydata() * f, np.degrees(series[f"tether[{j}].roll"]), rtol=1e-12)


def test_a_single_tether_compare_run_is_drawn_once(runs):
    main, ref = runs
    ax = dict(figures(main, compare=ref))["libration_chord.png"].axes[0]
    dashed = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
    assert len(dashed) == 1
    f = _factor(ax.get_ylabel())
    np.testing.assert_allclose(dashed[0].get_ydata() * f, np.degrees(ref["tether[1].pitch"]), rtol=1e-12)
