"""The paper's qualitative findings (SPEC section 7): parallel = single for A and B, C
separates, D reaches contact, and the Coriolis direction of a moving climber."""
import numpy as np
import pytest

from pse_taichi.core import observables as obs
from pse_taichi.io import snapshot_nodes

FULL = {"solver.dt": 2.0}
DOWN = {"climber.1.start": 100e3, "climber.1.stop": 900e3, "climber.1.speed": -50.0}


@pytest.mark.parametrize("case,single_over", [("A", {}), ("B", DOWN)])
def test_parallel_equals_single_tether(run_case, case, single_over):
    """Equal climber motions on both tethers: every line's alpha equals the single tether's
    within 0.1 % of the peak angle over the full transfer."""
    par = run_case(case, **FULL)
    single = run_case("single", **FULL, **single_over)
    assert par.status == single.status == "completed"
    for i in (1, 2):
        s = single[f"tether[1].alpha[{i}]"]
        peak = np.max(np.abs(s))
        assert peak > np.radians(2.0)  # a real libration, several degrees
        for j in (1, 2):
            a = par[f"tether[{j}].alpha[{i}]"]
            assert np.max(np.abs(a - s)) < 1e-3 * peak, (j, i)


def _chord_offset(result, k, tether, node_kind="climber"):
    """Along-track offset (m) of tether's climber from the main-sub chord, snapshot k."""
    snap = snapshot_nodes(result.snapshots, k)
    d = result.diagnostics
    R = obs.orbital_frame(np.array([d["cm_x"][k], d["cm_y"][k], d["cm_z"][k]]),
                          np.array([d["cm_vx"][k], d["cm_vy"][k], d["cm_vz"][k]]))
    nodes = np.flatnonzero(snap["node_tether"] == tether)
    X = snap["node_r"][nodes] @ R.T
    inner = nodes[1:-1][snap["node_mass"][nodes[1:-1]] > 0] - nodes[0]
    c = X[inner[0]]
    top, bot = X[0], X[-1]
    s = (c[2] - top[2]) / (bot[2] - top[2])
    return c[0] - (top[0] + s * (bot[0] - top[0]))


def test_coriolis_pushes_upward_climber_trailing(run_case):
    """Case C: tether 1's climber moves up and lags (-X_o); tether 2's moves down and leads."""
    r = run_case("C", **{"solver.t_end": 2000.0})
    k = len(r.time) - 1
    assert _chord_offset(r, k, 0) < -1e3
    assert _chord_offset(r, k, 1) > 1e3
    assert r["tether[1].alpha[1]"][-1] > 0 > r["tether[2].alpha[1]"][-1]


def test_case_C_tethers_separate(run_case):
    r = run_case("C", **{"solver.t_end": 4000.0})
    assert r.status == "completed" and r.first_contact() is None
    D = 10e3
    assert np.min(r["separation_min"]) > 0.9 * D  # the ends stay D apart, the middles bow outward
    k = len(r.time) - 1
    gap = _chord_offset(r, k, 1) - _chord_offset(r, k, 0)  # climber 2 minus climber 1, along-track
    assert gap > 1.5 * D


def test_case_D_tethers_close_until_contact(run_case):
    r = run_case("D")
    ev = r.first_contact()
    assert r.status == "contact" and ev is not None
    assert 500.0 < ev.time < 8000.0
    assert r.time[-1] == pytest.approx(ev.time)
    sep = r["separation[1]"]
    assert sep[0] == pytest.approx(10e3, rel=1e-3)
    assert np.min(r["separation_min"]) < r.scenario.contact_distance() or ev.detail["passed_through"]
    # the separation falls steadily over the last half of the run
    half = len(sep) // 2
    assert np.all(np.diff(sep[half:-1]) < 0)


def test_contact_can_be_ignored(run_case):
    r = run_case("D", **{"contact.stop": False, "solver.t_end": 3000.0})
    assert r.status == "completed" and r.first_contact() is not None
    assert r.time[-1] == pytest.approx(3000.0)
    assert bool(r["contact"][-1])
