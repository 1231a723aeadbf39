"""Result files: CSV time series (FMI cross-check layout) and NPZ (series + state snapshots),
written so that a reader never sees a torn file or a pair from two runs.

CSV: first column ``time``, then the output names of SPEC section 5, one row per output
time, header quoted.  NPZ: the same series under their names, ``diag.<name>`` for
diagnostics (energy, angular momentum, climber work), the snapshots in the flattened
layout ``snap_time (S)``, ``snap_offsets (S+1)``, ``node_tether``, ``node_r (N,3)``,
``node_v (N,3)``, ``node_p``, ``node_pdot``, ``node_mass``, the scalars ``rhoA``, ``EA``,
``mu``, ``scenario_toml`` (the scenario that produced it), ``events_json``, ``status``,
``message`` and ``run_id``.  Result tables (:class:`ResultTable`): the CSV tables of many
runs (``pse sweep``, ``pse design``), a row appended as each run finishes, resumable after
a kill and rewritten atomically in order at the end.

Safety (see the README, *Outputs and files*):

- every file is written to a hidden temporary file in its own folder
  (``.NAME.PID.XXXX.tmp``; a writer killed mid-write leaves it, the next
  :class:`ResultWriter` of that file removes it), flushed to disk (fsync) and renamed over the target
  (``os.replace``, atomic on POSIX): a reader sees the old file or the new one;
- a run's files are a set (:class:`ResultWriter`): all of them are staged completely
  before the first rename, the renames follow each other with SIGINT/SIGTERM held back,
  and every file carries the run's ``run_id`` (NPZ key; for a CSV, its sidecar);
- a CSV's run status lives in the sidecar ``FILE.csv.json`` (``run_id``, ``status``,
  ``message``, ``rows``, ``t_last`` and the SHA-256 of every file of the set), so that the
  CSV itself stays plain numbers that fmpy, NumPy and pandas read unchanged;
  :func:`read_status` reads it and checks the CSV against its hash;
- ``status`` is ``completed``, ``contact`` (stopped at the first contact), ``failed``
  (Newton gave up; the rows up to the last good state), ``interrupted`` (SIGINT/SIGTERM;
  the rows simulated) or ``running`` (a snapshot streamed while the run goes on: a file
  left so was written by a run killed without warning, e.g. SIGKILL).
"""
from __future__ import annotations

import contextlib
import csv
import hashlib
import io as _io
import json
import os
import signal
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .core.constants import MU_EARTH

if TYPE_CHECKING:
    from .simulation import Result

RESULT_SUFFIXES = (".csv", ".npz")
SIDECAR_FORMAT = "pse-taichi run status 1"


class OutputPathError(ValueError):
    """An output path cannot be written (no folder, not a folder, not writable, wrong suffix)."""


