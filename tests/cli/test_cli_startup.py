"""`pse --help`, `pse cases` and `pse run --help` answer at once: nothing heavy (Taichi,
NumPy, SciPy, matplotlib, Dask) is imported before the command that needs it, and each
takes under 0.5 s, or at most 4x the start of a bare interpreter (`python -c pass`) on a
machine loaded so much that the interpreter's own start is slow."""
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

PSE = Path(sys.executable).with_name("pse")
HEAVY = ("taichi", "numpy", "scipy", "matplotlib", "dask", "distributed", "fmpy")
# under half a second, or, where the machine is so loaded that a bare interpreter's start
# is slow too, at most 4x that start (these machines differ several times over and are
# often shared; on a quiet one python -c pass takes ~20 ms and these commands ~0.1 s)
LIMIT_S = 0.5
MAX_RATIO = 4.0


def _best_of(cmd, n=5) -> float:
    best = float("inf")
    for _ in range(n):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, env=dict(os.environ, TI_SKIP_VERSION_CHECK="ON"))
        best = min(best, time.perf_counter() - t0)
    return best


@pytest.mark.parametrize("args", [["--help"], ["cases"], ["run", "--help"]])
def test_help_and_cases_are_instant(args):
    base = _best_of([sys.executable, "-c", "pass"])
    t = _best_of([str(PSE), *args])
    print(f"pse {' '.join(args)}: {t:.3f} s, python -c pass {base:.3f} s, ratio {t / base:.1f}")
    assert t < max(LIMIT_S, MAX_RATIO * base), f"pse {' '.join(args)} took {t:.2f} s ({t / base:.1f}x python -c pass)"


def test_parser_imports_nothing_heavy():
    code = ("import sys; from pse_taichi.cli import build_parser; build_parser(); "
            f"print([m for m in {HEAVY!r} if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    assert out.strip() == "[]"


def test_the_import_graph_has_no_circles_and_the_core_imports_nothing_above_it():
    """benchmarks/import_graph.py --check: the layers of the package hold."""
    script = Path(__file__).resolve().parents[2] / "benchmarks" / "import_graph.py"
    p = subprocess.run([sys.executable, str(script), "--check"], capture_output=True, text=True)
    assert p.returncode == 0, p.stdout[-2000:]
    assert "circles: none" in p.stdout and "upward imports: none" in p.stdout
