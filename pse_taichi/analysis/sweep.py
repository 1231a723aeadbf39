"""Parameter sweeps: ``pse sweep SCENARIO``, one tidy table of many runs.

A sweep varies scenario keys (any ``--set`` key: ``section.key``, ``climber.N.key``):

- a grid: ``--grid KEY=v1,v2,...`` (TOML literals) or ``--grid KEY=lo:hi:n`` (n values
  evenly spaced from lo to hi); several ``--grid`` options are crossed;
- samples: ``--sample KEY=lo:hi`` with ``--samples N --sampler lhs|sobol --seed S``
  (``scipy.stats.qmc``; the keys of all ``--sample`` options share one design of N
  points); crossed with the grid;
- nudged members: ``--members M --eps EPS`` crosses every point with M runs, member 0 as
  given and member k with the first climber's node moved by EPS m in a seeded random
  direction (:func:`pse_taichi.analysis.ensemble.nudges`, the ensemble's nudges).

``KEY1+KEY2=...`` gives the same value to several keys (one column named ``KEY1+KEY2``),
e.g. ``tether.spacing_top+tether.spacing_bottom`` for the spacing D of both ends.  A key
whose value in the scenario is an integer gets sampled values rounded.

The nudged members of one point run as batches, one worker task stepping several of them
together (:mod:`pse_taichi.analysis.batching`; ``--batch N``), each row that of the run's
own task (``wall_s`` its share of the batch's).

Every run is keyed by a hash of its full scenario (:meth:`Scenario.to_toml`) and nudge
(:func:`run_key`).  The table (``--out FILE.csv``, one row per run) gets each row as it
finishes (appended and flushed) and is rewritten in sweep order, atomically, at the end
or on Ctrl-C; ``--resume`` keeps the rows already there and runs only the keys missing
(or whose row has status ``error``).  Columns: the swept keys, ``member``, the nudge
(m), ``status`` (``completed``, ``contact``: stopped at the first contact, ``failed``:
the simulation stopped, ``invalid``: the combination of values is not a valid scenario,
not run, ``error``: the task raised or its worker died too often), ``message``, then the
metrics of :func:`run_metrics`, ``wall_s``, ``worker``, ``npz``.

Bad specifications (unknown keys, a value not valid for its key on the scenario as
given, ``lo >= hi``, two points giving the same scenario, a nudge outside 0 < EPS <= 1 m,
more than :data:`MAX_RUNS` runs unless the limit is lifted) raise :class:`SweepError`
before anything runs.
"""
from __future__ import annotations

import itertools
import math
import time
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pse_taichi.analysis.ensemble import eps_problem
from pse_taichi.analysis.runner import run_key
from pse_taichi.io import ResultTable, TableError, read_result_table, write_npz
from pse_taichi.scenario import Scenario, ScenarioError, _split_assignment

SAMPLERS = ("lhs", "sobol")
ERROR = "error"          # the task did not produce a result: rerun by --resume
INVALID = "invalid"      # the values do not make a scenario: not run
BASE_COLUMNS = ["member", "nudge_x_m", "nudge_y_m", "nudge_z_m", "status", "message", "simulated_s", "steps",
                "arrival_s", "contact_time_s", "min_separation_km", "peak_alpha_deg", "final_alpha_deg",
                "residual_alpha_deg"]
LINE_METRICS = ("peak_alpha_deg", "final_alpha_deg", "residual_alpha_deg")
TAIL_COLUMNS = ["energy_imbalance", "wall_s", "worker", "npz"]
MAX_RUNS = 100_000       # a larger sweep is a typo more often than a plan: refused unless asked for


class SweepError(ScenarioError):
    """A sweep specification that cannot be run (reported before any run starts)."""


# ----- the specification -------------------------------------------------------
@dataclass
class Axis:
    """One column of the sweep: the keys it sets (one value to all) and its values."""
    keys: tuple[str, ...]
    values: list

    @property
    def column(self) -> str:
        return "+".join(self.keys)


@dataclass
class Run:
    """One point of the sweep: its key, column values, member and nudge (m), and the
    scenario's TOML text (None where the values are ``invalid``: then ``message``)."""
    key: str
    params: dict
    member: int
    nudge: tuple[float, float, float]
    toml: str | None
    message: str = ""


