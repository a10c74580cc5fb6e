"""The sweep engine: per-seed architectures, tasks on local cores or a Dask cluster, and
the result store written by the parent.

A run (:func:`run_sweep`) goes in two phases:

1. **Architectures.** A seed fixes the whole chain: per seed the pipeline's first three
   stages (collect → plan → train, :mod:`twolayer.arch.pipeline`) run once, as one task, in
   a temporary folder on the worker; the parent writes the files into
   ``DIR/seeds/seed-S/`` (each atomically) and stores the training passes' metrics (the
   learning curve: experiment ``train``, level = the pass) with the task's record in one
   transaction. A seed whose record and files are there is loaded, not rebuilt.
2. **Trials.** Every task not yet in the database (:mod:`twolayer.experiments.sweep`),
   longest first. Each seed's :class:`Architecture` (the tracker's event model, the policy,
   the controller configuration and the trained tables) and the world are shared: passed
   with the tasks by joblib, scattered once to every worker with Dask. The parent stores
   each finished task in one transaction.

A worker keeps the worlds it has seen (by the run's digest of the map), so the
simulator's and the particle tracker's per-world tables are built once per process.

Same seed ⇒ same numbers: a task's result depends only on its seed, its trials and the
shared inputs, never on the worker, their number or the scheduler.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import pickle
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from twolayer.arch.adapt import ModelAdapter
from twolayer.arch.collect import atomic_output
from twolayer.arch.config import ControllerConfig
from twolayer.arch.pipeline import (
    FILES,
    Controller,
    PipelineConfig,
    StartOutcome,
    collect_stage,
    load_inputs,
    load_qtables,
    plan_stage,
    train_stage,
)
from twolayer.errors import InputError
from twolayer.experiments.store import Store, TaskRecord, TrialRow
from twolayer.experiments.sweep import Task, trial_seed
from twolayer.experiments.trial import TrialConfig, TrialMetrics, run_sequence
from twolayer.pomdp import AlphaVectorPolicy
from twolayer.rl.qlearning import QTables
from twolayer.sim import World

__all__ = [
    "BUILD_FILES",
    "Architecture",
    "BuildResult",
    "DaskExecutor",
    "Executor",
    "LocalExecutor",
    "SweepSummary",
    "TaskResult",
    "build_architecture",
    "install_build",
    "load_architecture",
    "run_sweep",
    "run_task",
    "seed_folder",
]

BUILD_FILES = ("runs", "model", "dwell", "policy", "plan", "qtables")
"""The pipeline files a seed's folder holds (roles of :data:`FILES`)."""


@dataclass(frozen=True, eq=False)
class Architecture:
    """What every trial of one seed shares.

    Attributes:
        seed: the seed.
        event_model: the tracker's event model (:class:`twolayer.arch.tracker.EventModel`).
        policy: the planner's alpha vectors.
        controller: the controller configuration (with the model's coder).
        q_tables: the trained RL tables (None for the hand-coded system's tasks); a task
            works on a copy.
        adapter: with the top layer's adaptation on, what a sequence re-estimates and
            re-plans from (:mod:`twolayer.arch.adapt`); None when the model is fixed.
    """

    seed: int
    event_model: Any
    policy: AlphaVectorPolicy
    controller: ControllerConfig
    q_tables: QTables | None
    adapter: ModelAdapter | None = None

    def without_tables(self) -> Architecture:
        return dataclasses.replace(self, q_tables=None)


@dataclass(frozen=True)
class BuildResult:
    """A seed's architecture as built on a worker: the files' bytes by role and the
    training passes' metrics."""

    seed: int
    files: dict[str, bytes]
    train: tuple[TrialMetrics, ...]
    cpu_seconds: float
    wall_seconds: float


@dataclass(frozen=True)
class TaskResult:
    """A task's trials as (step, level, metrics) and its cost."""

    key: str
    rows: tuple[tuple[int, float, dict[str, Any]], ...]
    cpu_seconds: float
    wall_seconds: float


# ---- the work (runs on a worker) ------------------------------------------------------------

_WORLDS: dict[str, World] = {}


def _shared_world(digest: str, world: World) -> World:
    """The world of ``digest`` as first seen by this process (so that the per-world caches
    of the simulator and the tracker hit)."""
    if digest not in _WORLDS:
        if len(_WORLDS) >= 4:
            _WORLDS.clear()
        _WORLDS[digest] = world
    return _WORLDS[digest]


def world_digest(world: World) -> str:
    """A digest of a world's content (its pickle)."""
    return hashlib.sha256(pickle.dumps(world, protocol=4)).hexdigest()[:16]


