"""Climber motion profiles (SPEC 8): speed-time tables, the ``accel`` trapezoid, their
validation, their integration (smooth: no impulse path, the scheme's order) and the rigid
limit with ramps in both directions.

The physics the rigid-limit test rests on: a tension-only tether can pull a climber up
as hard as the drive likes (the element above it stretches), but it can pull it down
only with the tension of the element below, ~150 N here (the sub-satellite's gravity
gradient), i.e. at most ~0.1 m/s^2 for a 1500 kg climber.  A downward start faster than
that slackens the element above the climber until the climber's spatial motion catches
up with its material coordinate, however stiff the tether: 0 -> 50 m/s in 100 s (0.5
m/s^2) still leaves the downward start 4 % of the peak off the rigid dumbbell (rods push),
while 0 -> 50 m/s in 1000 s (0.05 m/s^2) follows it within 1 % both ways.
"""
import functools

import numpy as np
import pytest

from dumbbell_reference import Dumbbell
from pse_taichi import Scenario, ScenarioError, Simulation, simulate
from pse_taichi.core.drives import ProfileError, ScheduleDrive, trapezoid
from test_rigid_limit import relative_error

UP = {"climber.1.start": 900e3, "climber.1.stop": 100e3, "climber.1.speed": 50.0}
DOWN = {"climber.1.start": 100e3, "climber.1.stop": 900e3, "climber.1.speed": -50.0}


# ----------------------------------------------------------------------------- drives
def test_trapezoid_reaches_the_stop_at_rest_with_continuous_speed():
    tab = trapezoid(900e3, 100e3, 50.0, 0.05, delay=30.0, decel=0.1)
    assert tab[0] == [30.0, 0.0] and tab[1] == [1030.0, 50.0] and tab[-1][1] == 0.0
    d = ScheduleDrive(900e3, 100e3, 0.0, profile=tab)
    assert d.speed_jumps() == []
    assert d.position(0.0) == 900e3 and d.position(30.0) == 900e3
    assert d.position(1030.0) == pytest.approx(900e3 - 25e3, abs=1e-6)      # v^2 / (2 a)
    t_arr = d.arrival()
    assert t_arr == pytest.approx(30.0 + 1000.0 + (800e3 - 25e3 - 12.5e3) / 50.0 + 500.0)
    assert d.position(t_arr) == pytest.approx(100e3, abs=1e-6) and d.position(t_arr + 1e4) == d.position(t_arr)
    for t in (30.0, 1030.0, t_arr - 500.0, t_arr):          # the speed is continuous at every breakpoint
        assert d.rate(t - 1e-7) == pytest.approx(d.rate(t), abs=1e-6)
    # too short for the cruise speed: a triangle that still stops there
    tri = ScheduleDrive(500e3, 490e3, 0.0, profile=trapezoid(500e3, 490e3, 50.0, 0.05))
    assert max(abs(r) for r in tri.rates) < 50.0 and tri.position(tri.arrival()) == pytest.approx(490e3, abs=1e-6)


def test_profile_with_pause_and_reversal():
    """Pauses and reversals are rows of the table; the extent covers the turning points."""
    tab = [[0, 0], [100, 60], [4000, 60], [4100, 0], [5000, 0], [5100, -20], [6000, -20], [6100, 60]]
    d = ScheduleDrive(900e3, 100e3, 0.0, profile=tab)
    p_pause = d.position(4100.0)
    assert d.position(5000.0) == p_pause                     # the pause
    lo, hi = d.extent()
    assert hi == 900e3 and lo == pytest.approx(100e3)
    assert d.position(6050.0) > p_pause                      # the reversal went back down
    assert d.speed_jumps() == [d.arrival()]                   # held at 60 m/s: a hard stop at `stop`
    assert d.rate(d.arrival()) == 0.0 and d.position(d.arrival()) == 100e3


def test_instantaneous_profile_is_the_paper_schedule():
    paper = ScheduleDrive(900e3, 100e3, 50.0, 200.0)
    table = ScheduleDrive(900e3, 100e3, 0.0, profile=[[200.0, 50.0]])
    assert table.times == paper.times and table.points == paper.points and table.rates == paper.rates
    assert table.speed_jumps() == paper.breakpoints() == [200.0, 16200.0]


@pytest.mark.parametrize("table,match", [
    ([], "at least one"),
    ([[0, 1, 2]], "pairs"),
    ([[10, 0], [5, 50]], "must not decrease"),
    ([[0, 0], [0, 10], [0, 20]], "more than two"),
    ([[-1, 0]], ">= 0"),
    ([[0, 0], [100, 50], [200, 0]], "never reaches stop"),
    ([[0, 0], [100, -50]], "moves away"),
])
def test_bad_tables(table, match):
    with pytest.raises(ProfileError, match=match):
        ScheduleDrive(900e3, 100e3, 0.0, profile=table)