@dataclass
class Sweep:
    base: Scenario
    grid: list[Axis] = field(default_factory=list)
    sample: list[Axis] = field(default_factory=list)   # values: (lo, hi)
    samples: int = 0
    sampler: str = "lhs"
    seed: int = 0
    members: int = 1
    eps: float = 1e-6

    @property
    def columns(self) -> list[str]:
        return [a.column for a in self.grid + self.sample]


def _current(sc: Scenario, key: str):
    """The scenario's value of a dotted key (:meth:`Scenario.get`: an unknown key raises
    its ScenarioError)."""
    return sc.get(key)


def _int_key(base: Scenario, key: str) -> bool:
    v = _current(base, key)
    return isinstance(v, int) and not isinstance(v, bool)


def _axis_keys(base: Scenario, text: str, flag: str) -> tuple[tuple[str, ...], str]:
    if "=" not in text:
        raise SweepError(f"{flag} {text!r}: expected KEY=VALUES")
    lhs, rhs = text.split("=", 1)
    keys = tuple(k.strip() for k in lhs.split("+"))
    if not all(keys) or len(set(keys)) != len(keys):
        raise SweepError(f"{flag} {text!r}: expected KEY or KEY1+KEY2 before '='")
    for k in keys:
        try:
            _current(base, k)
        except ScenarioError as exc:
            raise SweepError(f"{flag} {lhs}: {exc}") from None
    return keys, rhs.strip()


def _check_value(base: Scenario, keys, value, flag: str) -> None:
    try:
        base.with_overrides({k: value for k in keys})
    except ScenarioError as exc:
        raise SweepError(f"{flag} {'+'.join(keys)}: value {value!r}: {exc}") from None


def _too_many(count: int, max_runs: int | None, what: str) -> None:
    if max_runs is not None and count > max_runs:
        raise SweepError(f"{what}: {count} runs, more than the limit of {max_runs} (--allow-large runs it anyway)")


def parse_grid(base: Scenario, text: str, max_runs: int | None = MAX_RUNS) -> Axis:
    """``KEY[+KEY]=v1,v2,...`` or ``KEY[+KEY]=lo:hi:n`` (n at most ``max_runs``; None: no limit)."""
    keys, rhs = _axis_keys(base, text, "--grid")
    parts = rhs.split(":")
    if ":" in rhs and "," not in rhs and not rhs.startswith(("'", '"')):
        # a range (a colon in a quoted string value is that string)
        try:
            if len(parts) != 3:
                raise ValueError
            lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
        except ValueError:
            raise SweepError(f"--grid {text!r}: expected KEY=lo:hi:n (two numbers and a count) "
                             "or KEY=v1,v2,...") from None
        if n < 1 or not (math.isfinite(lo) and math.isfinite(hi)):
            raise SweepError(f"--grid {text!r}: expected finite lo, hi and n >= 1")
        _too_many(n, max_runs, f"--grid {text}")
        values = np.linspace(lo, hi, n).tolist()
        if _int_key(base, keys[0]):
            values = sorted({int(round(v)) for v in values})
    else:
        values = [_split_assignment(f"v={v}")[1] for v in rhs.split(",") if v.strip()]
    if not values:
        raise SweepError(f"--grid {text!r}: no values")
    if len({repr(v) for v in values}) != len(values):
        raise SweepError(f"--grid {text!r}: a value is repeated")
    for v in values:
        _check_value(base, keys, v, "--grid")
    return Axis(keys, values)


def parse_sample(base: Scenario, text: str) -> Axis:
    """``KEY[+KEY]=lo:hi``."""
    keys, rhs = _axis_keys(base, text, "--sample")
    try:
        lo, hi = (float(x) for x in rhs.split(":"))
    except ValueError:
        raise SweepError(f"--sample {text!r}: expected KEY=lo:hi (numbers)") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise SweepError(f"--sample {text!r}: expected finite lo < hi")
    for v in (lo, hi):
        _check_value(base, keys, int(round(v)) if _int_key(base, keys[0]) else v, "--sample")
    return Axis(keys, [lo, hi])


