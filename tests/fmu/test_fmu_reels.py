"""PSE.fmu with a reel (docs/reels.md "In the FMU"): the FMU of examples/single-reel.toml
(its sub-satellite's reel) has the input ``tether[1].reel_rate_bottom`` and the output
``tether[1].length``; a run whose reel rate changes mid-run is the direct API's
(:meth:`pse_taichi.Simulation.set_reel_rate` at the same times) bit for bit, in FMI 2.0
and FMI 3.0; a state saved mid-reel repeats it; a rate beyond the limit is a discard."""
from __future__ import annotations

import functools
import math

import pytest

import numpy as np

from test_fmu_plugin import ROOT, build

pytest_plugins = ["test_fmu_plugin"]

fmpy = pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")

OK, WARNING, DISCARD = 0, 1, 2
EXAMPLE = str(ROOT / "examples" / "single-reel.toml")
RATE, LENGTH = "tether[1].reel_rate_bottom", "tether[1].length"
# the reel's rate input from each time on (s -> m/s paid out); communication steps of 10 s
INPUTS = {30.0: 5.0, 70.0: -2.0}
T_END = 100.0
L = 1.0e6


@pytest.fixture(scope="session")
def reel_fmu(fmu_dir):
    return build(EXAMPLE, fmu_dir, model_name="Reel")


@pytest.fixture(scope="session")
def reel_fmu3(fmu_dir):
    return build(EXAMPLE, fmu_dir / "fmi3", model_name="Reel", fmi_version=3)


@functools.cache
def direct_rows() -> tuple[dict, ...]:
    """The outputs every 10 s of the direct API driven as the FMU's inputs drive it: the
    scenario with the reel at rest, the climber's track the FMU's position_min/max
    defaults (its start and stop), its climber at 50 m/s from t = 0 (the scenario's schedule:
    what the speed input 50 m/s gives) and the reel's rates at the
    times of INPUTS."""
    from pse_taichi import Scenario, Simulation

    sim = Simulation(Scenario.load(EXAMPLE).set("reel.1.profile", [[0.0, 0.0]]))
    sim.set_climber_limits(0, 1.0e5, 9.0e5)
    rows = []
    for k in range(int(T_END / 10.0)):
        t = 10.0 * k
        if t in INPUTS:
            sim.set_reel_rate(0, "bottom", INPUTS[t])
        sim.advance(t + 10.0)
        rows.append(sim.outputs())
    return tuple(rows)


def same(a: dict, b: dict) -> None:
    """Every output of ``a`` equal to ``b``'s, bit for bit (``separation_min`` of one tether is NaN)."""
    assert a.keys() == b.keys()
    for n in a:
        assert np.array_equal(a[n], b[n], equal_nan=True), f"{n}: {a[n]!r} != {b[n]!r}"


def _drive(inst, t_from=0.0, discard_at=None, save_at=None) -> tuple[list[dict], list]:
    """Step ``inst`` from ``t_from`` to T_END with the inputs of INPUTS: the outputs after
    each step, and the FMU state got at ``save_at`` (with its serialization).  At
    ``discard_at`` first a rate beyond the limit, which must be a discard that changes nothing."""
    rows, saved = [], []
    t = t_from
    while t < T_END:
        if t == discard_at:
            before = inst.outputs()
            assert inst.set(RATE, 8000.0) == OK      # stored with a warning; refused by doStep
            assert inst.step(10.0) == DISCARD
            assert inst.t == t
            same(inst.outputs(), before)
            inst.set(RATE, INPUTS[max(s for s in INPUTS if s <= t)])
        if t == save_at:
            state = inst.fmu.getFMUstate()
            saved = [state, inst.fmu.serializeFMUstate(state)]
        if t in INPUTS:
            assert inst.set(RATE, INPUTS[t]) == OK
        assert inst.step(10.0) == OK, getattr(inst, "rec", inst).messages[-3:]
        rows.append(inst.outputs())
        t += 10.0
    return rows, saved


def test_model_description_has_the_reel_input_and_the_length_output(reel_fmu):
    from fmpy import read_model_description

    md = read_model_description(str(reel_fmu))
    v = {x.name: x for x in md.modelVariables}
    lim = repr(math.sqrt(72e9 / 1440.0))
    rate = v[RATE]
    assert (rate.causality, rate.unit, float(rate.start), rate.min, rate.max) == ("input", "m/s", 0.0, "-" + lim, lim)
    assert "sub-satellite" in rate.description and "tether[1].reel_rate_top" not in v   # no reel at the top
    out = v[LENGTH]
    assert (out.causality, out.unit, float(out.start), out.min) == ("output", "m", L, "0.0")