def build_architecture(config: PipelineConfig, world: World, digest: str) -> BuildResult:
    """Collect, plan and train for ``config.seed`` in a temporary folder; returns the files
    and the training curve."""
    from twolayer.pomdp.solvers import solver_names

    cpu0, wall0 = time.process_time(), time.perf_counter()
    solver_names()  # registers the solvers: an unpickled PlanConfig has not looked them up
    world = _shared_world(digest, world)
    curve: list[TrialMetrics] = []

    def on_pass(p: int, outcomes: list[StartOutcome]) -> None:
        curve.append(TrialMetrics.of(outcomes))

    with tempfile.TemporaryDirectory(prefix="twolayer-build-") as tmp:
        folder = Path(tmp)
        collect_stage(folder, config, world=world)
        plan_stage(folder, config)
        train_stage(folder, config, world=world, on_pass=on_pass)
        files = {role: (folder / FILES[role]).read_bytes() for role in BUILD_FILES}
    return BuildResult(
        config.seed,
        files,
        tuple(curve),
        time.process_time() - cpu0,
        time.perf_counter() - wall0,
    )


def run_task(
    task: Task, arch: Architecture, world: World, digest: str, trial: TrialConfig
) -> TaskResult:
    """Run ``task``'s trials (see :mod:`twolayer.experiments.sweep`) and return its rows."""
    cpu0, wall0 = time.process_time(), time.perf_counter()
    world = _shared_world(digest, world)
    ctl = arch.controller
    c = task.condition
    if c.bump_threshold is not None:
        ctl = dataclasses.replace(
            ctl, hand=dataclasses.replace(ctl.hand, bump_threshold=c.bump_threshold)
        )
    if task.system == "rl":
        if arch.q_tables is None:
            raise InputError(f"{task.key}: the RL system needs the trained tables")
        tables: QTables | None = arch.q_tables.copy()
    else:
        tables = None
    if arch.adapter is not None:
        from twolayer.pomdp.solvers import solver_names

        solver_names()  # registers the solvers the re-plans look up (see build_architecture)
        if task.steps[0] != 0:
            raise InputError(f"{task.key}: an adapting top layer runs whole sequences")
    controller = Controller(arch.event_model, arch.policy, task.system, tables, ctl)
    results = run_sequence(
        world,
        controller,
        [c.steps[k].faults for k in task.steps],
        trial,
        seeds=[trial_seed(task.seed, k) for k in task.steps],
        adapter=arch.adapter,
    )
    rows = tuple(
        (k, float(c.steps[k].level), r.metrics.as_dict())
        for k, r in zip(task.steps, results, strict=True)
    )
    return TaskResult(task.key, rows, time.process_time() - cpu0, time.perf_counter() - wall0)


def _call(index: int, fn: Callable[..., Any], args: tuple[Any, ...]) -> tuple[int, Any]:
    return index, fn(*args)


# ---- executors -------------------------------------------------------------------------------


class Executor(Protocol):
    """Runs jobs and yields (index, result) as they finish."""

    workers: int
    scheduler: str | None

    def share(self, obj: Any) -> Any:
        """A handle of ``obj`` to pass in many jobs (the object itself, or a Dask future)."""
        ...

    def run(
        self, fn: Callable[..., Any], jobs: Sequence[tuple[Any, ...]]
    ) -> Iterator[tuple[int, Any]]:
        """Run ``fn(*args)`` for every job; yield (index of the job, result) as each ends."""
        ...

    def close(self) -> None:
        """Release the workers (or the client)."""
        ...


class LocalExecutor:
    """joblib on the local cores (``workers`` = 1: in this process)."""

    scheduler: str | None = None

    def __init__(self, workers: int = 1) -> None:
        if workers == -1:
            workers = os.cpu_count() or 1
        if workers < 1:
            raise InputError(f"workers must be >= 1 or -1 (all cores), got {workers}")
        self.workers = workers

    def share(self, obj: Any) -> Any:
        return obj

    def run(
        self, fn: Callable[..., Any], jobs: Sequence[tuple[Any, ...]]
    ) -> Iterator[tuple[int, Any]]:
        if self.workers == 1 or len(jobs) <= 1:
            for i, args in enumerate(jobs):
                yield i, fn(*args)
            return
        from joblib import Parallel, delayed

        from twolayer.arch.collect import worker_backend

        parallel = Parallel(
            n_jobs=min(self.workers, len(jobs)),
            backend=worker_backend(),  # the workers die with this process, even on SIGKILL
            return_as="generator_unordered",
            batch_size=1,
        )
        yield from parallel(delayed(_call)(i, fn, args) for i, args in enumerate(jobs))

    def close(self) -> None:
        pass