# ----------------------------------------------------------------------------- scenario keys
@pytest.mark.parametrize("override,match", [
    ({"climber.1.profile": [[0, 0], [100, 50]]}, "profile replaces speed"),
    ({"climber.1.speed": 0.0, "climber.1.profile": [[0, 0], [100, 50], [200, 0]]}, "never reaches stop"),
    ({"climber.1.speed": 0.0, "climber.1.profile": [[0, True]]}, "pairs of numbers"),
    ({"climber.1.decel": 0.1}, "needs accel"),
    ({"climber.1.accel": 0.0}, "must be > 0"),
    ({"climber.1.accel": 0.1, "climber.1.speed": 0.0}, "needs a cruise speed"),
])
def test_bad_profile_keys(override, match):
    sc = Scenario.load("single")
    with pytest.raises(ScenarioError, match=match):
        sc.with_overrides(override)


def test_profile_climbers_must_not_pass_each_other():
    """A reversal that would take the lower climber past the upper one is rejected (the
    gap between two quadratic trajectories is checked at its turning points too)."""
    base = {"tether": {"count": 1, "elements": 3}}
    upper = {"tether": 1, "start": 3e5, "stop": 2e5, "speed": 10.0}
    lower = {"tether": 1, "start": 4e5, "stop": 1.5e5, "profile": [[0, 0], [100, 40]]}
    with pytest.raises(ScenarioError, match="pass each other"):
        Scenario({**base, "climber": [upper, lower]})
    slow = dict(lower, profile=[[0, 0], [100, 5], [1e5, 5]], stop=3.5e5)
    Scenario({**base, "climber": [upper, slow]})              # stays below: accepted


def test_profile_past_a_fixed_node_is_rejected():
    """On a fixed mesh a climber stays between its neighbours, also at a reversal's turn."""
    sc = Scenario.load("C").with_overrides({"climber.1.speed": 0.0, "climber.1.stop": 800e3, "climber.1.profile":
                                            [[0, 0], [100, -40], [3000, -40], [3100, 50]]})
    with pytest.raises(ScenarioError, match="neighbouring mesh node"):
        Simulation(sc)


def test_toml_round_trip_of_a_profile(tmp_path):
    sc = Scenario.load("single").with_overrides({"climber.1.speed": 0.0,
                                                 "climber.1.profile": [[0, 0], [500, 50], [16000, 50], [16500, 0]]})
    f = tmp_path / "p.toml"
    f.write_text(sc.to_toml())
    again = Scenario.load(f)
    assert again.climbers() == sc.climbers() and again.climbers()[0].profile[1] == (500.0, 50.0)


# ----------------------------------------------------------------------------- integration
def _single(dt, t_end, **over):
    return Scenario.load("single").with_overrides({"solver.dt": dt, "solver.t_end": t_end,
                                                   "solver.output_interval": 10.0, **over})


def test_profile_with_an_instant_start_runs_the_paper_case_bit_for_bit():
    a = simulate(_single(0.5, 300.0, **{"climber.1.delay": 20.0}))
    b = simulate(_single(0.5, 300.0, **{"climber.1.speed": 0.0, "climber.1.profile": [[20.0, 50.0]]}))
    for n in a.names:
        np.testing.assert_array_equal(a[n], b[n])
    assert a.stats["steps"] == b.stats["steps"]


def test_smooth_profile_takes_no_impulse_path():
    """Equal steps of dt from t = 0 (no dt/64 restart after a kink), landing on the
    breakpoints; an instantaneous start restarts (more, shorter steps)."""
    smooth = Simulation(_single(2.0, 400.0, **{"climber.1.accel": 0.05, "climber.1.delay": 50.0}))
    assert smooth.advance(400.0) and smooth.stats["steps"] == 200
    assert smooth._jumps == set() and 50.0 in smooth._breaks
    instant = Simulation(_single(2.0, 400.0, **{"climber.1.delay": 50.0}))
    assert instant.advance(400.0) and instant.stats["steps"] > 200


@functools.lru_cache(maxsize=None)
def _ramp_alpha(dt: float) -> np.ndarray:
    r = simulate(_single(dt, 1500.0, **{"climber.1.accel": 0.05, "climber.1.delay": 50.0,
                                        "solver.tolerance": 1e-13}))
    return np.array([r[n] for n in r.names if ".alpha[" in n])


