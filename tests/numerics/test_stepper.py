"""The Newton step (pse_taichi.core.stepper, step_kernel): the step kernel against the NumPy
assembly and a NumPy Newton step, the state as one picklable object (rollback bit for
bit), and the timing hooks."""
import pickle

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from pse_taichi import Scenario, Simulation
from pse_taichi.simulation import simulate
from pse_taichi.core.integrators import implicit_form, predictor, pseudo_acceleration, tangent_scales
from pse_taichi.core.stepper import March, StepState, Stepper
from pse_taichi.advance_loop import AdvanceLoop

from arith import EPS, assert_within, ulp_of_max
from suites import matrix


@pytest.mark.parametrize("over", [{}, {"tether.count": 3}])
def test_step_kernel_newton_system_is_the_numpy_assembly(over):
    """At a stored factorization point, the kernel's negated residual and CSC values are
    NewtonSystem.assemble's to rounding (three tethers: the support's linear rows too)."""
    sim = Simulation(Scenario.load("C").with_overrides(over))
    sim.advance(20.0)
    st, k = sim.stepper, sim.stepper._k
    point = st.lu_point
    h, cv, ca = point.key
    st._lu = None
    st.reusable_lu(point.key)            # refactorizes from the point: one kernel launch
    sim.ev.evaluate(point.q, point.v, point.a, *tangent_scales(h, cv, ca), jacobian=True)
    res, J = sim.newton.assemble(sim.ev, point.q, point.mult, point.p_target, h * h)
    assert sim.support.n == (2 if not over else 2 + 3 * 2)
    # The residual is a sum of forces far larger than itself, summed in another order:
    # what counts is the Newton update it makes, which must agree within a few ulps of the
    # largest coordinate, the finest change of state the step can represent (fast math
    # on three tethers uses a quarter of one); its multiplier part, h^2 lambda, within
    # what those ulps are worth through the rows.
    move = spla.splu(J.tocsc()).solve(k.nres + res)
    n_q, dq = 4 * sim.mesh.n_nodes, 8 * ulp_of_max(point.q)
    assert_within("J^-1 (residual difference), q", move[:n_q], np.zeros(n_q), dq)
    assert_within("J^-1 (residual difference), multipliers", move[n_q:], np.zeros(len(move) - n_q),
                  float(np.abs(J.data).max()) * dq)
    # Each Jacobian entry is a short sum: a few ulps of its column's largest entry.
    col_max = np.maximum.reduceat(np.abs(J.data), J.indptr[:-1])
    col_of = np.repeat(np.arange(J.shape[1]), np.diff(J.indptr))
    assert_within("Jacobian / its column's max", k.data / col_max[col_of], J.data / col_max[col_of], 16 * EPS)
    assert np.any(k.data != 0.0)


def numpy_step(sim, h):
    """One step by the NumPy formulas (integrators + ElementEvaluator + NewtonSystem), a
    fresh factorization at its first iteration: (q, v, a, b, mult, iterations)."""
    st, N = sim.stepper, sim.mesh.n_nodes
    form = implicit_form(sim.integrator, h, st.h_prev, st.depth, st.q, st.v, st.acc, st.acc_b, st.q_prev, st.v_prev)
    cv, ca, Q, V, W, A = form
    dq = predictor(sim.integrator, h, st.h_prev, st.q, st.v, st.acc, st.acc_b, st.acc_b_prev, Q)
    p_tgt = sim.p_target(st.t + h)
    dq[:, 3] = p_tgt - Q[:, 3]
    sv, sa = tangent_scales(h, cv, ca)
    mult = st.mult * (h / st.h_prev) ** 2
    lu, prev = None, np.inf
    for it in range(1, 50):
        q, v = Q + dq, sv * dq + V
        a = (ca / h) * (v - W) + A
        fresh = lu is None
        sim.ev.evaluate(q, v, a, sv, sa, jacobian=fresh)
        res, J = sim.newton.assemble(sim.ev, q, mult, p_tgt, h * h, jacobian=fresh)
        if fresh:
            lu = spla.splu(J)
        dz = lu.solve(-res)
        dq = dq + dz[:4 * N].reshape(N, 4)
        mult = mult + dz[4 * N:]
        upd = np.abs(dz[:4 * N]).max()
        if upd <= sim.tol:
            break
        if not fresh and upd > 0.25 * prev:
            lu = None
        prev = upd
    dq[:, 3] = p_tgt - Q[:, 3]
    q = Q + dq
    q[:, 3] = p_tgt
    v = sv * dq + V
    a = (ca / h) * (v - W) + A
    b = pseudo_acceleration(sim.integrator, h, v, V)
    return q, v, a, (a if b is None else b), mult, it


