"""The results store of a batch: one SQLite database, resumable, crash-safe.

``OUT/results.sqlite`` holds three tables:

* ``batches``: one row per run of a plan into the store (``id``, ``name``,
  ``plan`` as JSON, software ``version``, ``started`` ISO time);
* ``experiments``: one row per finished experiment, keyed by its stable id
  (``id``, ``batch_id``, ``name``, ``status`` in ``done``/``diverged``/``refused``/``failed``,
  ``experiment`` and ``params`` as JSON, ``error``, ``wall_time``, ``trials``
  completed, ``finished`` ISO time, ``traces`` file), plus one column per
  swept key named as the dotted key (``"law.Kd"``), added when a plan first
  sweeps it;
* ``trials``: one row per completed trial (``experiment_id``, ``trial``,
  ``max_abs_error_1`` ... ``max_abs_error_4``, ``rms_error_1`` ... ``rms_error_4``,
  ``max_tau_1``, ``max_tau_2``, ``reached``).

Only the coordinator writes, through one connection; every finished
experiment is one transaction (its row, its trials and any new swept column
together), the journal is a write-ahead log with ``synchronous=FULL``, so a
``kill -9`` at any moment loses at most the experiment being written and
never leaves part of one.  Trace files are written with
:func:`atomic_savez` / :func:`atomic_write_bytes` (temporary file in the same
folder, fsync, :func:`os.replace`).

Floats are stored as IEEE doubles and read back bitwise, with two limits of
SQLite: NaN is stored as NULL (read back as NaN by :meth:`Store.metrics`), and
a ``-0.0`` in a REAL column reads back as ``0.0`` (the metrics, absolute
values, are never negative; swept columns have no type and keep it).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sqlite3
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigurationError
from .outcome import FINISHED, STATUSES, Outcome
from .plan import Plan

__all__ = ["Store", "SCHEMA_VERSION", "EXPORT_FORMATS", "TRIAL_COLUMNS", "atomic_write_bytes",
           "atomic_savez", "remove_partial"]

#: ``PRAGMA user_version`` of the stores this module writes
SCHEMA_VERSION = 1
#: formats of :meth:`Store.export`
EXPORT_FORMATS = ("csv", "parquet")

#: the lengths of the list-valued metrics of :meth:`ilc.experiment.TrialMetrics.to_dict`
_METRIC_LENGTHS = {"max_abs_error": 4, "rms_error": 4, "max_tau": 2}
#: metric columns of the ``trials`` table, in order
_METRIC_COLUMNS = tuple(f"{key}_{i}" for key, n in _METRIC_LENGTHS.items()
                        for i in range(1, n + 1))
#: the columns of the ``trials`` table, in order
TRIAL_COLUMNS = ("experiment_id", "trial", *_METRIC_COLUMNS, "reached")

#: fixed columns of the ``experiments`` table, in order (swept columns follow)
_EXPERIMENT_COLUMNS = ("id", "batch_id", "name", "status", "experiment", "params", "error",
                       "wall_time", "trials", "finished", "traces")

_SCHEMA = (
    """CREATE TABLE batches (
        id INTEGER PRIMARY KEY,
        name TEXT NOT NULL,
        plan TEXT NOT NULL,
        version TEXT NOT NULL,
        started TEXT NOT NULL)""",
    f"""CREATE TABLE experiments (
        id TEXT PRIMARY KEY,
        batch_id INTEGER NOT NULL REFERENCES batches(id),
        name TEXT NOT NULL,
        status TEXT NOT NULL CHECK (status IN ({", ".join(f"'{s}'" for s in STATUSES)})),
        experiment TEXT NOT NULL,
        params TEXT NOT NULL,
        error TEXT,
        wall_time REAL NOT NULL,
        trials INTEGER NOT NULL,
        finished TEXT NOT NULL,
        traces TEXT)""",
    "CREATE INDEX experiments_status ON experiments(status)",
    f"""CREATE TABLE trials (
        experiment_id TEXT NOT NULL REFERENCES experiments(id),
        trial INTEGER NOT NULL,
        {", ".join(f"{c} REAL" for c in _METRIC_COLUMNS)},
        reached INTEGER,
        PRIMARY KEY (experiment_id, trial))""",
    # swept key -> its column of ``experiments`` (the key itself unless it clashes)
    """CREATE TABLE swept (
        key TEXT PRIMARY KEY,
        col TEXT NOT NULL UNIQUE COLLATE NOCASE)""",
)


def _quote(name: str) -> str:
    """SQL identifier ``name``, double-quoted (embedded quotes doubled)."""
    return '"' + name.replace('"', '""') + '"'


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="microseconds")


def _json(value: Any) -> str:
    return json.dumps(value, default=_plain)


def _plain(value: Any) -> Any:
    """JSON fallback: numpy scalars and arrays to Python, anything else to its str."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (set, frozenset)):
        return sorted(value, key=repr)
    return str(value)


