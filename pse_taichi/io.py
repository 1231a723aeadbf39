"""Result files: CSV time series (FMI cross-check layout) and NPZ (series + state snapshots).

CSV: first column ``time``, then the output names of SPEC section 5, one row per output
time, header quoted.  NPZ: the same series under their names, ``diag.<name>`` for
diagnostics (energy, angular momentum, climber work), the snapshots in the flattened
layout ``snap_time (S)``, ``snap_offsets (S+1)``, ``node_tether``, ``node_r (N,3)``,
``node_v (N,3)``, ``node_p``, ``node_pdot``, ``node_mass``, the scalars ``rhoA``, ``EA``,
``mu``, and ``scenario_toml`` (the scenario that produced it).
"""
from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .core.constants import MU_EARTH

if TYPE_CHECKING:
    from .simulation import Result


def write_csv(result: Result, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.writer(f, quoting=csv.QUOTE_NONNUMERIC)
        w.writerow(["time", *result.names])
        cols = [result.time] + [result.series[n] for n in result.names]
        for row in zip(*cols):
            w.writerow([float(x) for x in row])
    return path


def read_csv(path: str | Path) -> tuple[list[str], np.ndarray]:
    """Names (without ``time``) and the (rows, 1 + names) array of a CSV written by write_csv."""
    with Path(path).open() as f:
        r = csv.reader(f)
        header = next(r)
        data = np.array([[float(x) for x in row] for row in r])
    return header[1:], data


def write_npz(result: Result, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    d = result.scenario.data["tether"]
    arrays = {"time": result.time, **result.series}
    arrays.update({f"diag.{k}": v for k, v in result.diagnostics.items()})
    arrays.update(result.snapshots)
    arrays["rhoA"] = np.float64(d["density"] * d["area"])
    arrays["EA"] = np.float64(d["youngs_modulus"] * d["area"])
    arrays["mu"] = np.float64(result.stats.get("mu", MU_EARTH))
    arrays["scenario_toml"] = np.array(result.scenario.to_toml())
    arrays["events_json"] = np.array(json.dumps([{"time": e.time, "kind": e.kind, **e.detail}
                                                 for e in result.events]))
    arrays["status"] = np.array(result.status)
    arrays["message"] = np.array(result.message)
    np.savez_compressed(path, **arrays)
    return path


def write_result(result: Result, path: str | Path) -> Path:
    """Write by suffix: .csv or .npz."""
    suffix = Path(path).suffix.lower()
    if suffix == ".csv":
        return write_csv(result, path)
    if suffix == ".npz":
        return write_npz(result, path)
    raise ValueError(f"output file must end in .csv or .npz: {path}")


def write_rows(rows: list[dict], path: str | Path) -> Path:
    """A table (one dict per row, the first row's keys as columns) as CSV, strings quoted."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else [], quoting=csv.QUOTE_NONNUMERIC)
        w.writeheader()
        w.writerows(rows)
    return path


def snapshot_nodes(npz, k: int) -> dict[str, np.ndarray]:
    """Node arrays of snapshot k from a loaded NPZ (or a Result's snapshots dict)."""
    o = npz["snap_offsets"]
    sl = slice(int(o[k]), int(o[k + 1]))
    return {name: npz[name][sl] for name in ("node_tether", "node_r", "node_v", "node_p", "node_pdot", "node_mass")}