def build_sweep(source: str, grid=(), sample=(), samples: int = 0, sampler: str = "lhs", seed: int = 0,
                members: int = 1, eps: float = 1e-6, overrides=None, max_runs: int | None = MAX_RUNS) -> Sweep:
    """The sweep of the module doc over the scenario ``source`` (preset or TOML file)
    with ``overrides`` (``--set`` strings or a dict); ``grid`` and ``sample`` are the
    option texts; a sweep of more than ``max_runs`` runs (None: no limit) is refused.
    Raises :class:`SweepError` (or ScenarioError) for bad input."""
    base = Scenario.load(source).with_overrides(overrides)
    # the sizes first: a huge sample or member count is refused before any value is drawn
    _too_many(samples, max_runs, f"--samples {samples}")
    _too_many(members, max_runs, f"--members {members}")
    sw = Sweep(base, [parse_grid(base, g, max_runs) for g in grid], [parse_sample(base, s) for s in sample],
               samples, sampler, seed, members, eps)
    size = math.prod(len(a.values) for a in sw.grid) * max(samples, 1) * members
    _too_many(size, max_runs, "the sweep (grid x samples x members)")
    keys = [k for a in sw.grid + sw.sample for k in a.keys]
    if len(set(keys)) != len(keys):
        raise SweepError(f"a key is swept twice: {', '.join(sorted(k for k in set(keys) if keys.count(k) > 1))}")
    if sampler not in SAMPLERS:
        raise SweepError(f"--sampler {sampler!r}: one of {', '.join(SAMPLERS)}")
    if sw.sample and samples < 1:
        raise SweepError("--sample needs --samples N (N >= 1)")
    if samples and not sw.sample:
        raise SweepError("--samples without a --sample KEY=lo:hi")
    if members < 1:
        raise SweepError(f"--members must be >= 1, got {members}")
    if members > 1:
        if problem := eps_problem(eps):
            raise SweepError(f"--eps {problem}")
        if not base.climbers():
            raise SweepError(f"{source}: nudged members move the first climber, and there is none")
    return sw


def _sample_points(sw: Sweep) -> list[list]:
    if not sw.sample:
        return [[]]
    from scipy.stats import qmc

    d = len(sw.sample)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)   # Sobol's "not a power of 2": the user's choice
        eng = qmc.LatinHypercube(d, seed=sw.seed) if sw.sampler == "lhs" else qmc.Sobol(d, seed=sw.seed)
        u = eng.random(sw.samples)
    pts = qmc.scale(u, [a.values[0] for a in sw.sample], [a.values[1] for a in sw.sample])
    ints = [_int_key(sw.base, a.keys[0]) for a in sw.sample]
    return [[int(round(v)) if i else float(v) for i, v in zip(ints, row)] for row in pts]


def expand(sw: Sweep) -> list[Run]:
    """The runs of the sweep, in order: grid (last axis fastest) x samples x members.
    Raises :class:`SweepError` if two of them are the same run."""
    from pse_taichi.analysis.ensemble import nudges

    disp = nudges(sw.members, sw.eps, sw.seed) if sw.members > 1 else np.zeros((1, 3))
    points = _sample_points(sw)
    runs, seen = [], {}
    for gvals in itertools.product(*[a.values for a in sw.grid]):
        for svals in points:
            params = dict(zip(sw.columns, [*gvals, *svals]))
            over = {k: v for a, v in zip(sw.grid + sw.sample, [*gvals, *svals]) for k in a.keys}
            try:
                toml, msg = sw.base.with_overrides(over).to_toml(), ""
            except ScenarioError as exc:
                toml, msg = None, str(exc)
            for m in range(sw.members):
                nudge = tuple(float(x) for x in disp[m])
                key = run_key(toml if toml is not None else sw.base.to_toml() + repr(sorted(over.items())), nudge)
                if key in seen:
                    raise SweepError(f"runs {seen[key] + 1} and {len(runs) + 1} are the same scenario "
                                     f"({params} and {runs[seen[key]].params})")
                seen[key] = len(runs)
                runs.append(Run(key, params, m, nudge, toml, msg))
    return runs


# ----- one run (on a worker) -----------------------------------------------------
def line_names(sc: Scenario) -> list[str]:
    """The libration lines of a scenario, as the simulator names them (SPEC 5): line i of
    tether j joins its (i-1)-th and i-th mass points, climbers between the end masses."""
    per = [0] * sc.tether.count
    for c in sc.climbers():
        per[c.tether] += 1
    return [f"tether[{j + 1}].alpha[{i + 1}]" for j, n in enumerate(per) for i in range(n + 1)]


