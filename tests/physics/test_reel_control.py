"""Libration control by reeling (pse_taichi/reel_control.py, docs/reels.md): the ramp the
controller drives a reel with, the scenario's keys, and what the law does to case
single's libration."""
import math

import numpy as np
import pytest

from pse_taichi import Scenario, ScenarioError, Simulation, simulate
from pse_taichi.analysis.metrics import residual_libration, settle_time
from pse_taichi.core.drives import ScheduleDrive

FEEDBACK = "examples/single-reel-feedback.toml"
# a coarser step than the example's 0.5 s keeps the three runs of the law's test short
COARSE = {"solver.dt": 1.0, "solver.output_interval": 20.0}


# ----- the actuator: a continuous ramp of the rate -----------------------------
def test_a_ramp_keeps_the_speed_continuous_and_reaches_its_target():
    d = ScheduleDrive.within(1000.0, 0.0, 1e6, [[0.0, 0.0], [10.0, 2.0]])   # 2 m/s up from 10 s
    d.ramp_to(20.0, 50.0, -3.0)
    assert [t for t in d.speed_jumps() if t < 1e4] == []      # (it stops at hi much later)
    assert -d.rate(20.0) == pytest.approx(2.0, abs=1e-15)
    assert -d.rate(70.0) == -3.0 and -d.rate(45.0) == pytest.approx(-0.5, abs=1e-14)
    # p(70) - p(20) = -(the mean speed 2 -> -3 over 50 s) x 50 s: 25 m back down
    assert d.position(70.0) - d.position(20.0) == pytest.approx(25.0, abs=1e-9)


def test_a_ramp_stops_at_a_limit_and_stays_there():
    d = ScheduleDrive.within(1000.0, 990.0, 1010.0, [[0.0, 0.0]])
    d.ramp_to(0.0, 10.0, -4.0)                  # down (p growing) toward hi = 1010 m
    t_stop = d.arrival()
    assert math.isfinite(t_stop) and d.position(t_stop) == 1010.0 and d.position(t_stop + 100.0) == 1010.0
    d.ramp_to(t_stop + 100.0, 10.0, -1.0)       # leading past the limit it stands at: at rest
    assert d.rate(t_stop + 150.0) == 0.0 and d.position(t_stop + 150.0) == 1010.0
    with pytest.raises(ValueError, match="duration"):
        d.ramp_to(0.0, 0.0, 1.0)


# ----- the scenario ------------------------------------------------------------
@pytest.mark.parametrize("over,match", [
    ({"reel.1.profile": [[0.0, 0.0], [100.0, 1.0]]}, "control = 'libration' sets the rate; leave out `profile`"),
    ({"reel.1.control_until": None}, "needs `control_until`"),
    ({"reel.1.control": "pid"}, "reel.1.control = 'pid': must be 'none'"),
    ({"reel.1.max_rate": 1e5}, "reel.1.max_rate = 100000 m/s: must stay below"),
    ({"reel.1.filter_time": 0.0}, "reel.1.filter_time"),
    ({"reel.1.control": "none", "reel.1.profile": [[0.0, 0.0]]}, "reel.1.rate_gain is a key of the libration control"),
])
def test_control_keys_are_checked(over, match):
    with pytest.raises(ScenarioError, match=match):
        Scenario.load(FEEDBACK).with_overrides(over)


def test_a_controlled_reel_round_trips_through_toml_and_refuses_a_rate_input(tmp_path):
    sc = Scenario.load(FEEDBACK)
    path = tmp_path / "fb.toml"
    path.write_text(sc.to_toml())
    again = Scenario.load(path)
    assert again.data["reel"] == sc.data["reel"] and again.reel[0].control == "libration"
    assert settle_time(sc) == sc.reel[0].control_until + sc.reel[0].ramp_down
    sim = Simulation(sc)
    with pytest.raises(ValueError, match="driven by its libration control"):
        sim.set_reel_rate(0, "bottom", 1.0)


# ----- what the law does ---------------------------------------------------------
@pytest.fixture(scope="module")
def runs():
    """Case single's transfer with the reel's feedback as the example gives it, with both
    gains 0 (the reel at rest: the transfer without reeling) and with both negated."""
    base = Scenario.load(FEEDBACK).with_overrides(COARSE)
    k_r, k_a = base.reel[0].rate_gain, base.reel[0].angle_gain
    out = {}
    for name, (a, b) in {"law": (k_r, k_a), "off": (0.0, 0.0), "negated": (-k_r, -k_a)}.items():
        out[name] = simulate(base.with_overrides({"reel.1.rate_gain": a, "reel.1.angle_gain": b}))
    return out


def _residual(r) -> float:
    return residual_libration(r)["tether[1].pitch"]


def test_the_law_damps_the_chord_libration_and_its_negation_excites_it(runs):
    off = _residual(runs["off"])
    assert _residual(runs["law"]) < 0.2 * off < off < _residual(runs["negated"])
    assert np.all(runs["off"]["tether[1].length"] == runs["off"]["tether[1].length"][0])   # gains 0: at rest


def test_the_controlled_reel_moves_smoothly_within_its_limits_and_balances_energy(runs):
    r = runs["law"]
    sc = r.scenario
    length = r["tether[1].length"]
    t = r.time
    rate = np.diff(length) / np.diff(t)
    reel = sc.reel[0]
    assert np.abs(rate).max() <= reel.max_rate * (1 + 1e-9)
    # no jump of the rate: from row to row it changes by at most what the law's ramps allow
    assert np.abs(np.diff(rate)).max() < 0.05 * reel.max_rate
    assert reel.min_length < length.min() and length.max() < reel.max_length
    after = t >= settle_time(sc)
    assert np.ptp(length[after]) == 0.0                       # at rest once the ramp down ends
    assert r.stats["energy_imbalance"] < 0.01, r.stats["energy_imbalance"]


def test_a_controlled_run_rolls_back_bit_for_bit():
    sc = Scenario.load(FEEDBACK).with_overrides(COARSE)
    sim = Simulation(sc)
    sim.advance(5000.0)
    state = sim.get_state()
    sim.advance(7000.0)
    first = (sim.q.copy(), sim.v.copy(), sim.reel_lengths())
    sim.set_state(state)
    sim.advance(7000.0)
    assert np.array_equal(sim.q, first[0]) and np.array_equal(sim.v, first[1]) and sim.reel_lengths() == first[2]