def test_reel_input_run_matches_the_direct_api_and_rolls_back_bit_for_bit(reel_fmu, instances):
    a = instances(reel_fmu, start={})
    first, (state, blob) = _drive(a, discard_at=60.0, save_at=50.0)
    assert a.rec.find("is beyond the reels' limit", WARNING)
    for x, y in zip(first, direct_rows(), strict=True):
        same(x, y)
    lengths = [r[LENGTH] for r in first]
    assert lengths[2] == L and lengths[6] == L + 200.0 and lengths[-1] == L + 200.0 - 60.0

    # the state saved mid-reel (t = 50 s, paying out at 5 m/s), restored and deserialized
    for st in (state, a.fmu.deSerializeFMUstate(blob)):
        a.fmu.setFMUstate(st)
        a.t = 50.0
        assert a.get(RATE) == 5.0                          # the input is part of the state
        for x, y in zip(_drive(a, 50.0)[0], first[5:], strict=True):
            same(x, y)


def test_fmi3_run_gives_the_same_outputs(reel_fmu3):
    from test_fmu3 import Instance3

    inst = Instance3(reel_fmu3)
    try:
        assert inst.vars[RATE].type == "Float64" and inst.vars[LENGTH].causality == "output"
        for x, y in zip(_drive(inst)[0], direct_rows(), strict=True):
            same(x, y)
    finally:
        inst.close()


def test_with_schedule_scenario_the_reel_follows_its_profile(reel_fmu, instances):
    from pse_taichi import Scenario, Simulation

    inst = instances(reel_fmu, name="profile", start={"schedule": "scenario"})
    assert inst.set(RATE, 5.0) == OK and inst.rec.find("is not used: the reels follow the scenario's profiles")
    sim = Simulation(Scenario.load(EXAMPLE))
    for t in (10.0, 20.0):
        assert inst.step(10.0) == OK
        sim.advance(t)
        same(inst.outputs(), sim.outputs())
    assert L < inst.get(LENGTH) < L + 1.01      # the profile's ramp: 5 m/s reached at 1000 s


def test_a_reel_driven_to_its_limit_stops_there_with_a_warning(reel_fmu, instances):
    """Reeling in at 1 km/s: the end element (from the climber's track, up to 900 km, to
    the end) keeps a tenth of its initial 100 km, so the reel stops at 910 km at 90 s."""
    inst = instances(reel_fmu, name="limit", start={})
    assert inst.set(RATE, -1000.0) == OK
    lengths = []
    for _ in range(10):
        assert inst.step(10.0) == OK
        lengths.append(inst.get(LENGTH))
    assert lengths[0] == L - 1.0e4 and lengths[-2:] == [9.1e5, 9.1e5]
    assert len(inst.rec.find("the reel at the bottom of tether 1 is at a limit", WARNING)) == 1


def test_a_reel_under_libration_control_follows_its_controller_and_ignores_its_rate_input(fmu_dir, instances):
    """examples/single-reel-feedback.toml's reel feeds its rate back from the libration
    (docs/reels.md): in the FMU's default schedule ("inputs") its rate input is not used,
    and the outputs are the direct API's, bit for bit."""
    from pse_taichi import Scenario, Simulation

    from fmpy import read_model_description

    path = build(str(ROOT / "examples" / "single-reel-feedback.toml"), fmu_dir, model_name="ReelFeedback")
    rate = {v.name: v for v in read_model_description(str(path)).modelVariables}[RATE]
    assert rate.causality == "input" and "not used: the reel's rate is fed back from the libration" in rate.description
    inst = instances(path, name="feedback", start={})
    sim = Simulation(Scenario.load(ROOT / "examples" / "single-reel-feedback.toml"))
    sim.set_climber_limits(0, 1.0e5, 9.0e5)      # the FMU's position_min/max defaults
    assert inst.set(RATE, 5.0) == OK
    for k in range(30):                          # 300 s: six control instants of 50 s
        assert inst.step(10.0) == OK, inst.rec.messages[-3:]
        sim.advance(10.0 * (k + 1))
        same(inst.outputs(), sim.outputs())
    assert sim.outputs()[LENGTH] != L            # the controller moved the reel
