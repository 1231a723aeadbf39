"""Bad input gets a clear error and changes nothing (SPEC section 7)."""
import math
import re

import numpy as np
import pytest

from pse_taichi import Scenario, ScenarioError, Simulation, simulate


@pytest.fixture
def c():
    return Scenario.load("C")


@pytest.mark.parametrize("override,match", [
    ({"tether.colour": 1}, "unknown key 'colour'"),
    ({"nonsense.key": 1}, "unknown key"),
    ({"climber.1.colour": 1}, "unknown climber key"),
    ({"climber.3.speed": 1.0}, "there are 2 climbers"),
    ({"tether.length": -1.0}, "tether.length"),
    ({"tether.length": 0.0}, "must be > 0"),
    ({"satellites.main_mass": 0.0}, "main_mass"),
    ({"satellites.sub_mass": -5.0}, "sub_mass"),
    ({"climber.1.mass": 0.0}, "climber.1.mass"),
    ({"solver.dt": 0.0}, "solver.dt"),
    ({"solver.dt": -1.0}, "solver.dt"),
    ({"tether.youngs_modulus": "steel"}, "expected"),
    ({"climber.1.speed": math.nan}, "finite"),
    ({"climber.1.speed": math.inf}, "finite"),
    ({"climber.1.start": 0.0}, "inside"),
    ({"climber.1.stop": 1000e3}, "inside"),
    ({"climber.1.start": 1.2e6}, "inside"),
    ({"climber.1.speed": -50.0}, "does not lead"),
    ({"solver.integrator": "rk4"}, "bdf2"),
    ({"orbit.eccentricity": 1.0}, "eccentricity"),
    ({"tether.elements": [2, 2, 2]}, "3 values given for 2 tethers"),
])
def test_bad_scenario_values_are_rejected(c, override, match):
    before = repr(c.data)
    with pytest.raises(ScenarioError, match=match):
        c.with_overrides(override)
    assert repr(c.data) == before  # nothing changed


def test_unknown_keys_in_files(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[tether]\ncount = 2\nlenght = 1e6\n')
    with pytest.raises(ScenarioError, match="lenght"):
        Scenario.load(f)
    f.write_text('[orbits]\nradius = 1\n')
    with pytest.raises(ScenarioError, match="orbits"):
        Scenario.load(f)
    with pytest.raises(ScenarioError, match="no preset"):
        Scenario.load("Z")
    with pytest.raises(ScenarioError, match="not found"):
        Scenario.load(tmp_path / "missing.toml")


def test_overlapping_or_passing_climbers_are_rejected():
    base = {"tether": {"count": 1, "elements": 3}}
    with pytest.raises(ScenarioError, match="meet"):
        Scenario({**base, "climber": [{"tether": 1, "start": 5e5, "stop": 5e5},
                                      {"tether": 1, "start": 5e5, "stop": 5e5}]})
    with pytest.raises(ScenarioError, match="pass each other"):
        Scenario({**base, "climber": [{"tether": 1, "start": 3e5, "stop": 7e5, "speed": -50.0},
                                      {"tether": 1, "start": 6e5, "stop": 2e5, "speed": 50.0}]})
    with pytest.raises(ScenarioError, match="there are 1 tethers"):
        Scenario({**base, "climber": [{"tether": 2, "start": 3e5, "stop": 3e5}]})


def test_climber_crossing_a_fixed_node_is_rejected():
    sc = Scenario.load("C").with_overrides({"tether.elements": 4})
    with pytest.raises(ScenarioError, match="neighbouring mesh node"):
        Simulation(sc)


def test_runtime_speed_must_be_finite():
    sim = Simulation(Scenario.load("C").with_overrides({"solver.t_end": 10.0}))
    before = sim.drives[0].state()
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match="finite"):
            sim.set_climber_speed(0, bad)
    assert sim.drives[0].state() == before


def test_newton_failure_retries_then_stops_with_last_good_state():
    # one Newton iteration cannot reach a 1e-15 relative update (1 nm): every step fails
    sc = Scenario.load("C").with_overrides({"solver.max_iterations": 1, "solver.tolerance": 1e-15,
                                            "solver.max_retries": 2, "solver.t_end": 20.0})
    r = simulate(sc)
    assert r.status == "failed"
    assert "Newton did not converge" in r.message and "2 step halvings" in r.message
    assert r.stats["retries"] == 2 and r.stats["rejected_steps"] == 3
    assert len(r.time) == 2 and r.time[-1] == 0.0  # the last good state is the initial one, saved
    assert all(np.isfinite(r[n]).all() for n in r.names)


def test_one_resolver_of_dotted_keys():
    """Scenario.get reads what with_overrides (and so --set, sweeps, designs and the FMU's
    parameters) writes, with the same errors for keys the scenario does not have."""
    sc = Scenario.load("C")
    assert sc.get("tether.length") == 1000e3 and sc.get("climber.2.speed") == sc.data["climber"][1]["speed"]
    assert sc.get("name") == "C" and sc.get("climber.1.profile") is None
    moved = sc.set("climber.2.mass", 1234.0).set("solver.dt", 0.25)
    assert moved.get("climber.2.mass") == 1234.0 and moved.get("solver.dt") == 0.25 and sc.get("solver.dt") == 0.5
    for key, msg in (("tether.nosuch", "unknown key 'nosuch' in [tether]"), ("climber.9.mass", "there are 2 climbers"),
                     ("climber.1.nosuch", "unknown climber key 'nosuch'"), ("nosuch", "unknown key"),
                     ("climber.x.mass", "climber keys are climber.N.key")):
        with pytest.raises(ScenarioError, match=re.escape(msg)):
            sc.get(key)
        with pytest.raises(ScenarioError, match=re.escape(msg)):
            sc.with_overrides({key: 1.0})
