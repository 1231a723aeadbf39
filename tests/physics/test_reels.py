"""Reels at the end satellites (docs/reels.md, docs/derivation.md "Reels"): the scenario's
[[reel]] tables, the material paid out and stored, the balances, the rigid limit against
an independent dumbbell (reel_reference.py) and Li & Zhu's finding."""
import numpy as np
import pytest

from pse_taichi import Scenario, ScenarioError, Simulation, simulate
from pse_taichi.cli import main
from pse_taichi.simulation import energy_imbalance

from reel_reference import dumbbell_pitch
from suites import matrix

RHOA = 1440.0 * 2e-6          # kg/m, the presets' tether


def _reel(end="bottom", rate=5.0, lo=9.0e5, hi=1.1e6, tether=1, profile=None):
    """A reel that ramps to ``rate`` (m/s paid out) over 1000 s, holds it to 15 000 s and
    ramps back to rest at 16 000 s (``rate`` x 15 000 m paid out)."""
    return {"tether": tether, "end": end, "min_length": lo, "max_length": hi,
            "profile": profile or [[0.0, 0.0], [1000.0, rate], [15000.0, rate], [16000.0, 0.0]]}


def _single(reels=(), t_end=16000.0, remesh=False, elements=2, climber=True, **solver):
    """Case `single` (its climber from 0.9 L up to 0.1 L at 50 m/s, 16 000 s) with reels."""
    d = dict(Scenario.load("single").data)
    d["solver"] = {**d["solver"], "t_end": t_end, "output_interval": 50.0, **solver}
    d["tether"] = {**d["tether"], "elements": elements}
    d["mesh"] = {**d["mesh"], "remesh": remesh}
    d["reel"] = list(reels)
    if not climber:
        d["climber"] = []
    return Scenario(d)


def _total_mass(result) -> np.ndarray:
    """Satellites + climbers + free tether (rho A (p_N - p_0)) at each row, kg."""
    sn = result.snapshots
    off = sn["snap_offsets"]
    return np.array([sn["node_mass"][a:b].sum() + RHOA * (sn["node_p"][b - 1] - sn["node_p"][a])
                     for a, b in zip(off[:-1], off[1:])])


# ----- the scenario ---------------------------------------------------------
@pytest.mark.parametrize("reel,match", [
    (_reel(end="middle"), "reel.1.end = 'middle': must be 'top'"),
    (_reel(tether=2), "reel.1.tether = 2: there are 1 tethers"),
    (_reel(lo=1.01e6), "must enclose tether.length"),
    (_reel(hi=9.9e5), "must enclose tether.length"),
    (_reel(hi=5.0e6), "reel.1.max_length = 5e+06 m: satellites.sub_mass = 10000 kg holds"),
    (_reel(end="top", hi=1e10), "satellites.main_mass"),
    (_reel(profile=[[10.0, 1.0], [5.0, 1.0]]), "reel.1.profile"),
    (_reel(profile=[[0.0, 1e5]]), "reel.1.profile, point 1 (t = 0 s): 100000 m/s: must stay below"),
    (_reel(lo=7.0e5, profile=[[0.0, -100.0]]), "reel.1: the bottom end passes climber.1 (by 50000 m at t = 3000 s)"),
    ({**_reel(), "speed": 1.0}, "reel 1: unknown key 'speed'"),
    ({k: v for k, v in _reel().items() if k != "min_length"}, "reel 1: missing key 'min_length'"),
])
def test_bad_reels_are_refused_with_the_key(reel, match):
    with pytest.raises(ScenarioError, match=match.replace("(", r"\(").replace(")", r"\)").replace("+", r"\+")):
        _single([reel])


def test_two_reels_on_one_tether_are_refused():
    with pytest.raises(ScenarioError, match="tether 1 has a reel already"):
        _single([_reel(), _reel(end="top")])


def test_reel_keys_resolve_and_round_trip():
    sc = _single([_reel()])
    assert sc.get("reel.1.end") == "bottom" and sc.reel[0].max_length == 1.1e6
    assert sc.reel[0].profile[1] == (1000.0, 5.0)
    assert sc.set("reel.1.max_length", 1.05e6).reel[0].max_length == 1.05e6
    assert Scenario(__import__("tomllib").loads(sc.to_toml())).data["reel"] == sc.data["reel"]
    with pytest.raises(ScenarioError, match="there are 1 reels"):
        sc.set("reel.2.end", "top")