# ----------------------------------------------------------------- atomic files
@contextlib.contextmanager
def deferred_signals(signums=(signal.SIGINT, signal.SIGTERM)):
    """Hold SIGINT/SIGTERM back inside the block and deliver them once it is done.

    Only the main thread can install handlers; elsewhere the block runs unprotected.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    old = {}
    for s in signums:
        h = signal.getsignal(s)
        if h is None:          # installed outside Python: leave it alone
            continue
        old[s] = h
        signal.signal(s, lambda signum, _frame: pending.append(signum))
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if pending:
            signal.raise_signal(pending[0])


SIGNALS = (signal.SIGINT, signal.SIGTERM)
held: list[int] = []   # signals that arrived after an interrupting() handler broke a run off


class ArrivalOrder:
    """The order in which SIGINT and SIGTERM arrived, which CPython does not keep: two
    signals that come while the main thread is inside one long C call (a kernel, a
    factorization) have their Python handlers run together, in the order of their
    numbers, so a SIGTERM followed 5 ms later by a Ctrl-C would be taken for a Ctrl-C.
    :meth:`start` has the C-level handler write each signal's number into a pipe as it
    arrives (``signal.set_wakeup_fd``); :meth:`first` reads it.  Main thread only."""

    def __init__(self):
        self._pipe: tuple[int, int] | None = None
        self._old_fd = -1

    def start(self) -> None:
        if self._pipe is not None:
            return
        r, w = os.pipe()
        for fd in (r, w):
            os.set_blocking(fd, False)
        self._old_fd = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
        self._pipe = (r, w)

    def first(self, default: int) -> int:
        """The first SIGINT/SIGTERM noted since the last call (``default`` if none), the
        pipe emptied."""
        if self._pipe is None:
            return default
        noted = b""
        with contextlib.suppress(OSError):      # BlockingIOError: nothing noted
            while chunk := os.read(self._pipe[0], 512):
                noted += chunk
        return next((s for s in noted if s in SIGNALS), default)

    def stop(self) -> None:
        if self._pipe is None:
            return
        signal.set_wakeup_fd(self._old_fd)
        for fd in self._pipe:
            os.close(fd)
        self._pipe = None


def interrupting(make_exception, order: ArrivalOrder | None = None):
    """A SIGINT/SIGTERM handler that breaks a run off once, so that its rows get written:
    it raises ``make_exception(signum)`` (KeyboardInterrupt, or a subclass for SIGTERM)
    after it has made every later SIGINT/SIGTERM only a note in :data:`held`; ``signum``
    is the signal that came first (``order``, an :class:`ArrivalOrder` started by the
    caller), whichever signal's handler CPython runs first.  A second Ctrl-C a few ms
    after the first then cannot break off the write of the rows simulated (the final
    write, or the assembly of the rows before it).  The handler replaces itself, not a
    signal mask: a process-directed signal goes to any thread that does not block it
    (Taichi's and tqdm's threads among them), and CPython runs the Python handler in the
    main thread whichever thread took it.  Restore the handlers when the files are
    written; the signals held asked for the end that is under way."""
    def handler(signum, _frame):
        for s in SIGNALS:
            signal.signal(s, _hold)
        raise make_exception(order.first(signum) if order is not None else signum)
    return handler


def _hold(signum, _frame):
    held.append(signum)


def _new_mode(target: Path) -> int:
    """The permission bits a new file gets (those of the file it replaces, else 0666 - umask)."""
    try:
        return target.stat().st_mode & 0o7777
    except OSError:
        mask = os.umask(0)
        os.umask(mask)
        return 0o666 & ~mask


def _stage(target: Path, write) -> Path:
    """``write(binary file)`` into a hidden temporary file next to ``target``, synced to disk;
    returns its path (the caller renames it into place or removes it)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.{os.getpid()}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fchmod(f.fileno(), _new_mode(target))
            os.fsync(f.fileno())
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return Path(tmp)


def remove_stale_temporaries(target: Path) -> int:
    """Remove the temporary files of ``target`` (``.NAME.PID.XXXX.tmp``) left by writers
    that were killed mid-write (their process is gone); returns how many."""
    removed = 0
    for f in Path(target).parent.glob(f".{Path(target).name}.*.tmp"):
        parts = f.name[len(Path(target).name) + 2:].split(".")
        if not parts[0].isdigit():
            continue
        try:
            os.kill(int(parts[0]), 0)
            continue                      # its writer is alive
        except ProcessLookupError:
            pass
        except OSError:                   # alive but not ours
            continue
        with contextlib.suppress(OSError):
            f.unlink()
            removed += 1
    return removed


def _sync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):  # not every file system lets a folder be synced
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _commit(staged: list[tuple[Path, Path]]) -> None:
    """Rename staged files into place, one after the other with SIGINT/SIGTERM held back."""
    try:
        with deferred_signals():
            for tmp, target in staged:
                os.replace(tmp, target)
            for folder in {t.parent for _tmp, t in staged}:
                _sync_dir(folder)
    finally:
        for tmp, _t in staged:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def atomic_write(path: str | Path, data: bytes | str) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename (folders are created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    raw = data.encode() if isinstance(data, str) else data
    _commit([(_stage(path, lambda f: f.write(raw)), path)])
    return path


# ----------------------------------------------------------------- checks before a run
def check_output_path(path: str | Path, suffixes=RESULT_SUFFIXES, folder: bool = False) -> Path:
    """Refuse, before anything is computed, an output path that cannot be written.

    A file path needs one of ``suffixes`` and must not be a folder; ``folder=True``: the
    path is a folder of outputs (``--plot DIR``) and must not be a file.  The folder (or
    the nearest folder above it that exists) is tried by creating and removing a file in
    it, which is what counts (permission bits do not tell for root or /proc).  Missing
    folders are created only when the write comes.  Raises :class:`OutputPathError`.
    """
    p = Path(path)
    if folder:
        if p.exists() and not p.is_dir():
            raise OutputPathError(f"{p}: exists and is not a folder")
        where = p
    else:
        if suffixes and p.suffix.lower() not in suffixes:
            raise OutputPathError(f"{p}: must end in {' or '.join(suffixes)}")
        if p.is_dir():
            raise OutputPathError(f"{p}: is a folder")
        if p.suffix.lower() == ".csv" and sidecar_path(p).is_dir():
            raise OutputPathError(f"{p}: its status file {sidecar_path(p)} is a folder")
        where = p.parent
    probe = where
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise OutputPathError(f"{p}: {probe} is not a folder")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".pse-write-check.", dir=probe)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise OutputPathError(f"{p}: cannot write in {probe} ({exc.strerror or exc})") from None
    return p