@pytest.mark.parametrize("integrator", ["generalized_alpha", "bdf2", "euler"])
def test_kernel_step_is_the_numpy_step(integrator, monkeypatch):
    """With a fresh factorization at every step, the kernel's step (form, predictor,
    iterate, update, convergence test, history) is the NumPy formulas' to rounding (one
    ulp of the largest coordinate, carried through the step), with the same iteration
    counts, over the short steps after the climbers' start and the first full ones."""
    monkeypatch.setattr(Stepper, "LU_MAX_AGE", 0)
    sim = Simulation(Scenario.load("C").with_overrides({"solver.integrator": integrator}))
    sim.velocity_jump()
    for h in [sim.dt / 64] * 3 + [sim.dt / 16, sim.dt / 4, sim.dt, sim.dt]:
        st = sim.stepper
        cv, ca = implicit_form(sim.integrator, h, st.h_prev, st.depth, st.q, st.v, st.acc, st.acc_b,
                               st.q_prev, st.v_prev)[:2]
        sv, sa = tangent_scales(h, cv, ca)
        want = numpy_step(sim, h)
        its = sim.step(h)
        # One ulp of the largest coordinate, carried by the step's formulas: v = sv dq + V,
        # a = (ca/h)(v - W) + A, and the multipliers through the Jacobian's rows.
        dq = ulp_of_max(want[0][:, :3])
        bounds = {"q": dq, "v": sv * dq, "acc": sa * dq, "acc_b": sa * dq,
                  "mult": float(np.abs(sim.newton.matrix.data).max()) * dq}
        got = (sim.q, sim.v, sim.acc, sim.acc_b, sim.mult)
        for (name, bound), x, y in zip(bounds.items(), got, want):
            assert_within(f"{integrator}, h = {h} s: {name}", x, y, bound)
        assert its == want[-1], (integrator, h, its, want[-1])
    assert sim.depth == 7 and (sim.acc_b_prev is not None) == (integrator == "generalized_alpha")


def test_state_is_one_picklable_object_and_a_rollback_redoes_the_run_bit_for_bit():
    """Case J (remeshing: the mesh changes size within the span): get_state, pickled and
    restored, makes the next 300 s the same to the bit, the factorized matrix formed
    again from its stored point."""
    sim = Simulation(Scenario.load("J").with_overrides({"contact.stop": False}))
    sim.advance(2200.0)
    saved = pickle.loads(pickle.dumps(sim.get_state()))
    assert isinstance(saved["step"], StepState) and saved["step"].lu_point is not None
    n0 = sim.mesh.n_nodes
    sim.advance(2500.0)
    first = (sim.t, sim.q.copy(), sim.v.copy(), sim.mult.copy(), dict(sim.stats), sim.climber_work)
    assert sim.mesh.n_nodes != n0 or sim.stats.get("remesh_divide", 0) + sim.stats.get("remesh_merge", 0) > 0
    sim.set_state(saved)
    assert sim.mesh.n_nodes == n0 and sim.t == 2200.0
    sim.advance(2500.0)
    again = (sim.t, sim.q, sim.v, sim.mult, dict(sim.stats), sim.climber_work)
    assert first[0] == again[0] and first[4] == again[4] and first[5] == again[5]
    for x, y in zip(first[1:4], again[1:4]):
        assert np.array_equal(x, y)


class _Recorder:
    def __init__(self):
        self.stack, self.seen = [], []

    def enter(self, cat):
        self.stack.append(cat)
        self.seen.append(tuple(self.stack))

    def exit(self, cat):
        assert self.stack.pop() == cat


