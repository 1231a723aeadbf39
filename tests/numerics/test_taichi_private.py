"""The switch of Taichi's private internals (pse_taichi/core/taichi_private.py): a process
run with ``PSE_TAICHI_PRIVATE=0`` uses Taichi's public API only and gives the numbers of
one that uses the internals, bit for bit."""
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

# In a fresh process: C and J to 200 s, every output and diagnostic saved to argv[1]; on
# stdout, what the process did with Taichi's internals.
_RUN = textwrap.dedent("""
    import gc, json, sys, textwrap
    import numpy as np
    from pse_taichi import Scenario, simulate
    from pse_taichi.core import taichi_private
    from pse_taichi.core.launch import BoundKernel
    from taichi.lang import _wrap_inspect, kernel_impl
    from taichi.lang.ast import ast_transformer_utils as utils

    out = {}
    for case in ("C", "J"):
        res = simulate(Scenario.load(case), t_end=200.0)
        out[case + "/time"] = res.time
        for n in res.names:
            out[case + "/" + n] = res.series[n]
        for n, v in res.diagnostics.items():
            out[case + "/diag:" + n] = v
    np.savez(sys.argv[1], **out)
    launches = [o for o in gc.get_objects() if isinstance(o, BoundKernel)]
    print(json.dumps({
        "enabled": taichi_private.ENABLED,
        "launches": len(launches),
        "bound": sum(k.bound for k in launches),
        "wrapper": utils.TextWrapper is textwrap.TextWrapper,
        "getsourcelines": kernel_impl.getsourcelines is _wrap_inspect.getsourcelines,
        "get_pos_info": not hasattr(utils.ASTTransformerContext.get_pos_info, "messages"),
    }))
""")


def _run(tmp_path, switch: str):
    path = tmp_path / f"private-{switch}.npz"
    env = dict(os.environ, PSE_TAICHI_PRIVATE=switch, TI_SKIP_VERSION_CHECK="ON")
    proc = subprocess.run([sys.executable, "-c", _RUN, str(path)], env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    facts = json.loads(proc.stdout.strip().splitlines()[-1])
    with np.load(path) as data:
        return facts, {k: data[k] for k in data.files}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("private")
    return _run(tmp, "1"), _run(tmp, "0")


def test_off_the_process_touches_no_private_taichi_name(runs):
    (on, _), (off, _) = runs
    assert off["enabled"] is False and off["launches"] > 0
    assert off["bound"] == 0                  # every launch a plain kernel(*args) call
    assert off["wrapper"] and off["getsourcelines"] and off["get_pos_info"]   # Taichi's own
    # and on, the same facts read the other way (so the checks above can fail)
    assert on["enabled"] is True and on["bound"] > 0
    assert not (on["wrapper"] or on["getsourcelines"] or on["get_pos_info"])


def test_off_gives_the_numbers_of_on_bit_for_bit(runs):
    (_, on), (_, off) = runs
    assert sorted(on) == sorted(off)
    assert {k for k in on if ".alpha[" in k and k.startswith("C/")} and {k for k in on if k.startswith("J/")}
    assert on["C/time"][-1] == on["J/time"][-1] == 200.0
    for k in on:
        assert on[k].tobytes() == off[k].tobytes(), k
