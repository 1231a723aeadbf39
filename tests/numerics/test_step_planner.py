"""The step planner (pse_taichi.core.step_planner): equal steps toward each stop, no
sliver step, landing on breakpoints and targets, ending at a kink, and a plan that is
the same when made again from any of its steps."""
import math

import numpy as np
import pytest

from pse_taichi.core.step_planner import EPS, equal_step, next_break, plan_steps


def test_equal_steps_of_at_most_dt_without_a_sliver():
    plan = plan_steps(0.0, [10.0], 3.0)
    assert [s.h for s in plan] == [2.5] * 4                # not 3, 3, 3, 1
    assert plan[-1].t == pytest.approx(10.0, abs=0, rel=1e-15)
    assert [s.at_stop for s in plan] == [False, False, False, True]
    assert [s.target for s in plan] == [-1, -1, -1, 0]
    assert equal_step(0.0, 10.0, 3.0, ramp=4) == 0.75       # dt / ramp caps the step


def test_the_last_step_takes_the_rest_within_eps_of_the_stop():
    dt = 0.5
    t = 10.0 - 0.5 * EPS * dt                               # closer than EPS * dt to the stop
    assert equal_step(t - dt, 10.0, dt) == 10.0 - (t - dt)   # the whole rest, no step of EPS * dt after
    assert plan_steps(10.0 - 0.5 * EPS * dt, [10.0], dt) == []


def test_steps_land_on_each_breakpoint_and_go_on():
    plan = plan_steps(0.0, [10.0], 2.0, breaks=[5.0])
    ends = [s.t for s in plan]
    assert len(plan) == 6 and ends[2] == pytest.approx(5.0, rel=1e-15) and ends[-1] == pytest.approx(10.0, rel=1e-15)
    assert [s.h for s in plan[:3]] == pytest.approx([5.0 / 3] * 3, rel=1e-15)
    assert [s.at_stop for s in plan] == [False, False, True, False, False, True]
    assert not any(s.kink for s in plan) and [s.target for s in plan][2] == -1


def test_a_speed_jump_ends_the_plan_with_its_step():
    plan = plan_steps(0.0, [10.0], 2.0, breaks=[5.0], jumps={5.0})
    assert len(plan) == 3 and plan[-1].kink and plan[-1].at_stop
    assert plan_steps(0.0, [10.0], 2.0, breaks=[5.0], jumps={7.0})[2].kink is False


def test_targets_in_turn_and_the_end_of_the_plan():
    plan = plan_steps(0.0, [2.0, 4.0, 5.0], 0.5)
    assert [s.target for s in plan if s.target >= 0] == [0, 1, 2]
    assert len(plan) == 10 and plan[3].target == 0 and plan[7].target == 1
    # a next target that is not after the one reached ends the plan there
    assert len(plan_steps(0.0, [2.0, 2.0, 4.0], 0.5)) == 4
    assert len(plan_steps(0.0, [2.0, 1.0], 0.5)) == 4


def test_a_ramp_plans_one_step_and_a_limit_caps_the_plan():
    plan = plan_steps(0.0, [10.0], 1.0, ramp=64)
    assert len(plan) == 1 and plan[0].h == 1.0 / 64
    assert len(plan_steps(0.0, [100.0], 1.0, limit=7)) == 7


def test_next_break_skips_one_within_eps():
    dt = 0.5
    assert next_break(5.0 - 0.5 * EPS * dt, [1.0, 5.0, 8.0], dt) == 8.0
    assert next_break(4.0, [1.0, 5.0, 8.0], dt) == 5.0
    assert next_break(9.0, [1.0, 5.0, 8.0], dt) == math.inf


@pytest.mark.parametrize("seed", range(6))
def test_the_plan_made_again_from_any_step_is_its_rest(seed):
    """The advance loop plans again after each step (a remeshing or a contact may come
    between): from the end of step j, with the targets not yet reached, the plan is the
    rest of the first one, bit for bit."""
    rng = np.random.default_rng(seed)
    dt = float(rng.uniform(0.1, 1.0))
    targets = np.cumsum(rng.uniform(0.05, 3.0, 8)).tolist()
    breaks = sorted(rng.uniform(0.0, targets[-1], 5).tolist() + [targets[2]])   # one on a target
    plan = plan_steps(0.0, targets, dt, breaks)
    assert plan[-1].target == len(targets) - 1
    for j, s in enumerate(plan[:-1]):
        k = sum(1 for p in plan[:j + 1] if p.target >= 0)        # targets reached by step j
        assert plan_steps(s.t, targets[k:], dt, breaks) == [p._replace(target=p.target - k if p.target >= 0 else -1)
                                                           for p in plan[j + 1:]]
    # each stop is reached in equal steps of at most dt, none of them a sliver
    stops = [0.0] + [s.t for s in plan if s.at_stop]
    for a, b in zip(stops, stops[1:]):
        hs = [s.h for s in plan if a < s.t <= b]
        assert max(hs) <= dt * (1 + 1e-12) and max(hs) - min(hs) <= 1e-12 * dt