def _sql_value(value: Any) -> Any:
    """A swept value as SQLite stores it: scalars as they come, anything else as JSON."""
    if isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return _json(value)


class Store:
    """The SQLite results store of a batch (``OUT/results.sqlite``).

    Written by the coordinator process only, through this one connection;
    each finished experiment is one transaction.  Usable as a context manager
    (closes on exit).  Methods may be called from any thread (a lock
    serialises them).

    Parameters
    ----------
    path : str or os.PathLike
        The database file; it and its folder are created when missing.
    readonly : bool
        Open an existing store for reading only (e.g. ``ilc batch status``
        while a batch runs); nothing is created.

    Raises
    ------
    ConfigurationError
        ``path`` is not a results store (not SQLite, or a newer schema), or
        ``readonly`` and it does not exist.

    Examples
    --------
    >>> with Store(out / "results.sqlite") as store:          # doctest: +SKIP
    ...     batch = store.start_batch("kd-sweep", plan, ilc.__version__)
    ...     skip = store.finished_ids()
    ...     store.record(outcome, batch)
    """

    def __init__(self, path: str | os.PathLike, readonly: bool = False) -> None:
        self.path = Path(path)
        self.readonly = bool(readonly)
        self._lock = threading.RLock()
        if readonly:
            if not self.path.is_file():
                raise ConfigurationError(f"{self.path}: no results store there")
            uri = f"{self.path.resolve().as_uri()}?mode=ro"
            conn = sqlite3.connect(uri, uri=True, isolation_level=None,
                                   check_same_thread=False, timeout=30.0)
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            conn = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False,
                                   timeout=30.0)
        self._conn = conn
        try:
            self._open()
        except sqlite3.DatabaseError as exc:
            conn.close()
            raise ConfigurationError(f"{self.path}: not a results store ({exc})") from None
        except BaseException:
            conn.close()
            raise

    def _open(self) -> None:
        conn = self._conn
        conn.row_factory = sqlite3.Row
        conn.execute("PRAGMA foreign_keys = ON")
        version = conn.execute("PRAGMA user_version").fetchone()[0]
        if version > SCHEMA_VERSION:
            raise ConfigurationError(f"{self.path}: results store of schema {version}, newer "
                                     f"than this software's ({SCHEMA_VERSION}); upgrade ilc")
        if self.readonly:
            if version != SCHEMA_VERSION:
                raise ConfigurationError(f"{self.path}: not a results store")
            return
        mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
        if mode.lower() != "wal":
            raise ConfigurationError(f"{self.path}: the file system refuses SQLite's WAL "
                                     f"journal (got {mode!r}); use a local folder")
        conn.execute("PRAGMA synchronous = FULL")
        if version == 0:
            with self._transaction():
                # another process may have created it meanwhile
                if conn.execute("PRAGMA user_version").fetchone()[0] == 0:
                    if conn.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]:
                        raise ConfigurationError(f"{self.path}: an SQLite database that is "
                                                 f"not a results store")
                    for statement in _SCHEMA:
                        conn.execute(statement)
                    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")

    # ---------------------------------------------------------------- plumbing
    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        """One write transaction: committed on success, rolled back on any exception."""
        if self.readonly:
            raise ConfigurationError(f"{self.path}: store opened read-only")
        with self._lock, self._conn:
            self._conn.execute("BEGIN IMMEDIATE")
            yield self._conn

    def _rows(self, sql: str, args: tuple = ()) -> list[dict]:
        with self._lock:
            return [dict(r) for r in self._conn.execute(sql, args)]

    def _columns(self, table: str) -> list[str]:
        with self._lock:
            return [r["name"] for r in self._conn.execute(f"PRAGMA table_info({table})")]

    def close(self) -> None:
        """Close the connection (idempotent; the WAL is checkpointed by SQLite)."""
        with self._lock:
            if self._conn is not None:
                self._conn.close()
                self._conn = None

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Store({str(self.path)!r})"

    # ------------------------------------------------------------------ writes
    def start_batch(self, name: str, plan: dict, version: str) -> int:
        """Record a run of a plan into the store; its id goes with each :meth:`record`.

        A re-run of the same plan adds another batch row; experiments are keyed
        by their stable ids, so :meth:`finished_ids` tells the re-run what to skip.

        Parameters
        ----------
        name : str
            The plan's name.
        plan : dict
            The plan as plain data (stored as JSON).
        version : str
            The software version (``ilc.__version__``).

        Returns
        -------
        int
            The batch id.
        """
        with self._transaction() as conn:
            cur = conn.execute("INSERT INTO batches (name, plan, version, started) "
                               "VALUES (?, ?, ?, ?)",
                               (str(name), _json(plan), str(version), _now()))
            return int(cur.lastrowid)

    def record(self, outcome: Outcome, batch_id: int) -> None:
        """Store one finished experiment and its trials, in one transaction.

        An earlier row of the same id (a failed experiment run again) is
        replaced together with its trials.  New swept keys get their column
        in the same transaction.  Nothing is written when anything fails.

        Parameters
        ----------
        outcome : Outcome
            What the experiment produced.
        batch_id : int
            From :meth:`start_batch`.

        Raises
        ------
        ConfigurationError
            The outcome's status is not one of :data:`~ilc.batch.outcome.STATUSES`,
            or a trial is not in the shape of :meth:`TrialMetrics.to_dict`.
        """
        if outcome.status not in STATUSES:
            raise ConfigurationError(f"experiment {outcome.id}: status must be one of "
                                     f"{', '.join(STATUSES)}, got {outcome.status!r}")
        trial_rows = [_trial_row(outcome.id, t) for t in outcome.trials]
        values = dict(outcome.values or {})
        with self._transaction() as conn:
            columns = self._swept_columns(conn, values)
            conn.execute("DELETE FROM trials WHERE experiment_id = ?", (outcome.id,))
            conn.execute("DELETE FROM experiments WHERE id = ?", (outcome.id,))
            names = list(_EXPERIMENT_COLUMNS) + [columns[k] for k in values]
            row = [outcome.id, int(batch_id), str(outcome.name), outcome.status,
                   _json(outcome.experiment), _json(values),
                   None if outcome.error is None else str(outcome.error),
                   float(outcome.wall_time), len(trial_rows), _now(),
                   None if outcome.traces is None else os.fspath(outcome.traces)]
            row += [_sql_value(v) for v in values.values()]
            conn.execute(f"INSERT INTO experiments ({', '.join(map(_quote, names))}) "
                         f"VALUES ({', '.join('?' * len(names))})", row)
            conn.executemany(f"INSERT INTO trials ({', '.join(TRIAL_COLUMNS)}) "
                             f"VALUES ({', '.join('?' * len(TRIAL_COLUMNS))})", trial_rows)

    def _swept_columns(self, conn: sqlite3.Connection, values: dict) -> dict[str, str]:
        """Column of each swept key, adding the missing ones (inside the caller's transaction)."""
        known = {r["key"]: r["col"] for r in conn.execute("SELECT key, col FROM swept")}
        missing = [k for k in values if k not in known]
        if missing:
            taken = {c.lower() for c in _EXPERIMENT_COLUMNS} | {c.lower() for c in
                                                                known.values()}
            for key in missing:
                if not isinstance(key, str) or not key:
                    raise ConfigurationError(f"swept key must be a non-empty string, "
                                             f"got {key!r}")
                col, n = key, 1
                while col.lower() in taken:      # clashes with a fixed column (e.g. "trials")
                    n += 1
                    col = f"params.{key}" if n == 2 else f"params.{key}#{n}"
                conn.execute(f"ALTER TABLE experiments ADD COLUMN {_quote(col)}")
                conn.execute("INSERT INTO swept (key, col) VALUES (?, ?)", (key, col))
                known[key] = col
                taken.add(col.lower())
        return {k: known[k] for k in values}

    # ------------------------------------------------------------------- reads
    def finished_ids(self) -> set[str]:
        """Ids of the experiments whose outcome is deterministic: ``done`` or ``diverged``.

        A resumed or repeated plan skips these; ``failed`` ones are run again.
        """
        with self._lock:
            return {r[0] for r in self._conn.execute(
                f"SELECT id FROM experiments WHERE status IN "
                f"({', '.join(repr(s) for s in FINISHED)})")}

    def counts(self) -> dict[str, int]:
        """Number of stored experiments per status, ``{status: n}`` (zeros included)."""
        out = dict.fromkeys(STATUSES, 0)
        with self._lock:
            for status, n in self._conn.execute(
                    "SELECT status, count(*) FROM experiments GROUP BY status"):
                out[status] = int(n)
        return out

    def batches(self) -> list[dict]:
        """The batch rows, oldest first, ``plan`` parsed from JSON."""
        rows = self._rows("SELECT * FROM batches ORDER BY id")
        for r in rows:
            r["plan"] = json.loads(r["plan"])
        return rows

    def pending_count(self) -> int:
        """Experiments of the latest batch's plan that a resume would run.

        Those not stored with a status in :data:`~ilc.batch.outcome.FINISHED`
        (0 before any batch).

        Raises
        ------
        ConfigurationError
            The stored plan is not one :meth:`Plan.from_dict` reads.
        """
        plan = self._latest_plan()
        if plan is None:
            return 0
        return len({p.id for p in plan.expand()} - self.finished_ids())

    def planned_count(self) -> int:
        """Number of experiments the latest batch's plan expands to (0 before any batch).

        Raises
        ------
        ConfigurationError
            The stored plan is not one :meth:`Plan.from_dict` reads.
        """
        plan = self._latest_plan()
        return 0 if plan is None else len(plan)

    def _latest_plan(self) -> Plan | None:
        with self._lock:
            row = self._conn.execute("SELECT plan FROM batches ORDER BY id DESC LIMIT 1"
                                     ).fetchone()
        return None if row is None else Plan.from_dict(json.loads(row[0]))

    def swept_columns(self) -> dict[str, str]:
        """``{swept key: its column of the experiments table}`` (the key itself unless it
        clashes with a fixed column, e.g. ``trials`` -> ``params.trials``)."""
        with self._lock:
            return {r["key"]: r["col"] for r in
                    self._conn.execute("SELECT key, col FROM swept ORDER BY rowid")}

    def experiments(self) -> list[dict]:
        """The experiment rows in the order they were recorded.

        Returns
        -------
        list of dict
            One per experiment: the table's columns (fixed ones, then one per
            swept key, None where an experiment did not sweep it), with
            ``experiment`` and ``params`` parsed from JSON.
        """
        rows = self._rows("SELECT * FROM experiments ORDER BY rowid")
        for r in rows:
            r["experiment"] = json.loads(r["experiment"])
            r["params"] = json.loads(r["params"])
        return rows

    def trials(self, experiment_id: str) -> list[dict]:
        """The ``trials`` rows of one experiment, by trial number (NaN reads as None).

        Parameters
        ----------
        experiment_id : str
        """
        return self._rows("SELECT * FROM trials WHERE experiment_id = ? ORDER BY trial",
                          (experiment_id,))

    def metrics(self, experiment_id: str) -> list[dict]:
        """The trials of one experiment in the shape of :meth:`TrialMetrics.to_dict`.

        ``trial``, ``max_abs_error`` (4 floats), ``rms_error`` (4), ``max_tau``
        (2), ``reached`` (bool or None): equal, bitwise, to the metrics of the
        run (a NaN comes back as NaN).

        Parameters
        ----------
        experiment_id : str
        """
        out = []
        for r in self.trials(experiment_id):
            d = {"trial": int(r["trial"])}
            for key, n in _METRIC_LENGTHS.items():
                d[key] = [math.nan if r[f"{key}_{i}"] is None else float(r[f"{key}_{i}"])
                          for i in range(1, n + 1)]
            d["reached"] = None if r["reached"] is None else bool(r["reached"])
            out.append(d)
        return out

    # ------------------------------------------------------------------ export
    def export(self, out: str | os.PathLike, fmt: str = "csv") -> list[Path]:
        """Write the experiments and trials tables for pandas, polars or DuckDB.

        Parameters
        ----------
        out : str or os.PathLike
            Folder (created) for ``experiments.csv`` and ``trials.csv``, or
            ``experiments.parquet`` and ``trials.parquet``.
        fmt : {"csv", "parquet"}
            CSV (a header row, then one row per record; ``experiment`` and
            ``params`` as JSON text, empty cells for NULL) or Parquet (needs
            pyarrow).

        Returns
        -------
        list of Path
            The files written (experiments, then trials).

        Raises
        ------
        ConfigurationError
            An unknown format, or Parquet without pyarrow.
        """
        if fmt not in EXPORT_FORMATS:
            raise ConfigurationError(f"unknown export format {fmt!r}; known: "
                                     f"{', '.join(EXPORT_FORMATS)}")
        pa = pq = None
        if fmt == "parquet":
            try:
                import pyarrow as pa
                import pyarrow.parquet as pq
            except ImportError:
                raise ConfigurationError("parquet export needs pyarrow "
                                         "(pip install pyarrow)") from None
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        with self._lock:
            tables = []
            for table, order in (("experiments", "rowid"),
                                 ("trials", "(SELECT e.rowid FROM experiments e WHERE "
                                            "e.id = trials.experiment_id), trial")):
                names = self._columns(table)
                rows = [tuple(r) for r in
                        self._conn.execute(f"SELECT * FROM {table} ORDER BY {order}")]
                tables.append((table, names, rows))
        written = []
        for table, names, rows in tables:
            path = out / f"{table}.{fmt}"
            if fmt == "csv":
                buf = io.StringIO(newline="")
                writer = csv.writer(buf, lineterminator="\n")
                writer.writerow(names)
                writer.writerows(rows)
                atomic_write_bytes(path, buf.getvalue().encode("utf-8"))
            else:
                columns = list(zip(*rows, strict=True)) if rows else [()] * len(names)
                arrays = [_arrow_column(pa, name, list(col)) for name, col in
                          zip(names, columns, strict=True)]
                tmp = _temp_path(path)
                try:
                    pq.write_table(pa.table(arrays, names=names), tmp)
                    _fsync_replace(tmp, path)
                finally:
                    tmp.unlink(missing_ok=True)
            written.append(path)
        return written


