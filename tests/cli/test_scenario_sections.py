"""The typed sections of a scenario: frozen dataclasses made from the key tables, holding
the validated values (defaults filled in) that the dotted keys name."""
import dataclasses
import tomllib

import pytest

from pse_taichi.cases import list_cases, preset_text
from pse_taichi.core.equilibrium import mesh_nodes
from pse_taichi.scenario import (CLIMBER, SCHEMA, SECTIONS, TOP, ClimberSection, Scenario, ScenarioError,
                                 SolverSection, TetherSection)


def _listed(v):
    """A section's value in the TOML text's form (tuples as lists), to compare with it."""
    return [_listed(x) for x in v] if isinstance(v, tuple) else v


def test_every_key_of_the_tables_has_a_field_and_every_section_is_built():
    assert set(SECTIONS) == set(SCHEMA)
    sc = Scenario.load("C")
    for sec, keys in SCHEMA.items():
        assert [f.name for f in dataclasses.fields(SECTIONS[sec])] == list(keys), sec
        assert type(getattr(sc, sec)) is SECTIONS[sec], sec     # a section the Scenario does not build fails
        for f in dataclasses.fields(SECTIONS[sec]):
            key = keys[f.name]
            assert f.metadata["key"] is key
            assert (f"{f.name} [{key.unit}]: " if key.unit else f"{f.name}: ") in SECTIONS[sec].__doc__
    assert [f.name for f in dataclasses.fields(ClimberSection)] == list(CLIMBER)
    assert "mass [kg]: climber mass" in ClimberSection.__doc__ and "dt [s]: " in SolverSection.__doc__
    assert all(type(c) is ClimberSection for c in sc.climber) and len(sc.climber) == 2
    for k in TOP:
        assert hasattr(sc, k), k


@pytest.mark.parametrize("case", list_cases())
def test_sections_carry_each_presets_values_and_the_defaults(case):
    sc = Scenario.load(case)
    given = tomllib.loads(preset_text(case))
    for sec, keys in SCHEMA.items():
        for k, key in keys.items():
            v = getattr(getattr(sc, sec), k)
            assert _listed(v) == sc.get(f"{sec}.{k}"), f"{case}: {sec}.{k}"
            assert _listed(v) == given.get(sec, {}).get(k, key.default), f"{case}: {sec}.{k}"
            if key.kind == (int, float) and v is not None:
                assert type(v) is float, f"{case}: {sec}.{k} = {v!r}"   # validated: an int given becomes a float
    assert len(sc.climber) == len(given.get("climber", []))
    for n, (c, raw) in enumerate(zip(sc.climber, given.get("climber", [])), start=1):
        for k, key in CLIMBER.items():
            assert _listed(getattr(c, k)) == sc.get(f"climber.{n}.{k}") == raw.get(k, key.default), \
                f"{case}: climber.{n}.{k}"
    for k, key in TOP.items():
        if k != "name":       # sc.name: the scenario's name, else its source
            assert getattr(sc, k) == given.get(k, key.default)
    assert sc.name == (given.get("name") or sc.source)


def test_sections_are_frozen_all_through():
    sc = Scenario.load("D").with_overrides({"tether.elements": [2, 3], "climber.1.speed": 0.0,
                                            "climber.1.profile": [[0.0, 0.0], [100.0, -5.0]]})
    for sec in SCHEMA:
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(getattr(sc, sec), next(iter(SCHEMA[sec])), 1.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.climber[0].mass = 1.0
    with pytest.raises(TypeError):
        sc.climber[0] = sc.climber[1]
    # lists of the TOML text are tuples: nothing in a section can be changed in place
    assert sc.tether.elements == (2, 3) and sc.per_tether("tether", "elements") == [2, 3]
    assert sc.climber[0].profile == ((0.0, 0.0), (100.0, -5.0)) and type(sc.climber[0].profile[0]) is tuple


def test_set_makes_a_scenario_whose_sections_show_the_new_value():
    sc = Scenario.load("C")
    for key, value, read in [("tether.length", 1.2e6, lambda s: s.tether.length),
                             ("solver.dt", 0.25, lambda s: s.solver.dt),
                             ("mesh.remesh", True, lambda s: s.mesh.remesh),
                             ("contact.distance", 5.0, lambda s: s.contact.distance),
                             ("climber.2.mass", 2000.0, lambda s: s.climber[1].mass),
                             ("initial", "straight-unstretched", lambda s: s.initial)]:
        new = sc.set(key, value)
        assert read(new) == value and new.get(key) == value, key
        assert read(sc) != value, key       # the scenario it was made from is unchanged
    assert sc.with_overrides(["solver.t_end=500"]).solver.t_end == 500.0
    # an int given for a float key is a float in the section, as after validation
    assert type(sc.set("tether.length", 1200000).tether.length) is float
    with pytest.raises(ScenarioError, match="tether.length"):
        sc.set("tether.length", -1.0)


def test_derived_quantities_follow_the_sections():
    sc = Scenario.load("C").set("tether.area", 8e-6)
    t = sc.tether
    assert isinstance(t, TetherSection)
    p = sc.tether_params()
    assert len(p) == t.count and p[0].rhoA == t.density * t.area and p[0].EA == t.youngs_modulus * t.area
    assert sc.contact_distance() == 2.0 * (8e-6 / 3.141592653589793) ** 0.5
    assert sc.set("contact.distance", 7.0).contact_distance() == 7.0


def test_mesh_nodes_takes_plain_counts():
    """The core's node count needs no scenario: elements + 1 per tether, one per climber."""
    assert mesh_nodes([2, 3], 1) == 3 + 4 + 1
    sc = Scenario.load("C")
    assert mesh_nodes(sc.per_tether("tether", "elements"), len(sc.climber)) == 2 * (2 + 1) + 2
    with pytest.raises(ScenarioError, match=r"tether.elements = 10000000: .* nodes"):
        sc.set("tether.elements", 10_000_000)
