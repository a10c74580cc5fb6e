"""The result store: one SQLite database per output folder (stdlib :mod:`sqlite3`).

Only the parent process writes, and it writes each finished task in one transaction (its
trial rows and its row in ``tasks`` together), so a run killed at any point leaves every
task either wholly stored or absent; the next run skips the stored ones.

Schema (``SCHEMA_VERSION`` 1):

* ``meta(key, value)`` — ``configuration``: JSON with the profile, the configuration's
  hash and the configuration itself; ``schema``: the schema version. A database whose
  configuration hash differs from the run's is refused (:func:`open_store`).
* ``runs(run, started, argv, version, workers, scheduler)`` — one row per invocation.
* ``tasks(key, kind, experiment, system, seed, condition, trials, cpu_seconds,
  wall_seconds, run, version)`` — one row per finished task (``kind`` = ``build`` for a
  seed's architecture, ``trials`` for a sweep task).
* ``trials(experiment, system, seed, condition, step, level, task, <metric columns>,
  metrics, version)`` — one row per trial, primary key (experiment, system, seed,
  condition, step). The metric columns are generated from the fields of
  :class:`~twolayer.experiments.trial.TrialMetrics` (INTEGER or REAL) and ``metrics`` holds
  the same figures as JSON: a field added to ``TrialMetrics`` later becomes a new column
  (``ALTER TABLE ... ADD COLUMN``, NULL in older rows) and every reader takes the JSON.
"""

from __future__ import annotations

import dataclasses
import json
import sqlite3
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from twolayer.errors import InputError
from twolayer.experiments.trial import TrialMetrics

__all__ = [
    "DB_NAME",
    "KEY_COLUMNS",
    "SCHEMA_VERSION",
    "SOFTWARE_VERSION",
    "Store",
    "TaskRecord",
    "TrialRow",
    "metric_columns",
    "open_store",
]