# ----------------------------------------------------------------- CSV
def _csv_bytes(result: Result) -> bytes:
    buf = _io.StringIO(newline="")
    w = csv.writer(buf, quoting=csv.QUOTE_NONNUMERIC)
    w.writerow(["time", *result.names])
    cols = [result.time] + [result.series[n] for n in result.names]
    w.writerows([float(x) for x in row] for row in zip(*cols))
    return buf.getvalue().encode()


def write_csv(result: Result, path: str | Path) -> Path:
    """The time series as CSV (atomically; no status sidecar: see :class:`ResultWriter`)."""
    return atomic_write(path, _csv_bytes(result))


def read_csv(path: str | Path) -> tuple[list[str], np.ndarray]:
    """Names (without ``time``) and the (rows, 1 + names) array of a CSV written by write_csv."""
    with Path(path).open() as f:
        r = csv.reader(f)
        header = next(r)
        data = np.array([[float(x) for x in row] for row in r])
    return header[1:], data


# ----------------------------------------------------------------- NPZ
def _npz_arrays(result: Result, run_id: str = "") -> dict:
    t = result.scenario.tether
    arrays = {"time": result.time, **result.series}
    arrays.update({f"diag.{k}": v for k, v in result.diagnostics.items()})
    arrays.update(result.snapshots)
    arrays["rhoA"] = np.float64(t.density * t.area)
    arrays["EA"] = np.float64(t.youngs_modulus * t.area)
    arrays["mu"] = np.float64(result.stats.get("mu", MU_EARTH))
    arrays["scenario_toml"] = np.array(result.scenario.to_toml())
    arrays["events_json"] = np.array(json.dumps([{"time": e.time, "kind": e.kind, **e.detail}
                                                 for e in result.events]))
    arrays["status"] = np.array(result.status)
    arrays["message"] = np.array(result.message)
    arrays["run_id"] = np.array(run_id)
    return arrays


def _npz_writer(result: Result, run_id: str, compress: bool):
    arrays = _npz_arrays(result, run_id)
    save = np.savez_compressed if compress else np.savez
    return lambda f: save(f, **arrays)