def run_metrics(result) -> dict:
    """The table's numbers of one Result: status, message, simulated time (s), steps, the
    arrival of the last climber (s, :func:`pse_taichi.analysis.metrics.arrival_time`; NaN
    without climbers), the first contact (s, NaN if none), the minimum separation (km),
    per libration line and their max over lines: peak and final |alpha| and the residual
    libration of the line at the arrival (deg, :func:`pse_taichi.analysis.metrics.residual_or_nan`
    of the climbers' lines: NaN where the run ends before it), and the energy balance
    (share of the energy change)."""
    from pse_taichi.analysis.metrics import arrival_time, climber_line_names, min_separation, residual_or_nan

    sc = result.scenario
    t_arrival = arrival_time(sc) if sc.climbers() else math.nan
    residual = residual_or_nan(result, t_arrival, names=climber_line_names(result))
    ev = result.first_contact()
    row = {"status": result.status, "message": result.message, "simulated_s": result.stats["simulated_time"],
           "steps": result.stats["steps"], "arrival_s": t_arrival,
           "contact_time_s": ev.time if ev is not None else math.nan,
           "min_separation_km": min_separation(result) / 1e3}
    per = {}
    for n, res in residual.items():
        a = result[n]
        per[n] = (math.degrees(float(np.max(np.abs(a)))), math.degrees(abs(float(a[-1]))), math.degrees(res))
    for i, m in enumerate(LINE_METRICS):
        vals = [v[i] for v in per.values()]
        row[m] = max(vals) if vals and not all(math.isnan(v) for v in vals) else math.nan
    for n, vals in per.items():
        row.update({f"{n}.{m}": v for m, v in zip(LINE_METRICS, vals)})
    row["energy_imbalance"] = result.stats.get("energy_imbalance", math.nan)
    return row


def _scenario(toml: str) -> Scenario:
    from pse_taichi.scenario import tomllib

    return Scenario(tomllib.loads(toml), "sweep")


def _nudger(nudge):
    """The prepare of a run nudged by ``nudge`` (m); None for the plain run."""
    return (lambda sim: sim.nudge_climber(0, nudge)) if any(x != 0.0 for x in nudge) else None


@contextmanager
def _caught():
    """Record the RuntimeWarnings of a run (the energy balance's) for its message."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        yield caught


def task_row(result, caught: list[str], npz: str | None) -> dict:
    """The table's numbers of one run (:func:`run_metrics`), the ``caught`` warnings' texts
    in its message; its NPZ file written atomically to ``npz`` if given."""
    row = run_metrics(result)
    if caught:
        row["message"] += "; warning: " + "; ".join(caught)
    if npz:
        write_npz(result, npz)          # atomically: a staged file renamed into place
    return row


def _error_row(exc: BaseException) -> dict:
    return {"status": ERROR, "message": f"{type(exc).__name__}: {exc}"}


def run_task(toml: str, nudge=(0.0, 0.0, 0.0), npz: str | None = None) -> dict:
    """One run on a worker: the scenario ``toml`` with the first climber nudged by
    ``nudge`` (m), through :func:`pse_taichi.simulation.simulate`; the NPZ file written
    atomically to ``npz`` if given.  Returns :func:`task_row` with ``wall_s``,
    ``worker`` and ``npz``; an exception of the run is a row of status ``error``."""
    from pse_taichi.analysis.runner import worker_name
    from pse_taichi.simulation import simulate

    t0 = time.perf_counter()
    try:
        sc = _scenario(toml)
        with _caught() as caught:
            result = simulate(sc, prepare=_nudger(nudge))
        row = task_row(result, [str(w.message) for w in caught], npz)
    except Exception as exc:   # a row, not the end of the sweep
        row = _error_row(exc)
    row.update(wall_s=time.perf_counter() - t0, worker=worker_name(), npz=npz or "")
    return row


def run_batch_task(toml: str, nudges, npzs, solver: str = "superlu") -> list[dict]:
    """The members of one sweep point (the scenario ``toml``, first climber nudged by each
    of ``nudges``, m) as one batch on a worker (:func:`pse_taichi.analysis.batch.run_batch`;
    members that cannot batch run one after another): :func:`run_task`'s row of each, in
    order, ``wall_s`` the member's share of the batch's wall time.  A member's energy
    balance warning is in its own message, any other warning of the batch in every
    member's; the batch raising, each member runs as its own task.  ``solver``: the
    batch's (:func:`~pse_taichi.analysis.batch.run_batch`)."""
    from pse_taichi.analysis.batch import run_batch
    from pse_taichi.analysis.runner import worker_name
    from pse_taichi.simulation import energy_warning

    t0 = time.perf_counter()
    try:
        with _caught() as caught:
            results, _info = run_batch(_scenario(toml), [_nudger(n) for n in nudges], solver=solver)
    except Exception:     # the member that raised gets its own error row, the others their rows
        return [run_task(toml, n, p) for n, p in zip(nudges, npzs)]
    # a member's own energy balance warns for it alone (run_batch warns member by member);
    # any other warning of the batch is every member's
    own = [energy_warning(r) for r in results]
    shared = [str(w.message) for w in caught if str(w.message) not in own]
    rows = []
    for r, npz, text in zip(results, npzs, own):
        try:
            rows.append(task_row(r, shared + ([text] if text is not None else []), npz))
        except Exception as exc:
            rows.append(_error_row(exc))
    wall = (time.perf_counter() - t0) / len(rows)
    for row, npz in zip(rows, npzs):
        row.update(wall_s=wall, worker=worker_name(), npz=npz or "")
    return rows