def test_smooth_profile_converges_at_second_order():
    """Generalized-alpha on a ramp (0 -> 50 m/s in 1000 s after 50 s at rest; the
    tether stays taut): the libration error against dt = 0.0625 s falls as dt^2 (slope
    of the log-log fit over dt = 2, 1, 0.5, 0.25 s)."""
    ref = _ramp_alpha(0.0625)
    dts = np.array([2.0, 1.0, 0.5, 0.25])
    err = np.array([np.abs(_ramp_alpha(dt) - ref).max() for dt in dts])
    rate = np.polyfit(np.log(dts), np.log(err), 1)[0]
    assert 1.8 < rate < 2.3, (err, rate)


# ----------------------------------------------------------------------------- rigid limit
@functools.lru_cache(maxsize=None)
def _rigid(direction: str, accel: float):
    keys = UP if direction == "up" else DOWN
    db = Dumbbell(start=keys["climber.1.start"], stop=keys["climber.1.stop"], speed=keys["climber.1.speed"],
                  accel=accel)
    times = np.arange(0.0, db.kinks()[-1] + 5.0, 10.0)
    ref, _ = db.run(times)
    sc = _single(1.0, float(times[-1]), **keys, **{"climber.1.accel": accel, "tether.youngs_modulus": 72e12,
                                                 "tether.density": 1440e-6})
    r = simulate(sc)
    assert r.status == "completed" and np.allclose(r.time, times)
    fe = np.stack([r["tether[1].alpha[1]"], r["tether[1].alpha[2]"]], axis=1)
    return relative_error(fe, ref)


@pytest.mark.parametrize("direction", ["up", "down"])
def test_rigid_limit_with_a_ramp_both_ways(direction):
    """EA x 1e3, rho x 1e-6, undamped, 0 -> 50 m/s in 1000 s and back to rest at the
    stop: within 1 % of the peak for either direction (the errors are ~1e-5 up and ~8e-5
    down, far inside it; the tether never goes slack).  test_rigid_limit needs
    Kelvin-Voigt damping for the instantaneous start, and its downward start is 2.4 % /
    5.2 % off even so."""
    err = _rigid(direction, 0.05)
    assert np.all(err <= 0.01), err


def test_a_downward_ramp_beyond_the_bottom_tension_is_not_rigid():
    """Negative control: 0.5 m/s^2 downward asks ~750 N of a tether whose element below
    the climber holds ~150 N: the element above goes slack and the rigid limit fails
    (5 % and 17 % off on the two lines, past the 2 % asserted), while upward the same
    ramp stays within 1 %."""
    assert np.any(_rigid("down", 0.5) > 0.02)
    assert np.all(_rigid("up", 0.5) <= 0.01)


def test_max_speed_is_the_largest_rate_over_an_interval():
    """ScheduleDrive.max_speed against the rate sampled densely (ramps, pause, reversal)."""
    tab = [[0, 0], [100, 60], [4000, 60], [4100, 0], [5000, 0], [5100, -20], [6000, -20], [6100, 60]]
    d = ScheduleDrive(900e3, 100e3, 0.0, profile=tab)
    for t0, t1 in ((0.0, 50.0), (30.0, 4050.0), (4050.0, 5050.0), (4100.0, 5000.0), (5020.0, 5080.0),
                   (0.0, 2e4), (2e4, 3e4)):
        sampled = max(abs(d.rate(t)) for t in np.linspace(t0, t1, 2001))
        assert d.max_speed(t0, t1) == pytest.approx(sampled, rel=1e-3, abs=1e-9), (t0, t1)
    assert d.max_speed(4100.0, 5000.0) == 0.0


def test_positions_of_many_times_are_position_of_each_bit_for_bit():
    """ScheduleDrive.positions (a run's material coordinates at once) equals position(t)
    bit for bit: within one segment, across breakpoints (ramps, pause, reversal), on them,
    before the first and after the last, and for the paper's schedule."""
    tab = [[0, 0], [100, 60], [4000, 60], [4100, 0], [5000, 0], [5100, -20], [6000, -20], [6100, 60]]
    drives = [ScheduleDrive(900e3, 100e3, 0.0, profile=tab), ScheduleDrive(900e3, 100e3, 50.0, delay=30.0)]
    rng = np.random.default_rng(7)
    off = 0.1 * np.sqrt(2.0)                        # times off the grid of the table
    spans = [np.linspace(0.0, 99.0, 23) + off, np.linspace(37.5, 4150.25, 301) + off,
             np.sort(rng.uniform(0.0, 3e4, 500)), np.array([30.0, 100.0, 4000.0, 4100.0, 6100.0]),
             np.array([16030.0, 16030.5, 2e4]), np.array([12.5])]
    for d in drives:
        for ts in spans:
            got = d.positions(ts)
            assert np.array_equal(got, [d.position(t) for t in ts.tolist()]), ts[:3]