def test_timing_hooks_nest_and_cost_nothing_when_none():
    sim = Simulation(Scenario.load("C"))
    sim.stepper.timer = rec = _Recorder()
    sim.advance(2.0)                     # the climbers' start: a velocity jump, short steps
    sim.stepper.timer = None
    seen = set(rec.seen)
    assert not rec.stack
    assert {("velocity_jump",), ("velocity_jump", "kernel"), ("velocity_jump", "factorize"), ("step",),
            ("step", "kernel"), ("step", "solve"), ("step", "factorize")} <= seen
    assert ("step", "contact") in seen   # two tethers: the contact check rides on the step
    n = len(rec.seen)
    sim.advance(4.0)
    assert len(rec.seen) == n


def _without_started_steps(monkeypatch):
    """Stepper.march one step at a time, none started by the launch before it (each step
    starts with a launch of its own)."""
    plain = Stepper.march

    def alone(self, run):
        it = 0
        for j, (h, p) in enumerate(zip(run.hs, run.ps)):
            it = plain(self, March((h,), (p,), run.contact, (run.check_first or j > 0) and j not in run.unchecked))
            if run.after is not None and (run.at is None or j in run.at) and not run.after():
                break
        return it

    monkeypatch.setattr(Stepper, "march", alone)


@pytest.mark.parametrize("case", ["C", "J", "L"])
def test_the_next_step_started_by_the_last_launch_changes_no_number(case, monkeypatch):
    """The launch that ends a step also starts the next one (same formula, matrix reused):
    the run is bit for bit the one whose every step starts with a launch of its own, through
    speed kinks, remeshing and slack/taut switches under a kept matrix (J, L), and through
    a rollback and a speed change between steps (the started step is then void)."""
    def run():
        sim = Simulation(Scenario.load(case))
        sim.advance(300.0)
        saved = sim.get_state()
        sim.advance(420.0)
        sim.set_state(saved)              # a rollback, then the same steps again
        sim.advance(400.0)
        sim.set_climber_speed(0, -1.2 * sim.drives[0].rate(sim.t))   # a speed change between two steps
        sim.advance(2600.0)
        return sim.q.copy(), sim.v.copy(), dict(sim.stats), [str(e) for e in sim.events]

    started = run()
    _without_started_steps(monkeypatch)
    alone = run()
    assert started[2] == alone[2] and started[3] == alone[3]
    assert np.array_equal(started[0], alone[0]) and np.array_equal(started[1], alone[1])


def test_a_step_of_one_newton_iteration_costs_one_launch(monkeypatch):
    """Case C at its preset: the step kernel is launched once per Newton iteration (the
    next step's start rides on the last one), not once more per step."""
    def launches_per_iteration():
        sim = Simulation(Scenario.load("C"))
        sim.advance(10.0)
        k = sim.stepper._k
        count, launch = [0], k.launch

        def counted():
            count[0] += 1
            launch()

        k.launch = counted
        it0, steps0 = sim.stats["newton_iterations"], sim.stats["steps"]
        sim.advance(210.0)
        return count[0] / (sim.stats["newton_iterations"] - it0), sim.stats["steps"] - steps0

    ratio, steps = launches_per_iteration()
    assert steps == 400 and ratio < 1.06, ratio
    _without_started_steps(monkeypatch)
    ratio_alone, _ = launches_per_iteration()
    assert ratio_alone > 1.9, ratio_alone


def test_a_loop_of_step_calls_starts_each_next_step_early_and_changes_no_number(monkeypatch):
    """Simulation.step(h) called in a loop (no advance loop): one launch per Newton
    iteration, and the same state bit for bit as steps that each start afresh; a step of
    another size in between starts afresh."""
    def run():
        sim = Simulation(Scenario.load("C"))
        sim.advance(10.0)
        k, count = sim.stepper._k, [0]
        launch = k.launch

        def counted():
            count[0] += 1
            launch()

        k.launch = counted
        it0 = sim.stats["newton_iterations"]
        for i in range(300):
            sim.step(sim.dt if i != 150 else 0.5 * sim.dt)
        return sim.q.copy(), sim.v.copy(), dict(sim.stats), count[0] / (sim.stats["newton_iterations"] - it0)

    early = run()
    _without_started_steps(monkeypatch)
    alone = run()
    assert early[2] == alone[2]
    assert np.array_equal(early[0], alone[0]) and np.array_equal(early[1], alone[1])
    assert early[3] < 1.1 and alone[3] > 1.9, (early[3], alone[3])