# ----- the table -------------------------------------------------------------------
def table_columns(sw: Sweep, runs: list[Run]) -> list[str]:
    """The table's columns: key, the swept columns, the run's numbers, then per libration
    line of any run its peak, final and residual |alpha|."""
    from pse_taichi.scenario import tomllib

    keys = [k for a in sw.grid + sw.sample for k in a.keys]
    structural = any(k == "tether.count" or (k.startswith("climber.") and k.endswith(".tether")) for k in keys)
    scenarios = [Scenario(tomllib.loads(r.toml)) for r in runs if r.toml is not None] if structural else [sw.base]
    lines = list(dict.fromkeys(n for sc in scenarios for n in line_names(sc)))
    return (["key", *sw.columns, *BASE_COLUMNS] + [f"{n}.{m}" for n in lines for m in LINE_METRICS]
            + TAIL_COLUMNS)


def _done(row: dict) -> bool:
    return bool(row.get("status")) and row["status"] != ERROR


def read_table(path, columns: list[str] | None = None) -> dict[str, dict]:
    """key -> row of a sweep table (strings as read; rows cut short by a killed writer
    and rows of status ``error`` left out).  The table needs a ``key`` column; given
    ``columns``, exactly those.  Raises :class:`SweepError` for a file that is not one."""
    try:
        return read_result_table(path, columns or [], "key", what="sweep table",
                                 required=None if columns else ("key",), done=_done)
    except TableError as exc:
        raise SweepError(f"--resume: {exc}") from None


class Table(ResultTable):
    """The sweep's CSV (:class:`pse_taichi.io.ResultTable`): rows appended and flushed as
    runs finish, the whole rewritten in sweep order atomically by :meth:`finish` (also
    after an interrupt); resumed, it keeps the finished rows of this sweep's runs."""

    def __init__(self, path, columns: list[str], runs: list[Run], resume: bool):
        order = {r.key: i for i, r in enumerate(runs)}
        try:
            super().__init__(path, columns, "key", resume=resume, what="sweep table", required=("key",),
                             done=lambda row: _done(row) and row["key"] in order, order=order.__getitem__)
        except TableError as exc:
            raise SweepError(f"--resume: {exc}") from None


# ----- running ---------------------------------------------------------------------
def run_sweep(runs: list[Run], runner, table: Table | None = None, npz_dir=None, on_row=None,
              on_progress=None, batch: int | None = None, batch_solver: str = "superlu") -> dict[str, dict]:
    """Run ``runs`` (skipping keys already in ``table``) on ``runner``
    (:class:`pse_taichi.analysis.runner.Runner`); each row goes to ``table`` and
    ``on_row(row)`` as it finishes (a batch's rows together).  The nudged members of one
    point (one scenario) are sent as batches of ``batch`` members
    (:mod:`pse_taichi.analysis.batching`; None: chosen for the runner's workers; 1: one
    task per run; ``batch_solver`` their linear solver, :func:`pse_taichi.analysis.batch.run_batch`);
    ``on_progress(done, running, failed, total)`` counts runs done and
    failed of the runs to do, and the tasks running.  Returns key -> row of every run
    done, in any order."""
    from pse_taichi.analysis.batching import batch_key, check_batch, plan, slots

    check_batch(batch)
    rows = dict(table.rows) if table is not None else {}

    def land(row):
        rows[row["key"]] = row
        if table is not None:
            table.add(row)
        if on_row is not None:
            on_row(row)

    groups: dict[str, list[Run]] = {}
    for r in runs:
        if r.key in rows:
            continue
        if r.toml is None:
            land(_row(r, {"status": INVALID, "message": r.message}))
            continue
        groups.setdefault(r.toml, []).append(r)

    def npz(r):
        return str(Path(npz_dir).resolve() / f"{r.key}.npz") if npz_dir else None

    work = {}
    for b in plan(list(groups.values()), slots(runner), batch):
        if len(b) == 1:
            work[b[0].key] = (b, (run_task, (b[0].toml, b[0].nudge, npz(b[0]))))
        else:
            work[batch_key([r.key for r in b], batch_solver)] = (
                b, (run_batch_task, (b[0].toml, [r.nudge for r in b], [npz(r) for r in b], batch_solver)))
    total = sum(len(b) for b, _task in work.values())
    counts = {"done": 0, "failed": 0}

    def progress(_tasks_done, running, _tasks_failed, _tasks):
        if on_progress is not None:
            on_progress(counts["done"], running, counts["failed"], total)

    for key, value, error in runner.as_completed(_call, {k: task for k, (_b, task) in work.items()},
                                                 on_progress=progress):
        b = work[key][0]
        if error is not None:
            values = [_error_row(error)] * len(b)
        else:
            values = [value] if len(b) == 1 else value
        for r, v in zip(b, values):
            counts["done"] += 1
            counts["failed"] += error is not None
            land(_row(r, v))
    return rows