@pytest.mark.parametrize("elements,args,match", [
    (2, ["--set", "reel.1.end=sideways"], "reel.1.end = 'sideways': must be 'top'"),
    (8, [], "reel.1: at t = 12500 s the bottom end comes within 5000 m of p = 875000 m; the end element keeps"),
])
def test_the_command_line_refuses_a_bad_reel_in_one_line(capsys, tmp_path, elements, args, match):
    """Refused before anything runs: by the scenario's checks, and by the model's set-up
    (the end element of a fixed mesh of 125 km elements keeps 12.5 km)."""
    f = tmp_path / "reel.toml"
    f.write_text(_single([_reel(rate=-10.0, lo=8.8e5)], climber=False, elements=elements).to_toml())
    out = tmp_path / "r.csv"
    assert main(["run", str(f), *args, "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0] and "Traceback" not in err[0], err
    assert not out.exists()


def test_the_reel_stops_for_good_at_a_length_limit():
    sim = Simulation(_single([_reel(rate=10.0, hi=1.05e6)], climber=False))
    drv = sim.reels[0].drive
    assert drv.extent() == (1.0e6, 1.05e6)
    t_stop = drv.arrival()
    assert 1000.0 < t_stop < 6000.0 and drv.rate(t_stop + 1.0) == 0.0 and drv.position(1e5) == 1.05e6


# ----- the physics -------------------------------------------------------
# the default suite: both ends, with and without remeshing (both rates: the dumbbell tests below)
@pytest.mark.parametrize("end,rate,remesh", matrix([("bottom", 5.0, False), ("top", -5.0, False),
                                                    ("bottom", -5.0, True), ("top", 5.0, True)],
                                                   default=[("top", -5.0, False), ("bottom", -5.0, True)]))
def test_mass_is_conserved_and_the_balances_hold(end, rate, remesh):
    """Tether + stored material + satellites + climber constant to rounding; the end
    node's p where the reel puts it; the energy balance with the reel's work; angular
    momentum as without reeling (the reel's forces are internal)."""
    r = simulate(_single([_reel(end, rate)], remesh=remesh, elements=8 if remesh else 2))
    assert r.status == "completed"
    if remesh:
        assert {e.kind for e in r.events} == {"divide", "merge"}
    m = _total_mass(r)
    assert np.abs(m - m[0]).max() <= 1e-12 * m[0]
    sn, off = r.snapshots, r.snapshots["snap_offsets"]
    end_node = off[1:] - 1 if end == "bottom" else off[:-1]
    paid = rate * 15000.0
    p_end = sn["node_p"][end_node]
    assert p_end[-1] == pytest.approx(1.0e6 + paid if end == "bottom" else -paid, abs=1e-6)
    length = r["tether[1].length"]
    assert length[0] == 1.0e6 and length[-1] == pytest.approx(1.0e6 + paid, abs=1e-6)
    assert np.array_equal(length, sn["node_p"][off[1:] - 1] - sn["node_p"][off[:-1]])
    stored = sn["node_mass"][end_node] - sn["node_mass"][end_node[0]]
    assert stored[-1] == pytest.approx(-RHOA * paid, rel=1e-12)
    assert energy_imbalance(r.diagnostics) < (2e-3 if remesh else 5e-5)
    # the integrator's drift without reeling is ~1e-11 of H here; without the stored
    # material's momentum term on the satellite's rows it would be 2e-5
    H = r.diagnostics["angular_momentum_z"]
    assert np.abs(H - H[0]).max() < 1e-10 * abs(H[0])


def test_a_jump_of_the_reel_rate_is_an_impulse_that_the_energy_balance_counts():
    """The reel starts and stops at 4 m/s instantly: the velocity jumps' work (T+ - T-)
    is the reel's; what remains of the balance is the integrator's, second order in dt
    (the start from the equilibrium leaves as much without reeling)."""
    prof = [[500.0, 0.0], [500.0, 4.0], [6000.0, 4.0], [6000.0, 0.0]]
    share = []
    for dt in (0.5, 0.25):
        r = simulate(_single([_reel(profile=prof)], t_end=8000.0, climber=False, dt=dt))
        assert r.status == "completed"
        assert r.snapshots["node_p"][-1] == pytest.approx(1.0e6 + 4.0 * 5500.0, abs=1e-6)
        share.append(energy_imbalance(r.diagnostics))
    assert share[0] < 2e-4 and share[1] < share[0] / 3.5, share


def test_a_restored_state_repeats_a_reeling_run_bit_for_bit():
    sim = Simulation(_single([_reel(end="top", rate=5.0)], remesh=True, elements=8))
    sim.advance(3000.0)
    saved = sim.get_state()
    sim.advance(6000.0)
    sim.sync_reel_masses()
    first = sim.q.copy(), sim.mesh.node_mass.copy()
    sim.set_state(saved)
    sim.advance(6000.0)
    assert np.array_equal(sim.q, first[0])
    sim.sync_reel_masses()
    assert np.array_equal(sim.mesh.node_mass, first[1])
    assert sim.mesh.node_mass[0] == sim.reels[0].mass(sim.q[0, 3]) < 1e7


# ----- verified against an independent dumbbell --------------------------
L_RIGID = 1.0e5


@pytest.mark.parametrize("rate", [1.0, -1.0], ids=["deploy", "retrieve"])
def test_rigid_limit_matches_the_variable_length_dumbbell(rate):
    """A stiff (EA 100x), nearly massless (rho 1 kg/m^3), damped (eta 10 s) tether of
    100 km (l/R = 0.2 %: the dumbbell's gravity gradient is exact to that) reels 6 km out
    or in at the sub-satellite; the peak pitch over 30 000 s is the dumbbell's to 1 %."""
    prof = [[0.0, 0.0], [2000.0, rate], [6000.0, rate], [8000.0, 0.0]]
    d = dict(Scenario.load("single").data)
    d["climber"] = []
    d["tether"] = {**d["tether"], "length": L_RIGID, "density": 1.0, "youngs_modulus": 7.2e12, "damping": 10.0}
    d["solver"] = {**d["solver"], "dt": 1.0, "t_end": 30000.0, "output_interval": 50.0}
    d["reel"] = [_reel(rate=rate, lo=0.9 * L_RIGID, hi=1.1 * L_RIGID, profile=prof)]
    sc = Scenario(d)
    r = simulate(sc)
    assert r.status == "completed"
    tp = sc.tether_params()[0]
    ref, length = dumbbell_pitch(tp.main_mass, tp.sub_mass, L_RIGID, prof, r.stats["omega0"], 30000.0, r.time,
                                 stored_slope=-tp.rhoA)
    model = r["tether[1].pitch"]
    peak, peak_ref = model[np.argmax(np.abs(model))], ref[np.argmax(np.abs(ref))]
    assert abs(peak - peak_ref) <= 0.01 * abs(peak_ref), (peak, peak_ref)
    assert np.abs(model - ref).max() <= 0.02 * abs(peak_ref)
    assert length[-1] == pytest.approx(L_RIGID + 6000.0 * rate, rel=1e-9)


# ----- Li & Zhu (2019): reeling at the sub-satellite against a climber's libration ----
@pytest.mark.parametrize("remesh,elements", [(False, 2), pytest.param(True, 8, marks=pytest.mark.slow)],
                         ids=["fixed-mesh", "remeshing"])
def test_deployment_lowers_and_retrieval_raises_the_climbers_libration(remesh, elements):
    """The climber of case `single` climbs 800 km; paying out 75 km at the sub-satellite
    during the transfer lowers the peak pitch, reeling 75 km in raises it (the paper's two
    elements; and 8 with the mesh following the climber and the reel end)."""
    peak = {}
    for name, reels in (("none", []), ("deploy", [_reel(rate=5.0)]), ("retrieve", [_reel(rate=-5.0)])):
        r = simulate(_single(reels, remesh=remesh, elements=elements))
        assert r.status == "completed"
        peak[name] = np.abs(r["tether[1].pitch"]).max()
        assert ("tether[1].length" in r.names) == bool(reels)    # an output of the reeled tethers
    assert peak["deploy"] < 0.5 * peak["none"] < peak["none"] < 0.5 * peak["retrieve"], peak
