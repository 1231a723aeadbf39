"""Result files (SPEC section 5) and the command line."""
import csv
import subprocess
import sys

import numpy as np
import pytest

from pse_taichi import Scenario, simulate
from pse_taichi.cli import main
from pse_taichi.io import read_csv, snapshot_nodes, write_csv, write_npz


@pytest.fixture(scope="module")
def short():
    return simulate(Scenario.load("C").with_overrides({"solver.t_end": 30.0, "solver.output_interval": 10.0}))


def test_csv_layout(short, tmp_path):
    f = write_csv(short, tmp_path / "c.csv")
    first = f.read_text().splitlines()[0]
    assert first.startswith('"time","tether[1].alpha[1]"')
    header = next(csv.reader(f.open()))
    assert header == ["time", *short.names]
    for name in ("tether[1].climber[1].position", "tether[2].tension_top", "tether[2].tension_bottom",
                 "separation[1]", "separation_min", "contact", "tether[2].beta[2]"):
        assert name in header
    names, data = read_csv(f)
    assert data.shape == (4, 1 + len(names))
    np.testing.assert_array_equal(data[:, 0], [0, 10, 20, 30])
    np.testing.assert_array_equal(data[:, 1 + names.index("tether[1].alpha[1]")], short["tether[1].alpha[1]"])


def test_npz_layout(short, tmp_path):
    f = write_npz(short, tmp_path / "c.npz")
    z = np.load(f)
    S = len(z["snap_time"])
    assert S == 4 and z["snap_offsets"].shape == (S + 1,)
    N = z["snap_offsets"][-1]
    assert z["node_r"].shape == (N, 3) and z["node_v"].shape == (N, 3)
    for k in ("node_tether", "node_p", "node_pdot", "node_mass"):
        assert z[k].shape == (N,)
    for k in ("rhoA", "EA", "mu"):
        assert z[k].shape == ()
    assert float(z["EA"]) == pytest.approx(72e9 * 2e-6)
    snap = snapshot_nodes(z, 2)
    # nodes of one tether in order of p, main satellite (p = 0) first
    for j in (0, 1):
        p = snap["node_p"][snap["node_tether"] == j]
        assert p[0] == 0.0 and np.all(np.diff(p) > 0)
    np.testing.assert_array_equal(z["tether[1].alpha[1]"], short["tether[1].alpha[1]"])
    assert "[[climber]]" in str(z["scenario_toml"])
    # the saved scenario reloads to the same data
    assert Scenario(__import__("tomllib").loads(str(z["scenario_toml"]))).data == short.scenario.data


def test_cli_run_and_cases(tmp_path, capsys):
    out_csv, out_npz = tmp_path / "r.csv", tmp_path / "r.npz"
    rc = main(["run", "C", "--t-end", "20", "--output-interval", "5", "--set", "climber.2.speed=-40",
               "--out", str(out_csv), "--out", str(out_npz), "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "completed" in text and "steps" in text
    names, data = read_csv(out_csv)
    assert data[-1, 0] == 20.0
    pos = data[:, 1 + names.index("tether[2].climber[1].position")]
    assert pos[-1] == pytest.approx(100e3 + 40 * 20)
    assert out_npz.exists()
    assert main(["cases"]) == 0
    listed = capsys.readouterr().out.split()
    for c in "ABCDEFG":
        assert c in listed
    assert "single" in listed


def test_cli_bad_input_exit_code(tmp_path, capsys):
    assert main(["run", "C", "--set", "tether.length=-1", "--out", str(tmp_path / "x.csv")]) == 2
    assert "tether.length" in capsys.readouterr().err
    assert main(["run", "C", "--out", str(tmp_path / "x.txt")]) == 2
    assert not (tmp_path / "x.csv").exists()


def test_cli_newton_failure_saves_last_good_state(tmp_path, capsys):
    out = tmp_path / "f.csv"
    rc = main(["run", "C", "--t-end", "10", "--set", "solver.max_iterations=1", "--set", "solver.tolerance=1e-15",
               "--set", "solver.max_retries=1", "--out", str(out), "--no-progress"])
    assert rc == 3
    assert "Newton did not converge" in capsys.readouterr().out
    names, data = read_csv(out)
    assert data.shape[0] >= 1


def test_console_script_runs():
    r = subprocess.run([sys.executable, "-m", "pse_taichi.cli", "cases"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "single" in r.stdout


def test_cli_run_reports_the_energy_balance_and_warns_when_it_is_off(tmp_path, capsys):
    out = str(tmp_path / "r.csv")
    assert main(["run", "C", "--t-end", "300", "--out", out, "--no-progress"]) == 0
    cap = capsys.readouterr()
    assert "energy balance 0.00" in cap.out and "warning" not in cap.err
    # Backward Euler at 4 s dissipates what the drive puts in: the run says so, in one line
    assert main(["run", "C", "--t-end", "300", "--dt", "4", "--set", "solver.integrator=euler",
                 "--out", out, "--no-progress"]) == 0
    cap = capsys.readouterr()
    assert "pse run: warning: C: the energy balance is off by" in cap.err and "euler at dt = 4 s" in cap.err
    assert "Traceback" not in cap.err