def write_npz(result: Result, path: str | Path, run_id: str = "") -> Path:
    """Series, diagnostics, snapshots and the run's status as NPZ (atomically)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _commit([(_stage(path, _npz_writer(result, run_id, True)), path)])
    return path


# ----------------------------------------------------------------- a run's set of files
def new_run_id() -> str:
    """A run id: UTC time and 8 random hex digits (sortable, unique enough)."""
    return time.strftime("%Y%m%dT%H%M%SZ", time.gmtime()) + "-" + uuid.uuid4().hex[:8]


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class ResultWriter:
    """The result files of one run (``.csv`` with its ``.csv.json`` sidecar, ``.npz``),
    written as one set, as often as it is called (the run streams snapshots through it).

    Each call stages every file completely (temporary files next to the targets), then
    renames them into place one after the other with SIGINT/SIGTERM held back, data files
    first and sidecars last.  All files of a call carry the same ``run_id`` and each
    sidecar the SHA-256 of every file of the set, so a set that a hard kill (SIGKILL,
    power loss) split between two renames is recognisable: :func:`read_status` reports
    ``verified = False`` for a CSV that is not the one its sidecar describes.

    Snapshots with status ``running`` are written uncompressed (cheaper, and replaced
    soon); the final files are compressed.

    Rows that are only the initial state at t = 0 (a run that fails or is interrupted
    before its first step, or a snapshot streamed before it) are not written where a file
    of the set exists already and nothing of this writer has been written yet: the
    earlier files are kept as they were (:attr:`kept` lists them), not replaced by a set
    with nothing of its own.
    """

    def __init__(self, paths, run_id: str | None = None):
        self.paths = [Path(p) for p in paths]
        for p in self.paths:
            if p.suffix.lower() not in RESULT_SUFFIXES:
                raise OutputPathError(f"{p}: output file must end in .csv or .npz")
        seen = set()
        for p in self.paths:
            if p.resolve() in seen:
                raise OutputPathError(f"{p}: named twice")
            seen.add(p.resolve())
        for p in self.paths:
            for t in (p, sidecar_path(p)):
                remove_stale_temporaries(t)
        self.run_id = run_id or new_run_id()
        self.writes = 0
        self.last_status: str | None = None
        self.kept: list[Path] = []   # earlier files left as they were (see the class docstring)

    def __call__(self, result: Result) -> list[Path]:
        """Write ``result`` to every path of the set; returns the paths written (none
        where the earlier files are kept)."""
        final = result.status != "running"
        if not self.writes and not (len(result.time) and float(np.max(result.time)) > 0.0):
            self.kept = [p for p in self.paths if p.exists()]
            if self.kept:
                return []
        with deferred_signals() if final else contextlib.nullcontext():
            self._write(result, compress=final)
            self.writes += 1      # counted before a signal held back meanwhile is delivered
            self.last_status = result.status
        return self.paths

    def _write(self, result: Result, compress: bool) -> None:
        staged: list[tuple[Path, Path]] = []
        try:
            for p in self.paths:
                p.parent.mkdir(parents=True, exist_ok=True)
                if p.suffix.lower() == ".csv":
                    data = _csv_bytes(result)
                    staged.append((_stage(p, lambda f, d=data: f.write(d)), p))
                else:
                    staged.append((_stage(p, _npz_writer(result, self.run_id, compress)), p))
            files = [{"name": t.name, "path": str(t.resolve()), "sha256": _sha256(tmp)} for tmp, t in staged]
            info = {"format": SIDECAR_FORMAT, "run_id": self.run_id, "status": result.status,
                    "message": result.message, "scenario": result.scenario.name,
                    "rows": int(len(result.time)),
                    "t_last": float(result.time[-1]) if len(result.time) else None,
                    "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                    "files": files}
            text = (json.dumps(info, indent=1) + "\n").encode()
            for p in self.paths:
                if p.suffix.lower() == ".csv":
                    side = sidecar_path(p)
                    staged.append((_stage(side, lambda f: f.write(text)), side))
        except BaseException:
            for tmp, _t in staged:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
            raise
        _commit(staged)


def sidecar_path(csv_path: str | Path) -> Path:
    """``FILE.csv.json``: the run status of ``FILE.csv``."""
    p = Path(csv_path)
    return p.with_name(p.name + ".json")


def read_status(path: str | Path) -> dict:
    """The run status of a result file: ``status``, ``message``, ``run_id`` and ``verified``.

    NPZ: its own keys (``verified`` True).  CSV: its sidecar; ``verified`` is True when
    the CSV is the file the sidecar describes (same SHA-256), False when not (the set was
    split by a hard kill between two renames, or the CSV was edited) and None without a
    sidecar (``status`` None then); ``set_verified``: every file of the run's set (the
    NPZ too) is the one the sidecar describes.
    """
    p = Path(path)
    if p.suffix.lower() == ".npz":
        with np.load(p) as z:
            get = (lambda k: str(z[k]) if k in z.files else None)
            return {"status": get("status"), "message": get("message"), "run_id": get("run_id"),
                    "rows": int(len(z["time"])), "verified": True}
    side = sidecar_path(p)
    if not side.is_file():
        return {"status": None, "message": None, "run_id": None, "rows": None, "verified": None}
    info = json.loads(side.read_text())
    sha = _sha256(p) if p.is_file() else None
    files = info.get("files", [])
    info["verified"] = any(f.get("name") == p.name and f.get("sha256") == sha for f in files)
    info["set_verified"] = info["verified"] and all(
        Path(f["path"]).is_file() and _sha256(Path(f["path"])) == f["sha256"] for f in files)
    return info


def write_result(result: Result, path: str | Path) -> Path:
    """Write by suffix: .csv (with its status sidecar ``.csv.json``) or .npz."""
    return ResultWriter([path])(result)[0]


def write_rows(rows: list[dict], path: str | Path) -> Path:
    """A table (one dict per row, the first row's keys as columns) as CSV, strings quoted
    (atomically)."""
    buf = _io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=list(rows[0]) if rows else [], quoting=csv.QUOTE_NONNUMERIC)
    w.writeheader()
    w.writerows(rows)
    return atomic_write(path, buf.getvalue())


# ----------------------------------------------------------------- result tables
class TableError(ValueError):
    """A result table that cannot be resumed: not a text file, not CSV, or the columns of
    another table (``missing``: the columns it lacks)."""

    def __init__(self, message: str, missing=()):
        super().__init__(message)
        self.missing = list(missing)


def _names(cols: list[str]) -> str:
    shown = ", ".join(repr(c) for c in cols[:4])
    return shown + (f" and {len(cols) - 4} more" if len(cols) > 4 else "")


def _header_problem(header: list[str], columns: list[str], required) -> tuple[str, list[str]] | None:
    """What keeps a file with ``header`` from being a table of ``columns`` (``required``:
    the columns it must have; None: exactly ``columns``), and the columns it lacks."""
    missing = [c for c in (columns if required is None else required) if c not in header]
    extra = [c for c in header if c not in columns] if required is None else []
    parts = []
    if missing:
        parts.append(f"no {_names(missing)} column{'s' if len(missing) > 1 else ''}")
    if extra:
        parts.append(f"{_names(extra)} column{'s' if len(extra) > 1 else ''} not expected")
    if not parts and required is None and header != columns:
        parts.append("its columns in another order")
    return ("; ".join(parts), missing) if parts else None


def _read_records(path: Path, what: str) -> tuple[list[str] | None, list[tuple[dict, str]]]:
    """The header and the whole rows of the CSV at ``path``, each with its text as it is in
    the file; a row cut short by a writer killed mid-row (no line end, fewer fields, an
    open quote) is left out.  A missing or empty file: (None, [])."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None, []
    except OSError as exc:
        raise TableError(f"cannot read {path} ({exc.strerror or exc})") from None
    if not data:
        return None, []
    try:
        text = data[:data.rfind(b"\n") + 1].decode("utf-8")
    except UnicodeDecodeError:
        raise TableError(f"{path} is not a {what} (not a text file)") from None
    taken: list[str] = []        # the lines of the record being read

    def lines():
        for line in _io.StringIO(text, newline=""):
            taken.append(line)
            yield line

    reader = csv.reader(lines())
    try:
        header = next(reader, None)
        taken.clear()
        records = []
        for fields in reader:
            records.append((fields, "".join(taken)))
            taken.clear()
    except csv.Error as exc:
        raise TableError(f"{path} is not a {what} ({exc})") from None
    if header is None:
        raise TableError(f"{path} is not a {what} (no whole header line)")
    if records:
        try:
            list(csv.reader(_io.StringIO(records[-1][1], newline=""), strict=True))
        except csv.Error:      # a quoted field still open at the end: the row was cut short
            records.pop()
    return header, [(dict(zip(header, f)), raw) for f, raw in records if len(f) == len(header)]


def _key_of(key):
    return (lambda row: row[key]) if isinstance(key, str) else key


def read_result_table(path: str | Path, columns: list[str], key, *, what: str = "result table", required=None,
                      done=None) -> dict:
    """The rows of the result table at ``path`` (values as the strings read), by ``key``
    (a column name, or a function of a row), in file order, a later row of a key in place
    of an earlier one: the rows that are whole and pass ``done(row)`` (default all).  The
    file must have the columns ``required`` (None: exactly ``columns``, in order).  A
    missing file has none.  Raises :class:`TableError`, one line naming the file and what
    does not match."""
    return {k: row for k, (row, _raw) in _load_table(Path(path), columns, key, what, required, done).items()}


def _load_table(path: Path, columns, key, what, required, done) -> dict:
    """:func:`read_result_table`, each row with its text in the file (None where the
    file's header is not ``columns``: then the row is written anew)."""
    header, records = _read_records(path, what)
    if header is None:
        return {}
    if problem := _header_problem(header, list(columns), required):
        raise TableError(f"{path} is not a {what} ({problem[0]})", problem[1])
    same = header == list(columns)        # then a row is kept as the file has it, byte for byte
    key_of = _key_of(key)
    out = {}
    for n, (row, raw) in enumerate(records, start=1):
        if done is not None and not done(row):
            continue
        try:
            k = key_of(row)
        except (KeyError, ValueError) as exc:
            raise TableError(f"{path} is not a {what} (data row {n}: {exc})") from None
        out.pop(k, None)
        out[k] = (row, raw if same else None)
    return out


class ResultTable:
    """A CSV table of results, one row per finished task, kept through interrupts and kills.

    - open: ``resume=False`` replaces the file by the header; ``resume=True`` keeps the
      rows already there (those whole and ``done``: :func:`read_result_table`, with its
      header check) and rewrites the file with them (a row cut by a killed writer goes);
    - :meth:`add` / :meth:`extend`: rows appended to the file and flushed as they come,
      so a run killed outright (SIGKILL) leaves every row finished before it;
    - :meth:`finish`: the whole table rewritten atomically (:func:`atomic_write`) in the
      order of ``order(key)`` (None: the order the rows came in), after an interrupt too.

    ``key``: a column name or a function of a row (as written, and as read back: strings)
    that names its task; :attr:`rows` is key -> row, a later row of a key replacing the
    earlier one.  ``quoting``: the :mod:`csv` quoting of the file; a value is written as
    ``str()`` gives it (a float's shortest repr: full precision).  The rows read back are
    rewritten as the file had them, byte for byte, where its header is ``columns``.
    """

    def __init__(self, path: str | Path, columns: list[str], key, *, resume: bool = False,
                 what: str = "result table", required=None, done=None, order=None,
                 quoting: int = csv.QUOTE_MINIMAL):
        self.path = Path(path)
        self.columns = list(columns)
        self.quoting = quoting
        self._key = _key_of(key)
        self._order = order
        loaded = _load_table(self.path, self.columns, key, what, required, done) if resume else {}
        self.rows: dict = {k: row for k, (row, _raw) in loaded.items()}
        self._raw = {k: raw for k, (_row, raw) in loaded.items() if raw is not None}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(self.path)
        self._rewrite()

    def _writer(self, f) -> csv.DictWriter:
        return csv.DictWriter(f, fieldnames=self.columns, extrasaction="ignore", quoting=self.quoting)

    def add(self, row: dict) -> None:
        """Append ``row`` (columns not in the table ignored, those missing empty)."""
        self.extend([row])

    def extend(self, rows) -> None:
        """Append ``rows`` to the file (opened and closed for them: with the system when it
        returns, which a kill of this process does not undo)."""
        rows = list(rows)
        for row in rows:
            k = self._key(row)
            self.rows.pop(k, None)
            self._raw.pop(k, None)
            self.rows[k] = row
        with self.path.open("a", newline="") as f:
            self._writer(f).writerows(rows)

    def finish(self) -> None:
        """Rewrite the file atomically, its rows in order."""
        self._rewrite()

    def _rewrite(self) -> None:
        keys = list(self.rows) if self._order is None else sorted(self.rows, key=self._order)
        buf = _io.StringIO(newline="")
        w = self._writer(buf)
        w.writeheader()
        for k in keys:
            if k in self._raw:
                buf.write(self._raw[k])
            else:
                w.writerow(self.rows[k])
        atomic_write(self.path, buf.getvalue())


def snapshot_nodes(npz, k: int) -> dict[str, np.ndarray]:
    """Node arrays of snapshot k from a loaded NPZ (or a Result's snapshots dict)."""
    o = npz["snap_offsets"]
    sl = slice(int(o[k]), int(o[k + 1]))
    return {name: npz[name][sl] for name in ("node_tether", "node_r", "node_v", "node_p", "node_pdot", "node_mass")}
