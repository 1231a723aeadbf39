"""The tether's libration: the chord main satellite -> sub-satellite (``tether[j].pitch``,
``tether[j].roll``, paper eq. 7 on that line), its residual at arrival, and the climbers'
swing about it (:mod:`pse_taichi.analysis.metrics`)."""
import dataclasses
import math

import numpy as np
import pytest

from pse_taichi import Scenario, Simulation, simulate
from pse_taichi.analysis import metrics
from pse_taichi.core import observables as obs
from pse_taichi.outputs import of_kind

pytestmark = pytest.mark.filterwarnings("ignore:.*energy balance is off:RuntimeWarning")


def at_rest(case: str, **over) -> Scenario:
    sc = Scenario.load(case)
    rest = {f"climber.{i + 1}.speed": 0.0 for i in range(len(sc.data["climber"]))}
    return sc.with_overrides({**rest, **over})


def frame_of(sim: Simulation):
    """Centre of mass (m) and the orbital frame (rows X_o, Y_o, Z_o) of the current state."""
    d = sim.diagnostics()
    r = np.array([d["cm_x"], d["cm_y"], d["cm_z"]])
    v = np.array([d["cm_vx"], d["cm_vy"], d["cm_vz"]])
    return r, obs.orbital_frame(r, v)


def rotate_about_cm(sim: Simulation, pitch: float, roll: float) -> None:
    """Turn every node about the centre of mass: first by ``roll`` about X_o (Z_o toward
    +Y_o), then by ``pitch`` about Y_o (-Z_o toward -X_o).  A line along -Z_o (top to
    bottom of a radial tether) becomes -l (cos(roll) sin(pitch), -sin(roll),
    cos(roll) cos(pitch)), whose eq. (7) angles are (pitch, roll).  The centre of mass,
    and with it the orbital frame, stays where it is (the masses move rigidly about it)."""
    r_cm, F = frame_of(sim)
    u = (sim.q[:, :3] - r_cm) @ F.T
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    uy, uz = u[:, 1] * cr - u[:, 2] * sr, u[:, 1] * sr + u[:, 2] * cr
    ux, uz = u[:, 0] * cp + uz * sp, -u[:, 0] * sp + uz * cp
    sim.q[:, :3] = r_cm + np.stack([ux, uy, uz], axis=1) @ F


# ----------------------------------------------------------------------------- the angles
def test_chord_angles_are_named_per_tether_in_the_outputs():
    sim = Simulation(Scenario.load("L"))
    names = sim.output_names()
    assert of_kind(names, "pitch") == ["tether[1].pitch", "tether[2].pitch"]
    assert of_kind(names, "roll") == ["tether[1].roll", "tether[2].roll"]
    # in a tether's columns after its lines' angles, before its climbers' positions
    i = names.index("tether[1].pitch")
    assert names[i - 1] == "tether[1].beta[3]" and names[i + 1] == "tether[1].roll"
    assert names[i + 2] == "tether[1].climber[1].position"
    assert set(sim.outputs()) == set(names)


def test_chord_angles_are_zero_at_the_relative_equilibrium():
    """A single tether at rest hangs straight along the radial: its chord, like its
    lines, has no angle, and its climber sits on the chord."""
    r = simulate(at_rest("single", **{"solver.t_end": 100.0}))
    for n in ("tether[1].pitch", "tether[1].roll"):
        assert np.max(np.abs(r[n])) < 1e-12, n
    assert metrics.climber_swing(r, at=0.0)["tether[1].climber[1]"] < 1e-6   # m, of 1000 km


@pytest.mark.parametrize("pitch, roll", [(0.1, 0.0), (-0.2, 0.0), (0.1, -0.05), (0.0, 0.03)])
def test_a_turned_straight_tether_has_its_turn_as_chord_angles(pitch, roll):
    """The equilibrium tether turned rigidly about the centre of mass: the chord's pitch
    and roll are the turn's angles, with eq. (7)'s signs (pitch > 0: the sub-satellite
    trails the main satellite along X_o; roll > 0: it lies on the +Y_o side of it), and every
    line, the tether being straight, has the chord's angles."""
    sim = Simulation(at_rest("single"))
    rotate_about_cm(sim, pitch, roll)
    out = sim.outputs()
    assert out["tether[1].pitch"] == pytest.approx(pitch, abs=1e-12)
    assert out["tether[1].roll"] == pytest.approx(roll, abs=1e-12)
    for i in (1, 2):
        assert out[f"tether[1].alpha[{i}]"] == pytest.approx(out["tether[1].pitch"], abs=1e-12)
        assert out[f"tether[1].beta[{i}]"] == pytest.approx(out["tether[1].roll"], abs=1e-12)
    # the sign, read off the positions in the orbital frame
    _r, F = frame_of(sim)
    top, bottom = sim.mesh.top_nodes()[0], sim.mesh.bottom_nodes()[0]
    R = F @ (sim.q[bottom, :3] - sim.q[top, :3])
    assert R[2] < 0
    assert (R[0] < 0) == (pitch > 0) if pitch else abs(R[0]) < 1e-6
    assert (R[1] > 0) == (roll > 0) if roll else abs(R[1]) < 1e-6
    # and the climber stays on the chord
    assert obs.chord_offsets(sim.mesh.node_tether, sim.q[:, :3], sim.mesh.node_mass)[0][0] < 1e-6