def _trial_row(experiment_id: str, trial: dict) -> tuple:
    """The ``trials`` row of one :meth:`TrialMetrics.to_dict`."""
    try:
        row = [experiment_id, int(trial["trial"])]
        for key, n in _METRIC_LENGTHS.items():
            values = [float(v) for v in trial[key]]
            if len(values) != n:
                raise ValueError(f"{key} has {len(values)} values, not {n}")
            row += values
        reached = trial.get("reached")
        row.append(None if reached is None else int(bool(reached)))
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigurationError(f"experiment {experiment_id}: trial {trial!r} is not a "
                                 f"TrialMetrics.to_dict() ({exc})") from None
    return tuple(row)


def _arrow_column(pa: Any, name: str, values: list) -> Any:
    """A pyarrow array of one column; mixed types (a swept key's values) become strings."""
    if name == "reached":
        return pa.array([None if v is None else bool(v) for v in values], type=pa.bool_())
    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError, OverflowError):
        return pa.array([None if v is None else str(v) for v in values], type=pa.string())


# ------------------------------------------------------------ atomic trace files
def _temp_path(path: Path) -> Path:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(fd)
    return Path(tmp)


def _fsync_dir(folder: Path) -> None:
    if os.name != "posix":
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_replace(tmp: Path, path: Path) -> None:
    """fsync the finished temporary file ``tmp``, move it over ``path``, fsync the folder."""
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


