"""Data collection for the event model: hand-coded behaviours run from every state.

Pyeatt & Howe (§5) estimate the POMDP from runs of the hand-coded behaviours: the robot is
placed at a random pose in each of the 64 states, each action (forward, turn left, turn
right) runs until the true abstract state changes or a timeout, and this is repeated for
``trials`` trials. Each run is one call of the core's compiled
:func:`twolayer.arch.behaviour_run.run_behaviour`.

Randomness. The run of (trial ``k``, state ``s``, action ``a``) draws everything (its start
pose via :meth:`twolayer.sim.World.sample_pose`, then the simulator's noise) from its own
generator, ``default_rng(root.spawn(trials · S · A)[(k · S + s) · A + a])`` with ``root =
SeedSequence(seed, spawn_key=(0,))`` (the pipeline's other stages use other spawn keys).
The work is split over worker processes by state, so the result is the same whatever the
number of workers.

What is kept (a :class:`RunData`):

* per run: the action, the start and end state, the ticks it lasted and whether it timed
  out (end state = start state then);
* per state, for the observation model: how many ticks were observed in that state and, per
  pseudo-sensor, on how many of them the bit was 1 (each tick's bits are counted in the true
  state of that tick, which ``run_behaviour`` records).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twolayer.errors import InputError, read_npz
from twolayer.outdir import atomic_output
from twolayer.sim import World
from twolayer.sim.faults import Faults

__all__ = [
    "N_ACTIONS",
    "N_SENSORS",
    "STAGE_KEY",
    "CollectConfig",
    "RunData",
    "atomic_output",
    "available_cores",
    "collect",
    "load_runs",
    "save_runs",
]

N_ACTIONS = 3
"""POMDP actions: 0 = forward, 1 = turn left, 2 = turn right."""
N_SENSORS = 4
"""Pseudo-sensors (bits of an observation): 0 left, 1 front, 2 right, 3 back."""
STAGE_KEY = 0
"""The collection's stream is ``SeedSequence(seed, spawn_key=(STAGE_KEY,))``."""


@dataclass(frozen=True)
class CollectConfig:
    """How the data are collected.

    Attributes:
        trials: runs per (state, action) pair (the paper: 10).
        timeout: ticks after which a run that has not changed the state stops [ticks].
        workers: worker processes (1 = in this process; -1 = one per core); never more
            than the cores (:func:`available_cores`), a larger number is capped.
        seed: the root seed of every run's stream.
        states: the start states to collect from (None = all); a run's stream depends on
            its (trial, state, action) only, so a subset gives the same runs as the full set.
    """

    trials: int = 10
    timeout: int = 400
    workers: int = 1
    seed: int = 0
    states: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise InputError(f"trials must be >= 1, got {self.trials}")
        if self.timeout < 1:
            raise InputError(f"timeout must be >= 1 tick, got {self.timeout}")
        if self.workers == 0 or self.workers < -1:
            raise InputError(f"workers must be >= 1 or -1 (all cores), got {self.workers}")

    @classmethod
    def quick(cls, seed: int = 0) -> CollectConfig:
        """Two trials and a short timeout: a smoke-test model in a few seconds."""
        return cls(trials=2, timeout=250, workers=1, seed=seed)