@pytest.mark.parametrize("case, t", [("C", 600.0), ("L", 400.0)])
def test_chord_angles_are_eq7_of_the_line_from_main_to_sub_satellite(case, t):
    """In a moving, bent run (the climbers off the chord), the outputs are eq. (7) of the
    end satellites' positions in the orbital frame, to round-off, and differ from the
    lines' angles."""
    sim = Simulation(Scenario.load(case))
    sim.advance(t)
    out = sim.outputs()
    _r, F = frame_of(sim)
    X = sim.q[:, :3]
    for j in range(sim.mesh.n_tethers):
        top, bottom = sim.mesh.top_nodes()[j], sim.mesh.bottom_nodes()[j]
        R = F @ (X[bottom] - X[top])
        alpha = math.atan(R[0] / R[2])
        beta = math.atan(-R[1] / (R[2] * math.cos(alpha) + R[0] * math.sin(alpha)))
        assert out[f"tether[{j + 1}].pitch"] == pytest.approx(alpha, abs=1e-14)
        assert out[f"tether[{j + 1}].roll"] == pytest.approx(beta, abs=1e-14)
        assert abs(out[f"tether[{j + 1}].pitch"] - out[f"tether[{j + 1}].alpha[1]"]) > 1e-7


def test_the_result_records_the_chord_angles_of_each_row():
    """simulate's columns are eq. (7) of the chord of the state kept at each output time
    (its snapshot, in the frame of its centre of mass)."""
    r = simulate(Scenario.load("C").with_overrides({"solver.t_end": 600.0, "solver.output_interval": 100.0}))
    snap, d = r.snapshots, r.diagnostics
    o = snap["snap_offsets"]
    for k in range(len(r.time)):
        F = obs.orbital_frame([d["cm_x"][k], d["cm_y"][k], d["cm_z"][k]], [d["cm_vx"][k], d["cm_vy"][k], d["cm_vz"][k]])
        tether, X = snap["node_tether"][o[k]:o[k + 1]], snap["node_r"][o[k]:o[k + 1]]
        for j in (0, 1):
            nodes = np.flatnonzero(tether == j)
            alpha, beta = obs.libration_angles(F @ (X[nodes[-1]] - X[nodes[0]]))
            assert r[f"tether[{j + 1}].pitch"][k] == pytest.approx(float(alpha), abs=1e-14)
            assert r[f"tether[{j + 1}].roll"][k] == pytest.approx(float(beta), abs=1e-14)
    assert np.max(np.abs(r["tether[1].pitch"] - r["tether[1].alpha[1]"])) > 1e-7


# ----------------------------------------------------------------------------- the climbers' swing
def test_line_distance():
    A, B = np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, -10.0])
    P = np.array([[3.0, 4.0, -2.0], [0.0, 0.0, 7.0], [-1.0, 0.0, 20.0]])
    np.testing.assert_allclose(obs.line_distance(P, A, B), [5.0, 0.0, 1.0], rtol=0, atol=1e-15)


def _planted(result, offsets: dict[float, float]):
    """``result`` with the first climber of tether 1 moved off the chord (in the orbit
    plane, square to it) by ``offsets[t]`` metres at the snapshot of time t."""
    snap = dict(result.snapshots)
    node_r = snap["node_r"].copy()
    o = snap["snap_offsets"]
    for k, t in enumerate(snap["snap_time"]):
        sl = slice(int(o[k]), int(o[k + 1]))
        nodes = np.flatnonzero(snap["node_tether"][sl] == 0) + o[k]
        inner = nodes[1:-1]
        c = inner[snap["node_mass"][inner] > 0][0]
        chord = node_r[nodes[-1]] - node_r[nodes[0]]
        normal = np.cross(node_r[nodes[0]], chord)          # the orbit normal: the tether is in the plane
        n = np.cross(chord, normal)
        node_r[c] += offsets.get(float(t), 0.0) * n / np.linalg.norm(n)
    snap["node_r"] = node_r
    return dataclasses.replace(result, snapshots=snap)