@contextmanager
def _atomic_file(path: str | os.PathLike) -> Iterator[Any]:
    """A binary file object whose content replaces ``path`` only once complete."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically: readers see the old file or the whole new one.

    The bytes go to a temporary file in the same folder (``.NAME.*.part``),
    which is fsynced and moved over ``path`` with :func:`os.replace`; a writer
    killed midway leaves at most that temporary file (see :func:`remove_partial`).

    Parameters
    ----------
    path : str or os.PathLike
        The target file (its folder is created).
    data : bytes
        The whole content.

    Returns
    -------
    Path
        ``path``.
    """
    with _atomic_file(path) as fh:
        fh.write(memoryview(data))
    return Path(path)


def atomic_savez(path: str | os.PathLike, **arrays: Any) -> Path:
    """:func:`numpy.savez_compressed` to ``path`` atomically (as :func:`atomic_write_bytes`).

    Parameters
    ----------
    path : str or os.PathLike
        The target file, used as given (no ``.npz`` appended).
    **arrays : array_like
        The arrays, by name (e.g. ``t``, ``error``, ``tau`` of each trial).

    Returns
    -------
    Path
        ``path``.
    """
    with _atomic_file(path) as fh:
        np.savez_compressed(fh, **arrays)
    return Path(path)


def remove_partial(folder: str | os.PathLike) -> list[Path]:
    """Delete the temporary files killed atomic writers left in ``folder``.

    Call it only when no writer is running (e.g. when a batch starts or resumes).

    Parameters
    ----------
    folder : str or os.PathLike
        The traces folder (searched recursively; missing is fine).

    Returns
    -------
    list of Path
        The files removed.
    """
    folder = Path(folder)
    removed = []
    if folder.is_dir():
        for p in sorted(folder.rglob(".*.part")):
            if p.is_file():
                p.unlink(missing_ok=True)
                removed.append(p)
    return removed
