"""A reel's rate set at run time (:meth:`Simulation.set_reel_rate`, the FMU's reel inputs):
the same run as a scenario whose profile jumps to that rate then, the reel's stops and
the refusals."""
import math

import numpy as np
import pytest

from pse_taichi import Scenario, Simulation

L = 1.0e6
T0, T_END = 200.0, 700.0       # s: the rate is set at T0


def _scenario(end: str, profile, remesh=False, elements=2, max_length=L + 1500.0) -> Scenario:
    """Case `single` (its climber 900 km -> 100 km at 50 m/s) with a reel at ``end``
    following ``profile``; ``max_length``: paying out 5 m/s from T0 reaches it at 500 s."""
    d = dict(Scenario.load("single").data)
    d["tether"] = {**d["tether"], "elements": elements}
    d["mesh"] = {**d["mesh"], "remesh": remesh}
    d["reel"] = [{"tether": 1, "end": end, "min_length": 9.0e5, "max_length": max_length, "profile": profile}]
    return Scenario(d)


def _rows(sim: Simulation, times, at=None) -> list[dict]:
    """The outputs and the state at each of ``times``; ``at(sim)`` is called at T0."""
    rows = []
    for t in times:
        sim.advance(t)
        if t == T0 and at is not None:
            at(sim)
        rows.append({**sim.outputs(), "q": sim.q.copy(), "v": sim.v.copy(), "work": sim.climber_work})
    return rows


@pytest.mark.parametrize("end", ["bottom", "top"])
def test_a_rate_set_at_t0_is_the_profile_that_jumps_to_it_bit_for_bit(end):
    """Paying out 5 m/s from T0 up to max_length (reached at 500 s, where the reel stops)."""
    times = [100.0, T0, 300.0, 450.0, 500.0, 600.0, T_END]
    jump = _rows(Simulation(_scenario(end, [[0.0, 0.0], [T0, 0.0], [T0, 5.0]])), times)
    sim = Simulation(_scenario(end, [[0.0, 0.0]]))
    hits = []
    fed = _rows(sim, times, at=lambda s: hits.append(s.set_reel_rate(0, end, 5.0)))
    assert hits == [T0 + 1500.0 / 5.0]
    for t, a, b in zip(times, jump, fed):
        for k in a:
            assert np.array_equal(a[k], b[k], equal_nan=True), f"{k} at t = {t} s"
    length = [r["tether[1].length"] for r in fed]
    assert length[1] == L and length[-1] == L + 1500.0 and length[-2] == L + 1500.0


def test_the_reel_stops_where_its_end_element_keeps_a_tenth_on_a_fixed_mesh():
    """The end element runs from the climber (900 km, its track narrowed to 900 km at most)
    to the end: reeling in stops a tenth of its initial 100 km beyond the track."""
    sim = Simulation(_scenario("bottom", [[0.0, 0.0]]))
    reel = sim.reel(0, "bottom")
    assert sim.reel_limits(reel) == (999000.0 + 1.0e4, L + 1500.0)   # the climber's whole track
    sim.set_climber_limits(0, 1.0e5, 9.0e5)
    assert sim.reel_limits(reel) == (9.1e5, L + 1500.0)
    t_hit = sim.set_reel_rate(0, "bottom", -100.0)
    assert t_hit == (9.1e5 - L) / -100.0
    assert reel.drive.position(t_hit + 50.0) == 9.1e5


def test_with_remeshing_the_reel_end_keeps_off_the_climbers_track():
    sim = Simulation(_scenario("top", [[0.0, 0.0]], remesh=True, elements=8))
    reel = sim.reel(0, "top")
    keep = 0.5 * sim.rule.min_ratio * sim.rule.standard[0]
    assert sim.set_climber_limits(0, 8.0e4, 9.5e5) == (8.0e4, 9.5e5)
    assert sim.reel_limits(reel) == (-1500.0, 8.0e4 - keep) and 0.0 < 8.0e4 - keep < 1.0e5
    assert sim.set_reel_rate(0, "top", -10.0) == (8.0e4 - keep) / 10.0


def test_refusals_change_nothing():
    sim = Simulation(_scenario("bottom", [[0.0, 0.0]]))
    before = sim.reel(0, "bottom").drive.state()
    c_ax = math.sqrt(72e9 / 1440.0)
    for rate in (math.nan, math.inf, c_ax, -c_ax):
        with pytest.raises(ValueError, match="must be finite and below the tether's axial wave speed"):
            sim.set_reel_rate(0, "bottom", rate)
    with pytest.raises(ValueError, match="no reel at the 'top' end of tether 0 .* the bottom of tether 0"):
        sim.set_reel_rate(0, "top", 1.0)
    assert sim.reel(0, "bottom").drive.state() == before