# the default suite: J (remeshing inside runs) and one Newton iteration (failed steps retried)
@pytest.mark.parametrize("case, over", matrix([("C", {}), ("J", {}), ("L", {}), ("K", {}),
                                               ("C", {"climber.1.accel": 0.5, "climber.2.delay": 101.3}),
                                               ("C", {"solver.max_iterations": 1})],
                                              default=[("J", {}), ("C", {"solver.max_iterations": 1})]))
def test_runs_of_steps_are_the_loops_steps_one_by_one(case, over, monkeypatch):
    """The advance loop makes the steps between breakpoints, output times and remeshings as
    runs of the stepper (AdvanceLoop.run, Stepper.march): the same run, outputs, events and
    counts bit for bit as the loop stepping one step at a time, through speed kinks,
    remeshing (looked at after each step of a run, J, K and L remesh inside runs),
    slack/taut switches, a rollback and a speed change, an acceleration's end
    and a speed jump between output times, and with one Newton iteration allowed (steps of the runs fail and are retried at half the step)."""
    scenario = Scenario.load(case).with_overrides(over)

    def run():
        res = simulate(scenario, t_end=600.0)
        sim = Simulation(scenario)
        sim.advance(300.0)
        saved = sim.get_state()
        sim.advance(420.0)
        sim.set_state(saved)
        sim.advance(400.0)
        sim.set_climber_speed(0, -1.2 * sim.drives[0].rate(sim.t))
        sim.advance(2600.0)              # J, K and L remesh on the way (from 1392 s)
        stats = {k: v for k, v in res.stats.items() if k not in ("wall_time", "setup_time")}
        return (sim.q.copy(), sim.v.copy(), dict(sim.stats), [str(e) for e in sim.events],
                [res.series[n] for n in res.names], stats, [str(e) for e in res.events])

    made = []
    plain = AdvanceLoop.run

    def counted(self, *args):
        made.append(plain(self, *args))
        return made[-1]

    monkeypatch.setattr(AdvanceLoop, "run", counted)
    runs = run()
    assert sum(made) > 0.5 * runs[2]["steps"]   # most steps were made in runs
    if case != "C":
        assert any(e.split()[2] in ("divide", "merge") for e in runs[3])
    monkeypatch.setattr(AdvanceLoop, "run", lambda self, *args: 0)   # every step by the loop alone
    steps = run()
    assert runs[2:4] == steps[2:4] and runs[5:] == steps[5:]
    assert np.array_equal(runs[0], steps[0]) and np.array_equal(runs[1], steps[1])
    assert all(np.array_equal(a, b) for a, b in zip(runs[4], steps[4], strict=True))
    if "solver.max_iterations" in over:
        assert runs[2]["retries"] > 0


# the default suite: breakpoints and a speed jump, a contact stop at a row, remeshing between rows
@pytest.mark.parametrize("case, over, t_end", matrix([
    ("C", {}, 600.0),
    ("C", {"solver.output_interval": 0.7}, 300.0),                            # rows off the step grid
    ("C", {"climber.1.accel": 0.5, "climber.2.delay": 101.3}, 400.0),        # breakpoints, a speed jump
    ("C", {"climber.2.delay": 100.0}, 300.0),                                 # a speed jump at a row
    ("D", {}, 2100.0),                                                        # a contact stop between rows
    ("D", {"solver.output_interval": 0.5}, 2100.0),                           # ... at a row inside a run
    ("J", {}, 2600.0),                                                        # remeshing between rows
    ("K", {"solver.output_interval": 0.5}, 1500.0)],                          # ... at rows inside runs
    default=[("C", {"climber.1.accel": 0.5, "climber.2.delay": 101.3}, 400.0),
             ("D", {"solver.output_interval": 0.5}, 2100.0), ("J", {}, 2600.0)]))