@dataclass(frozen=True, eq=False)
class RunData:
    """The outcome of every collection run, with the axis orders stated per field.

    Attributes:
        action: (N,) int64, the POMDP action of each run (0 forward, 1 left, 2 right).
        start: (N,) int64, the true state the run started in.
        end: (N,) int64, the true state it ended in (= start when it timed out; −1 when the
            robot left the state grid, which the estimator ignores).
        ticks: (N,) int64, the run's length [ticks].
        timed_out: (N,) bool.
        bit_ones: (S, 4) int64, per state and pseudo-sensor, ticks on which the bit was 1.
        bit_ticks: (S,) int64, ticks observed per state.
        n_states: S.
        timeout: the collection timeout [ticks].
    """

    action: NDArray[np.int64]
    start: NDArray[np.int64]
    end: NDArray[np.int64]
    ticks: NDArray[np.int64]
    timed_out: NDArray[np.bool_]
    bit_ones: NDArray[np.int64]
    bit_ticks: NDArray[np.int64]
    n_states: int
    timeout: int
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.action)
        for name in ("start", "end", "ticks", "timed_out"):
            if len(getattr(self, name)) != n:
                raise InputError(f"run data: {name} has {len(getattr(self, name))} runs, not {n}")
        if self.bit_ones.shape != (self.n_states, N_SENSORS):
            raise InputError(f"run data: bit_ones has shape {self.bit_ones.shape}")
        if self.bit_ticks.shape != (self.n_states,):
            raise InputError(f"run data: bit_ticks has shape {self.bit_ticks.shape}")

    @property
    def n_runs(self) -> int:
        return len(self.action)

    def transition_counts(self) -> NDArray[np.int64]:
        """(A, S, S) counts of (action, start, end); a timeout counts as end = start."""
        counts = np.zeros((N_ACTIONS, self.n_states, self.n_states), dtype=np.int64)
        ok = self.end >= 0
        np.add.at(counts, (self.action[ok], self.start[ok], self.end[ok]), 1)
        return counts

    def tick_totals(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """(A, S) total ticks and (A, S) number of runs, per action and start state."""
        ticks = np.zeros((N_ACTIONS, self.n_states), dtype=np.int64)
        runs = np.zeros((N_ACTIONS, self.n_states), dtype=np.int64)
        np.add.at(ticks, (self.action, self.start), self.ticks)
        np.add.at(runs, (self.action, self.start), 1)
        return ticks, runs


def available_cores() -> int:
    """The cores this process may use (its CPU affinity and cgroup quota, via joblib)."""
    from joblib import cpu_count

    return max(1, int(cpu_count()))


def _die_with_parent(parent: int) -> None:
    """A worker's initializer: the kernel kills the worker when its parent dies (Linux's
    ``PR_SET_PDEATHSIG``), so that a SIGKILL of the parent leaves no worker (and, once the
    workers are gone, no resource tracker) behind."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            pr_set_pdeathsig = 1
            ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL)
    if os.getppid() != parent:  # the parent died before the line above
        os._exit(1)


def worker_backend() -> Any:
    """A joblib (loky) backend whose workers die with this process (:func:`_die_with_parent`),
    for every pool of local worker processes the package starts."""
    from joblib.parallel import LokyBackend

    return LokyBackend(initializer=_die_with_parent, initargs=(os.getpid(),))


def _runs_of_state(
    world: World,
    faults: Faults,
    state: int,
    seeds: Sequence[np.random.SeedSequence],
    hand_config: Any,
    coder_config: Any,
    timeout: int,
) -> tuple[list[tuple[int, int, int, int, bool]], NDArray[np.int64], NDArray[np.int64]]:
    """All runs that start in ``state``: ``seeds[k · A + a]`` for trial k and action a."""
    from twolayer.arch.behaviour_run import run_behaviour
    from twolayer.arch.behaviours import Behaviour

    rows: list[tuple[int, int, int, int, bool]] = []
    ones = np.zeros((world.n_states, N_SENSORS), dtype=np.int64)
    seen = np.zeros(world.n_states, dtype=np.int64)
    for i, seq in enumerate(seeds):
        action = i % N_ACTIONS
        rng = np.random.default_rng(seq)
        pose = world.sample_pose(state, rng)
        run = run_behaviour(
            world, faults, Behaviour(action), hand_config, coder_config, pose, timeout, rng
        )
        bits = np.asarray(run.bits, dtype=np.int64).reshape(-1, N_SENSORS)
        states = np.asarray(run.states, dtype=np.int64).ravel()
        start, end = int(run.start_state), int(run.end_state)
        timed_out = bool(run.timed_out) or end == start
        if timed_out:
            end = start
        on_grid = states >= 0
        np.add.at(ones, states[on_grid], bits[on_grid])
        np.add.at(seen, states[on_grid], 1)
        rows.append((action, start, end, int(run.ticks), timed_out))
    return rows, ones, seen


def collect(
    world: World,
    config: CollectConfig,
    *,
    hand_config: Any = None,
    coder_config: Any = None,
    faults: Faults | None = None,
    progress: bool = False,
) -> RunData:
    """Run every (trial, state, action) once and return the outcomes (see the module doc).

    ``hand_config`` and ``coder_config`` default to the core's defaults
    (:class:`~twolayer.arch.config.HandCodedConfig`, :class:`~twolayer.arch.config.CoderConfig`).
    """
    from joblib import Parallel, delayed

    from twolayer.arch.progress import progress_bar

    if hand_config is None or coder_config is None:
        from twolayer.arch import config as core_config

        hand_config = hand_config if hand_config is not None else core_config.HandCodedConfig()
        coder_config = coder_config if coder_config is not None else core_config.CoderConfig()
    faults = faults if faults is not None else Faults()
    n_s = world.n_states
    per_state = config.trials * N_ACTIONS
    root = np.random.SeedSequence(config.seed, spawn_key=(STAGE_KEY,))
    children = root.spawn(config.trials * n_s * N_ACTIONS)

    def seeds_of(s: int) -> list[np.random.SeedSequence]:
        return [
            children[(k * n_s + s) * N_ACTIONS + a]
            for k in range(config.trials)
            for a in range(N_ACTIONS)
        ]

    states = tuple(range(n_s)) if config.states is None else tuple(config.states)
    bad = [s for s in states if not 0 <= s < n_s]
    if bad:
        raise InputError(f"start state {bad[0]} is not in 0..{n_s - 1}")
    jobs = (
        delayed(_runs_of_state)(
            world, faults, s, seeds_of(s), hand_config, coder_config, config.timeout
        )
        for s in states
    )
    bar = progress_bar(total=len(states) * per_state, desc="collect", unit="run", enabled=progress)
    results = []
    if config.workers == 1:
        for job in jobs:
            fn, args, kwargs = job
            results.append(fn(*args, **kwargs))
            bar.update(per_state)
    else:
        workers = available_cores() if config.workers == -1 else config.workers
        backend = worker_backend()
        runner = Parallel(
            n_jobs=min(workers, available_cores()), backend=backend, return_as="generator"
        )
        for res in runner(jobs):
            results.append(res)
            bar.update(per_state)
    bar.close()
    rows = [row for res in results for row in res[0]]
    arr = np.array([r[:4] for r in rows], dtype=np.int64).reshape(-1, 4)
    return RunData(
        action=arr[:, 0].copy(),
        start=arr[:, 1].copy(),
        end=arr[:, 2].copy(),
        ticks=arr[:, 3].copy(),
        timed_out=np.array([r[4] for r in rows], dtype=bool),
        bit_ones=np.sum([res[1] for res in results], axis=0).astype(np.int64),
        bit_ticks=np.sum([res[2] for res in results], axis=0).astype(np.int64),
        n_states=n_s,
        timeout=config.timeout,
        meta={"trials": config.trials, "seed": config.seed, "map": world.name},
    )


def save_runs(data: RunData, path: str | Path) -> Path:
    """Write ``data`` to an ``.npz`` file (atomically). Returns the path."""
    path = Path(path)
    with atomic_output(path) as tmp:
        np.savez_compressed(
            tmp,
            action=data.action,
            start=data.start,
            end=data.end,
            ticks=data.ticks,
            timed_out=data.timed_out,
            bit_ones=data.bit_ones,
            bit_ticks=data.bit_ticks,
            n_states=np.int64(data.n_states),
            timeout=np.int64(data.timeout),
            trials=np.int64(data.meta.get("trials", 0)),
            seed=np.int64(data.meta.get("seed", 0)),
            map=np.str_(data.meta.get("map", "")),
        )
    return path


def load_runs(path: str | Path) -> RunData:
    """Read what :func:`save_runs` wrote.

    Raises:
        InputError: the file is not such an archive (the message names the file).
    """
    path = Path(path)
    keys = ("action", "start", "end", "ticks", "timed_out", "bit_ones", "bit_ticks")
    meta = ("n_states", "timeout", "trials", "seed", "map")
    z = read_npz(path, "a collection archive", keys + meta)
    try:
        return RunData(
            action=z["action"].astype(np.int64),
            start=z["start"].astype(np.int64),
            end=z["end"].astype(np.int64),
            ticks=z["ticks"].astype(np.int64),
            timed_out=z["timed_out"].astype(bool),
            bit_ones=z["bit_ones"].astype(np.int64),
            bit_ticks=z["bit_ticks"].astype(np.int64),
            n_states=int(z["n_states"]),
            timeout=int(z["timeout"]),
            meta={"trials": int(z["trials"]), "seed": int(z["seed"]), "map": str(z["map"])},
        )
    except InputError as exc:
        raise InputError(exc.message, path=str(path)) from None
    except (TypeError, ValueError):
        raise InputError(
            "not a collection archive: arrays of the wrong type", path=str(path)
        ) from None