def _call(fn, args):
    """``fn(*args)``: one task of :func:`run_sweep` (a run or a batch of them)."""
    return fn(*args)


def _row(run: Run, metrics: dict) -> dict:
    return {"key": run.key, **run.params, "member": run.member, "nudge_x_m": run.nudge[0],
            "nudge_y_m": run.nudge[1], "nudge_z_m": run.nudge[2], **metrics}


# ----- summary plots ------------------------------------------------------------------
METRICS_PLOTTED = (("peak_alpha_deg", "peak |alpha|, deg"), ("residual_alpha_deg", "residual libration, deg"),
                   ("contact_time_s", "first contact, s"), ("min_separation_km", "min separation, km"))


def _num(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def plot_sweep(rows: list[dict], columns: list[str], out_dir) -> list[Path]:
    """PNG figures of a sweep table's rows: for each swept numeric column, the metrics
    against it (one point per run); over the first two, the contact map (share of the
    runs at a point that touch, and their mean first contact time)."""
    from pse_taichi.plotting import new_figure, save_figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    numeric = [c for c in columns if rows and all(math.isfinite(_num(r.get(c))) for r in rows)]
    for c in numeric:
        fig, axes = new_figure(len(METRICS_PLOTTED), 1, width=7.0, axes_h=2.2)
        x = np.array([_num(r[c]) for r in rows])
        for ax, (m, label) in zip(axes[:, 0], METRICS_PLOTTED):
            y = np.array([_num(r.get(m)) for r in rows])
            ax.plot(x, y, "o", ms=4, alpha=0.7)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        axes[-1, 0].set_xlabel(c)
        fig.suptitle(f"{len(rows)} runs")
        files.append(save_figure(fig, out / f"sweep_vs_{_safe(c)}.png"))
    if len(numeric) >= 2:
        cx, cy = numeric[:2]
        pts: dict[tuple, list] = {}
        for r in rows:
            pts.setdefault((_num(r[cx]), _num(r[cy])), []).append(_num(r.get("contact_time_s")))
        xy = np.array(list(pts))
        share = np.array([np.mean(np.isfinite(v)) for v in pts.values()])
        mean = np.array([np.nanmean(v) if np.any(np.isfinite(v)) else np.nan for v in pts.values()])
        fig, axes = new_figure(1, 2, width=11.0, axes_h=4.0, sharex=False)
        for ax, val, label, cmap, lim in ((axes[0, 0], share, "share of runs that touch", "viridis", (0.0, 1.0)),
                                          (axes[0, 1], mean, "mean first contact, s", "plasma", (None, None))):
            ok = np.isfinite(val)
            if np.any(~ok):
                ax.scatter(xy[~ok, 0], xy[~ok, 1], marker="s", s=60, c="lightgrey", label="no contact")
                ax.legend(loc="best", fontsize=8)
            sc = ax.scatter(xy[ok, 0], xy[ok, 1], c=val[ok], marker="s", s=60, cmap=cmap, vmin=lim[0], vmax=lim[1])
            fig.colorbar(sc, ax=ax, label=label)
            ax.set_xlabel(cx)
            ax.set_ylabel(cy)
        fig.suptitle(f"contact map, {len(rows)} runs")
        files.append(save_figure(fig, out / "contact_map.png"))
    return files


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in name)


# ----- command line -------------------------------------------------------------------
