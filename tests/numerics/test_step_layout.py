import ast
import inspect

from pse_taichi.core import step_kernel


def test_the_step_kernel_reads_each_offset_into_the_local_of_its_name():
    """Every ``x = ix[ti.static(IX['y'])]`` in the step kernel names one section twice:
    the local and the entry of ix it is read from must be the same name of the layout."""
    reads = []
    for node in ast.walk(ast.parse(inspect.getsource(step_kernel))):
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Subscript):
            key = node.value.slice
            if (isinstance(key, ast.Call) and isinstance(key.args[0], ast.Subscript)
                    and getattr(key.args[0].value, "id", None) == "IX"):
                reads.append((node.targets[0].id.rstrip("_"), key.args[0].slice.value))
    assert len(reads) > 60
    assert all(local == name for local, name in reads), [r for r in reads if r[0] != r[1]]
    assert {name for _l, name in reads} <= set(step_kernel.IX)