def test_the_swing_is_the_largest_offset_from_the_chord_after_the_time():
    """A climber planted off the chord by +-a after ``at`` (and by 3a before it, which
    must not count) swings by a; the other tether's climber, untouched, by nothing; the
    default time is the arrival."""
    r = simulate(at_rest("C", **{"solver.t_end": 100.0}))
    a = 250.0
    base = metrics.climber_swing(r, at=40.0)
    assert set(base) == {"tether[1].climber[1]", "tether[2].climber[1]"}
    assert max(base.values()) < 3.0                  # m: the parallel tethers' equilibrium is nearly straight
    planted = _planted(r, {20.0: 3 * a, 40.0: 0.4 * a, 50.0: -a, 60.0: 0.2 * a, 90.0: -0.5 * a})
    swing = metrics.climber_swing(planted, at=40.0)
    assert swing["tether[1].climber[1]"] == pytest.approx(a, abs=base["tether[1].climber[1]"] + 1e-6)
    assert swing["tether[2].climber[1]"] == base["tether[2].climber[1]"]
    assert metrics.climber_swing(planted, at=10.0)["tether[1].climber[1]"] == pytest.approx(3 * a, abs=3.0)
    assert metrics.arrival_time(r.scenario) == 0.0
    assert metrics.climber_swing(planted) == metrics.climber_swing(planted, at=0.0)
    assert metrics.swing_or_nan(planted, at=40.0) == max(swing.values())
    with pytest.raises(ValueError, match="before 200 s"):
        metrics.climber_swing(r, at=200.0)
    assert math.isnan(metrics.swing_or_nan(r, at=200.0))


# ----------------------------------------------------------------------------- the residual
def test_the_residual_of_an_impulsive_stop_is_in_the_lines_not_in_the_chord():
    """The constant-speed single-tether transfer and examples/single-smooth-stop.toml (at a
    coarse 4 s step): the instantaneous stop leaves line 1 with ~33 deg, most of it the
    climber's swing, and the tether's chord with ~3.3 deg; the designed schedule stops the
    climber without setting it swinging (its lines' residual ~1/10) and leaves the
    chord's about as it was.  The swing after the arrival measures the same thing, m."""
    got = {}
    for name in ("single", "examples/single-smooth-stop.toml"):
        sc = Scenario.load(name).with_overrides({"solver.dt": 4.0})
        t_arr = metrics.arrival_time(sc)
        r = simulate(sc, t_end=t_arr + 3000.0)
        chord = metrics.residual_libration(r)
        assert list(chord) == ["tether[1].pitch"]
        lines = metrics.climber_residual_libration(r)
        assert list(lines) == ["tether[1].alpha[1]", "tether[1].alpha[2]"]
        assert metrics.residual_or_nan(r) == chord
        assert metrics.residual_or_nan(r, names=metrics.climber_line_names(r)) == lines
        got[name] = chord["tether[1].pitch"], max(lines.values()), metrics.swing_or_nan(r)
    (c0, l0, s0), (c1, l1, s1) = got.values()
    assert math.degrees(c0) == pytest.approx(3.29, abs=0.05)
    assert math.degrees(l0) == pytest.approx(33.0, abs=0.5)
    assert 0.95 < c1 / c0 < 1.0
    assert l1 / l0 < 0.11
    assert s0 > 5e3 and s1 < 200.0                      # m: kilometres of swing against metres


def test_the_chord_residual_needs_the_arrival():
    sc = Scenario.load("single").with_overrides({"climber.1.stop": 850e3, "climber.1.delay": 100.0})
    r = simulate(sc, t_end=500.0)                       # arrival at 1100 s
    with pytest.raises(ValueError, match="before the arrival"):
        metrics.residual_libration(r)
    assert all(math.isnan(v) for v in metrics.residual_or_nan(r).values())
    assert list(metrics.residual_or_nan(r)) == ["tether[1].pitch"]
    assert math.isnan(metrics.swing_or_nan(r))


def test_the_designed_schedules_leave_a_fraction_of_the_tethers_libration():
    """docs/design.md sections 5.1 and 6 at the scenarios' own step (0.5 s): the climber's
    designed schedule leaves at most a tenth of the constant-speed transfer's chord
    residual, and the designed sub-satellite reel (with the constant-speed climber, its
    free length within L +- 10 % and back at L) at most a fifth of the transfer's without
    reeling, measured when every drive is at rest."""
    def chord(name, **over):
        sc = Scenario.load(name).with_overrides(over)
        t = metrics.settle_time(sc)
        r = simulate(sc, t_end=t + 2 * sc.solver.output_interval)
        return r, max(metrics.residual_libration(r).values())

    _, c0 = chord("single")
    _, c1 = chord("examples/single-designed.toml")
    assert c1 < 0.1 * c0, (math.degrees(c1), math.degrees(c0))
    _, still = chord("examples/single-reel.toml", **{"reel.1.profile": [[0.0, 0.0]]})
    assert still == pytest.approx(c0, rel=1e-3)                # the same transfer without reeling
    r, c2 = chord("examples/single-reel-designed.toml")
    assert c2 < 0.2 * still, (math.degrees(c2), math.degrees(still))
    L = r["tether[1].length"]
    sc = r.scenario
    assert sc.tether.length * 0.9 < L.min() and L.max() < sc.tether.length * 1.1
    assert L[-1] == pytest.approx(sc.tether.length, abs=1e-3)
    assert metrics.settle_time(sc) > metrics.arrival_time(sc)  # the reel goes on after the climber's arrival