def test_runs_that_pass_output_rows_give_the_rows_of_one_advance_call_per_row(case, over, t_end, monkeypatch):
    """simulate()'s runs of steps go on past output times (AdvanceLoop.advance_rows): the
    same rows, events, status and counts bit for bit as one advance(t_k, t_k+1) call per
    row, with fewer runs than rows; through a contact stop between rows and at a row,
    remeshing due between rows and at rows, breakpoints, a speed jump at a row and rows off
    the step grid."""
    scenario = Scenario.load(case).with_overrides(over)
    marches = [0]
    plain = Stepper.march

    def counted(self, *args, **kwargs):
        marches[0] += 1
        return plain(self, *args, **kwargs)

    monkeypatch.setattr(Stepper, "march", counted)

    def run():
        marches[0] = 0
        r = simulate(scenario, t_end=t_end)
        stats = {k: v for k, v in r.stats.items() if k not in ("wall_time", "setup_time")}
        return r, stats, [str(e) for e in r.events], marches[0]

    passing, stats, events, runs = run()
    rows = len(passing.time)
    assert runs < (0.25 if not over else 0.7) * rows, (runs, rows)   # (a restart's ramp makes single steps)

    def one_call_per_row(self, rows_):       # simulate's loop of advance calls, one per row
        for k in range(rows_.count):
            going = self.sim.advance(rows_.target(k), rows_.target(k + 1) if k + 1 < rows_.count else None)
            rows_.made(not going)
            if not going:
                return False
        return True

    monkeypatch.setattr(AdvanceLoop, "advance_rows", one_call_per_row)
    per_call, stats_1, events_1, runs_1 = run()
    assert runs_1 >= 0.9 * rows
    assert (passing.status, passing.message, stats, events) == (per_call.status, per_call.message, stats_1, events_1)
    assert np.array_equal(passing.time, per_call.time) and passing.names == per_call.names
    assert all(np.array_equal(passing.series[n], per_call.series[n], equal_nan=True) for n in passing.names)
    assert all(np.array_equal(passing.diagnostics[n], per_call.diagnostics[n], equal_nan=True)
               for n in passing.diagnostics)
    if case == "D":
        assert passing.status == "contact"
    if case in ("J", "K"):
        assert any(e.split()[2] in ("divide", "merge") for e in events)


def test_the_next_calls_target_lets_its_first_step_start_early_and_changes_no_number():
    """advance(t, then): the last step also starts the first step of advance(then), and
    the contact check of the state reached rides on that launch: per call one step
    launch and the contact kernel's launch fewer, the same run bit for bit, and a
    call to another target (the started step void) too."""
    def run(then: bool):
        sim = Simulation(Scenario.load("C"))
        sim.advance(10.0)
        k, launches, contacts = sim.stepper._k, [0], [0]
        launch, evaluate = k.launch, sim.contacts.evaluator.evaluate

        def counted():
            launches[0] += 1
            launch()

        def counted_contact(X):
            contacts[0] += 1
            return evaluate(X)

        k.launch, sim.contacts.evaluator.evaluate = counted, counted_contact
        seps = []
        for t in [20.0 + 10.0 * i for i in range(40)] + [415.0, 430.0]:
            sim.advance(t, t + 10.0 if then else None)
            out = sim.outputs()
            seps.append((out["separation[1]"], out["separation_min"]))
        return sim.q.copy(), sim.v.copy(), dict(sim.stats), seps, launches[0], contacts[0]

    early, alone = run(True), run(False)
    assert np.array_equal(early[0], alone[0]) and np.array_equal(early[1], alone[1])
    assert early[2] == alone[2] and early[3] == alone[3]
    assert alone[5] == 42 and early[5] <= 2, (alone[5], early[5])   # 415 s and 430 s were not announced
    assert alone[4] - early[4] >= 35, (alone[4], early[4])   # (not where the matrix is refreshed)