def _software_version() -> str:
    """The installed package's version (``importlib.metadata``; the layering keeps the
    package's ``__init__`` out of reach)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("twolayer")
    except PackageNotFoundError:
        return "unknown"


SOFTWARE_VERSION = _software_version()
"""The software version stored with every run, task and trial."""

DB_NAME = "results.sqlite"
SCHEMA_VERSION = 1
KEY_COLUMNS = ("experiment", "system", "seed", "condition", "step")
"""The primary key of a trial row."""


def metric_columns() -> list[tuple[str, str]]:
    """(name, SQL type) of every :class:`TrialMetrics` field, in field order."""
    out = []
    for f in dataclasses.fields(TrialMetrics):
        kind = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
        out.append((f.name, "INTEGER" if kind == "int" else "REAL"))
    return out


@dataclass(frozen=True)
class TrialRow:
    """One stored trial: its place in the sweep and its metrics (any fields, by name)."""

    experiment: str
    system: str
    seed: int
    condition: str
    step: int
    level: float
    metrics: dict[str, Any]
    task: str = ""
    version: str = SOFTWARE_VERSION


@dataclass(frozen=True)
class TaskRecord:
    """One finished task (see the module docstring)."""

    key: str
    kind: str
    experiment: str
    system: str
    seed: int
    condition: str
    trials: int
    cpu_seconds: float
    wall_seconds: float


class Store:
    """An open result database (use :func:`open_store`)."""

    def __init__(self, conn: sqlite3.Connection, path: Path) -> None:
        self.conn = conn
        self.path = path
        self.run: int | None = None

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- reading --------------------------------------------------------------------------

    def configuration(self) -> dict[str, Any] | None:
        row = self.conn.execute("SELECT value FROM meta WHERE key = 'configuration'").fetchone()
        return None if row is None else json.loads(row[0])

    def done(self) -> set[str]:
        """The keys of the finished tasks."""
        return {r[0] for r in self.conn.execute("SELECT key FROM tasks")}

    def tasks(self) -> list[dict[str, Any]]:
        cur = self.conn.execute("SELECT * FROM tasks ORDER BY key")
        names = [d[0] for d in cur.description]
        return [dict(zip(names, r, strict=True)) for r in cur]

    def runs(self) -> list[dict[str, Any]]:
        cur = self.conn.execute("SELECT * FROM runs ORDER BY run")
        names = [d[0] for d in cur.description]
        return [dict(zip(names, r, strict=True)) for r in cur]

    def trials(self, experiment: str | None = None) -> list[TrialRow]:
        """Every stored trial (of ``experiment``), ordered by its key."""
        sql = (
            "SELECT experiment, system, seed, condition, step, level, metrics, task, version "
            "FROM trials"
        )
        args: tuple[Any, ...] = ()
        if experiment is not None:
            sql += " WHERE experiment = ?"
            args = (experiment,)
        sql += " ORDER BY experiment, system, condition, seed, step"
        return [
            TrialRow(e, s, int(seed), c, int(step), float(level), json.loads(m), task, v)
            for e, s, seed, c, step, level, m, task, v in self.conn.execute(sql, args)
        ]

    # ---- writing (the parent only) -------------------------------------------------------

    def start_run(self, argv: Sequence[str], workers: int, scheduler: str | None) -> int:
        with self.conn:
            cur = self.conn.execute(
                "INSERT INTO runs (started, argv, version, workers, scheduler) "
                "VALUES (?, ?, ?, ?, ?)",
                (_now(), json.dumps(list(argv)), SOFTWARE_VERSION, workers, scheduler),
            )
        self.run = int(cur.lastrowid or 0)
        return self.run

    def record(self, task: TaskRecord, rows: Iterable[TrialRow]) -> None:
        """Store a finished task and its trials in one transaction."""
        rows = list(rows)
        self._add_columns({k for r in rows for k in r.metrics})
        with self.conn:
            for r in rows:
                self._insert_trial(r)
            self.conn.execute(
                "INSERT OR REPLACE INTO tasks (key, kind, experiment, system, seed, condition, "
                "trials, cpu_seconds, wall_seconds, run, version) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    task.key,
                    task.kind,
                    task.experiment,
                    task.system,
                    task.seed,
                    task.condition,
                    task.trials,
                    task.cpu_seconds,
                    task.wall_seconds,
                    self.run,
                    SOFTWARE_VERSION,
                ),
            )

    def _columns(self) -> list[str]:
        return [r[1] for r in self.conn.execute("PRAGMA table_info(trials)")]

    def _add_columns(self, names: set[str]) -> None:
        have = set(self._columns())
        kinds = dict(metric_columns())
        for name in sorted(names - have):
            if not name.isidentifier():
                raise InputError(f"{self.path}: metric name {name!r} is not an identifier")
            with self.conn:
                self.conn.execute(
                    f'ALTER TABLE trials ADD COLUMN "{name}" {kinds.get(name, "REAL")}'
                )

    def _insert_trial(self, r: TrialRow) -> None:
        values: dict[str, Any] = {
            "experiment": r.experiment,
            "system": r.system,
            "seed": r.seed,
            "condition": r.condition,
            "step": r.step,
            "level": r.level,
            "task": r.task,
            "metrics": json.dumps(r.metrics, sort_keys=True),
            "version": r.version,
        }
        for k, v in r.metrics.items():
            values[k] = v
        names = ", ".join(f'"{k}"' for k in values)
        marks = ", ".join("?" for _ in values)
        self.conn.execute(
            f"INSERT OR REPLACE INTO trials ({names}) VALUES ({marks})", tuple(values.values())
        )


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _create(conn: sqlite3.Connection, configuration: dict[str, Any]) -> None:
    metric_sql = "".join(f', "{n}" {t}' for n, t in metric_columns())
    with conn:
        conn.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
        conn.execute(
            "CREATE TABLE runs (run INTEGER PRIMARY KEY AUTOINCREMENT, started TEXT, argv TEXT, "
            "version TEXT, workers INTEGER, scheduler TEXT)"
        )
        conn.execute(
            "CREATE TABLE tasks (key TEXT PRIMARY KEY, kind TEXT, experiment TEXT, system TEXT, "
            "seed INTEGER, condition TEXT, trials INTEGER, cpu_seconds REAL, "
            "wall_seconds REAL, run INTEGER, version TEXT)"
        )
        conn.execute(
            "CREATE TABLE trials (experiment TEXT NOT NULL, system TEXT NOT NULL, "
            "seed INTEGER NOT NULL, condition TEXT NOT NULL, step INTEGER NOT NULL, "
            f"level REAL NOT NULL, task TEXT{metric_sql}, metrics TEXT NOT NULL, version TEXT, "
            "PRIMARY KEY (experiment, system, seed, condition, step))"
        )
        conn.executemany(
            "INSERT INTO meta (key, value) VALUES (?, ?)",
            [
                ("configuration", json.dumps(configuration, sort_keys=True)),
                ("schema", str(SCHEMA_VERSION)),
            ],
        )


def open_store(
    path: str | Path, configuration: dict[str, Any] | None = None, *, create: bool = True
) -> Store:
    """Open (or create) the database at ``path``.

    ``configuration`` must hold ``hash`` (and should hold ``profile``): a database written
    with another hash is refused with an :class:`InputError` and left as it is. Without a
    ``configuration`` (``twolayer report``) the database must exist and is opened as it is.

    Raises:
        InputError: not a database of this program, another configuration, or missing.
    """
    path = Path(path)
    exists = path.is_file()
    if not exists and (configuration is None or not create):
        raise InputError(f"{path}: no result database (run twolayer reproduce first)")
    try:
        conn = sqlite3.connect(path, timeout=60.0)
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    except sqlite3.DatabaseError as exc:
        raise InputError(f"{path}: not a result database ({exc})") from None
    store = Store(conn, path)
    if not tables:
        if configuration is None:
            conn.close()
            raise InputError(f"{path}: an empty database, not a result database")
        _create(conn, configuration)
        return store
    if not {"meta", "runs", "tasks", "trials"} <= tables:
        conn.close()
        raise InputError(f"{path}: not a result database of twolayer reproduce")
    have = store.configuration()
    if have is None:
        conn.close()
        raise InputError(f"{path}: the database has no configuration record")
    if configuration is not None and have.get("hash") != configuration.get("hash"):
        conn.close()
        raise InputError(
            f"{path}: written by another configuration (profile {have.get('profile')!r}, "
            f"hash {str(have.get('hash'))[:12]}; this run: profile "
            f"{configuration.get('profile')!r}, hash {str(configuration.get('hash'))[:12]}): "
            "use another output folder"
        )
    return store


def rows_as_dicts(rows: Iterable[TrialRow]) -> Iterator[dict[str, Any]]:
    """Each trial row as one flat dict (key columns, then the metrics)."""
    for r in rows:
        d: dict[str, Any] = {
            "experiment": r.experiment,
            "system": r.system,
            "seed": r.seed,
            "condition": r.condition,
            "level": r.level,
            "step": r.step,
        }
        d.update(r.metrics)
        yield d