class DaskExecutor:
    """The same jobs on a Dask distributed cluster (``dask.distributed.Client(address)``)."""

    workers: int
    scheduler: str | None

    def __init__(self, address: str, *, timeout: float = 10.0) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise InputError(
                "--scheduler needs dask.distributed (pip install 'twolayer[cluster]')"
            ) from None
        try:
            self.client = Client(address, timeout=f"{timeout}s", set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(f"cannot reach the Dask scheduler at {address!r} ({exc})") from None
        self.scheduler = address
        workers = self.client.scheduler_info().get("workers", {})
        self.workers = max(1, sum(int(w.get("nthreads", 1)) for w in workers.values()))

    def share(self, obj: Any) -> Any:
        return self.client.scatter(obj, broadcast=True, hash=False)

    def run(
        self, fn: Callable[..., Any], jobs: Sequence[tuple[Any, ...]]
    ) -> Iterator[tuple[int, Any]]:
        from distributed import as_completed

        futures = [
            self.client.submit(_call, i, fn, args, pure=False, priority=len(jobs) - i)
            for i, args in enumerate(jobs)
        ]
        try:
            with self.client.as_current():
                for future in as_completed(futures):
                    yield future.result()
        finally:
            for f in futures:
                f.cancel()

    def close(self) -> None:
        self.client.close()


# ---- the parent --------------------------------------------------------------------------------


def seed_folder(out: Path, seed: int) -> Path:
    return Path(out) / "seeds" / f"seed-{seed}"


def build_key(seed: int) -> str:
    return f"build/seed={seed}"


def install_build(store: Store, out: Path, result: BuildResult) -> None:
    """Write a build's files into its seed's folder, then store its record and curve."""
    folder = seed_folder(out, result.seed)
    folder.mkdir(parents=True, exist_ok=True)
    for role, data in result.files.items():
        with atomic_output(folder / FILES[role]) as tmp:
            tmp.write_bytes(data)
    rows = [
        TrialRow(
            "train", "rl", result.seed, "train", p, float(p), m.as_dict(), build_key(result.seed)
        )
        for p, m in enumerate(result.train)
    ]
    store.record(
        TaskRecord(
            build_key(result.seed),
            "build",
            "train",
            "rl",
            result.seed,
            "train",
            len(rows),
            result.cpu_seconds,
            result.wall_seconds,
        ),
        rows,
    )


def load_architecture(out: Path, config: PipelineConfig) -> Architecture:
    """The architecture of ``config.seed`` from its folder."""
    folder = seed_folder(out, config.seed)
    model, policy, ctl = load_inputs(folder, config)
    adapter = None
    if config.adapt.on:
        adapter = ModelAdapter(model, config.estimate, config.plan, config.adapt.every)
    return Architecture(
        config.seed, model.event_model(), policy, ctl, load_qtables(folder), adapter
    )


@dataclass(frozen=True)
class SweepSummary:
    """What a run did: tasks in the sweep, found done, run now; builds run now."""

    tasks: int
    skipped: int
    ran: int
    builds: int


def configuration_hash(configuration: dict[str, Any]) -> str:
    """A stable hash of a JSON-able configuration (sorted keys; enums as their values)."""
    text = json.dumps(configuration, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def run_sweep(
    out: Path,
    store: Store,
    tasks: Sequence[Task],
    *,
    pipeline: Callable[[int], PipelineConfig],
    trial: TrialConfig,
    world: World,
    executor: Executor,
    progress: bool = False,
) -> SweepSummary:
    """Run (or resume) ``tasks`` into ``store`` (see the module docstring).

    Args:
        out: the output folder (seed folders under ``out/seeds``).
        store: the open database of ``out``.
        tasks: the sweep's tasks.
        pipeline: the architecture's configuration of a seed.
        trial: the budget of one trial.
        world: the map.
        executor: where the jobs run.
        progress: one bar over the tasks (with the ETA) on stderr.
    """
    from twolayer.arch.progress import progress_bar

    done = store.done()
    todo = [t for t in tasks if t.key not in done]
    seeds = sorted({t.seed for t in todo})
    digest = world_digest(world)

    def ready(seed: int) -> bool:
        folder = seed_folder(out, seed)
        return build_key(seed) in done and all((folder / FILES[r]).is_file() for r in BUILD_FILES)

    to_build = [s for s in seeds if not ready(s)]
    # redrawn on a terminal, plain lines in a file or a pipe
    bar = progress_bar(
        total=len(todo) + len(to_build), desc="reproduce", unit="task", enabled=progress
    )
    try:
        shared_world = executor.share(world)
        builds = [(pipeline(s), shared_world, digest) for s in to_build]
        for _, result in executor.run(build_architecture, builds):
            install_build(store, out, result)
            bar.update(1)
        archs: dict[tuple[int, str], Any] = {}
        for s in seeds:
            arch = load_architecture(out, pipeline(s))
            archs[s, "rl"] = executor.share(arch)
            archs[s, "hand"] = executor.share(arch.without_tables())
        order = sorted(todo, key=lambda t: (-t.weight, t.key))
        jobs = [(t, archs[t.seed, t.system], shared_world, digest, trial) for t in order]
        for i, result in executor.run(run_task, jobs):
            t = order[i]
            rows = [
                TrialRow(t.experiment, t.system, t.seed, t.condition.name, k, lv, m, t.key)
                for k, lv, m in result.rows
            ]
            store.record(
                TaskRecord(
                    t.key,
                    "trials",
                    t.experiment,
                    t.system,
                    t.seed,
                    t.condition.name,
                    len(rows),
                    result.cpu_seconds,
                    result.wall_seconds,
                ),
                rows,
            )
            bar.update(1)
    finally:
        bar.close()
    return SweepSummary(len(tasks), len(tasks) - len(todo), len(todo), len(to_build))
