"""A trial: the two-layer controller started once from every start state, and its metrics.

Pyeatt & Howe (§5) measure a controller by *trials*: the robot is started in each of the 64
states in turn and runs until it reaches the goal; an attempt that has not reached it after
5000 ticks is a failure and the robot is restarted at the same pose (here up to
``max_restarts`` = 3 times, then the start is marked failed). The loop over the starts is
:func:`twolayer.arch.pipeline.run_starts` (start poses from the trial's seed stream, fresh
belief per attempt, learning across starts); this module adds the metrics:

* *failures* — failed attempts during the trial;
* *successes* — starts that reached the goal; *success_rate* = successes / starts;
* *avg_steps* — the mean over the starts of all ticks spent, failed attempts included;
* *localisation_accuracy* — the fraction of all ticks on which the tracker's most-likely
  state was the true state;
* *reward_accuracy* — the fraction of the rewarded ticks whose reward was right;
* *particles_per_tick* — the particles the particle tracker stepped per tick: its work,
  which does not depend on the machine (0 with the other trackers).

:func:`evaluate_stage` is the pipeline's evaluation: one trial of the RL and one of the
hand-coded controller from the same start poses, written to ``metrics.json``.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twolayer.arch.adapt import ModelAdapter
from twolayer.arch.collect import atomic_output
from twolayer.arch.pipeline import (
    FILES,
    STAGE_EVALUATE,
    Controller,
    PipelineConfig,
    StartOutcome,
    load_inputs,
    load_qtables,
    record_stage,
    run_starts,
)
from twolayer.arch.plan import read_plan_info
from twolayer.errors import InputError
from twolayer.sim import World, load_map
from twolayer.sim.faults import Faults

__all__ = [
    "Controller",
    "StartOutcome",
    "TrialConfig",
    "TrialMetrics",
    "TrialResult",
    "evaluate_stage",
    "run_sequence",
    "run_trial",
]


@dataclass(frozen=True)
class TrialConfig:
    """How a trial runs.

    Attributes:
        max_ticks: ticks of one attempt before it fails (the paper: 5000).
        max_restarts: restarts after a failed attempt before the start is marked failed.
        starts: the start states (None = every state of the map, in order).
        learn: whether the RL modules learn during the trial (the paper: yes).
    """

    max_ticks: int = 5000
    max_restarts: int = 3
    starts: tuple[int, ...] | None = None
    learn: bool = True

    def __post_init__(self) -> None:
        if self.max_ticks < 1:
            raise InputError(f"max_ticks must be >= 1, got {self.max_ticks}")
        if self.max_restarts < 0:
            raise InputError(f"max_restarts must be >= 0, got {self.max_restarts}")


@dataclass(frozen=True)
class TrialMetrics:
    """A trial's figures (see the module docstring)."""

    failures: int
    successes: int
    starts: int
    avg_steps: float
    success_rate: float
    localisation_accuracy: float
    reward_accuracy: float = 0.0
    """Fraction of the rewarded ticks whose reward was right (+1 exactly when the true state
    became the expected next state); 0 when no reward was given."""
    rewards: int = 0
    """Rewarded ticks in the trial."""
    particles_per_tick: float = 0.0
    """Particles the particle tracker stepped (moved and weighed) per tick of the trial: the
    tracker's work, the same on every machine (0 with the other trackers, or no tick)."""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def of(cls, outcomes: Sequence[StartOutcome]) -> TrialMetrics:
        """The metrics of a trial's outcomes."""
        n = len(outcomes)
        ticks = sum(o.ticks for o in outcomes)
        successes = sum(1 for o in outcomes if o.reached)
        rewards = sum(o.rewards for o in outcomes)
        return cls(
            failures=sum(o.failed_attempts for o in outcomes),
            successes=successes,
            starts=n,
            avg_steps=ticks / n if n else 0.0,
            success_rate=successes / n if n else 0.0,
            localisation_accuracy=sum(o.hits for o in outcomes) / ticks if ticks else 0.0,
            reward_accuracy=sum(o.rewards_right for o in outcomes) / rewards if rewards else 0.0,
            rewards=rewards,
            particles_per_tick=sum(o.particle_updates for o in outcomes) / ticks if ticks else 0.0,
        )


@dataclass(frozen=True, eq=False)
class TrialResult:
    """Every start's outcome and the trial's metrics."""

    outcomes: tuple[StartOutcome, ...]
    metrics: TrialMetrics

    @property
    def ticks(self) -> NDArray[np.int64]:
        """(n_starts,) ticks per start."""
        return np.array([o.ticks for o in self.outcomes], dtype=np.int64)


def run_trial(
    world: World,
    controller: Controller,
    config: TrialConfig | None = None,
    *,
    seed: int | np.random.SeedSequence = 0,
    faults: Faults | None = None,
    progress: bool = False,
    desc: str = "trial",
) -> TrialResult:
    """Run one trial (see the module docstring) and return its outcomes and metrics."""
    config = config if config is not None else TrialConfig()
    outcomes = run_starts(
        world,
        controller,
        seed=seed,
        starts=config.starts,
        max_ticks=config.max_ticks,
        max_restarts=config.max_restarts,
        learn=config.learn,
        faults=faults,
        progress=progress,
        desc=desc,
    )
    return TrialResult(tuple(outcomes), TrialMetrics.of(outcomes))


def run_sequence(
    world: World,
    controller: Controller,
    faults: Sequence[Faults | None],
    config: TrialConfig | None = None,
    *,
    seeds: Sequence[int | np.random.SeedSequence],
    on_trial: Callable[[int, TrialResult], None] | None = None,
    adapter: ModelAdapter | None = None,
) -> list[TrialResult]:
    """Trials one after the other, trial ``k`` under ``faults[k]`` with stream ``seeds[k]``.

    The controller is the same object throughout: with the RL low level and learning on,
    its Q-tables (updated in place) leave trial ``k`` as they enter trial ``k + 1`` — the
    paper's continuous learning. The caller passes a copy when the tables must be kept.
    ``on_trial(k, result)`` is called after each trial (with the tables as they are then).
    The seeds are not consumed: a ``SeedSequence`` passed again gives the same trial.

    With an ``adapter`` the top layer adapts (:mod:`twolayer.arch.adapt`): the sequence
    counts the tracker's events from its first trial on, and before every trial the adapter
    says is due the controller goes on with the model re-estimated from them and the policy
    solved again on it.
    """
    if len(faults) != len(seeds):
        raise InputError(f"{len(faults)} fault settings for {len(seeds)} trial seeds")
    if adapter is not None:
        controller = dataclasses.replace(controller, event_counts=adapter.fresh_counts())
    results = []
    for k, (f, seed) in enumerate(zip(faults, seeds, strict=True)):
        if adapter is not None and adapter.due(k) and controller.event_counts is not None:
            model, policy = adapter.replan(controller.event_counts)
            controller = dataclasses.replace(
                controller, event_model=model.event_model(), policy=policy
            )
        result = run_trial(world, controller, config, seed=_fresh(seed), faults=f)
        if on_trial is not None:
            on_trial(k, result)
        results.append(result)
    return results


def _fresh(seed: int | np.random.SeedSequence) -> int | np.random.SeedSequence:
    """An unspawned copy of a ``SeedSequence`` (spawning advances the original)."""
    if isinstance(seed, np.random.SeedSequence):
        return np.random.SeedSequence(seed.entropy, spawn_key=seed.spawn_key)
    return seed


def evaluate_stage(
    out: Path, config: PipelineConfig, *, progress: bool = False, world: World | None = None
) -> dict[str, Any]:
    """One trial of the RL and one of the hand-coded controller (same seed stream, so the
    same start poses, under ``config.evaluate.faults``); writes ``metrics.json`` and returns
    it: keys ``rl`` and ``hand`` (each :class:`TrialMetrics`), ``seed``, ``map``, ``solver``,
    ``solve_seconds`` (from ``plan.json``; None for a user's own policy), ``plan``,
    ``faults``, ``max_ticks``, ``max_restarts``. The RL modules keep learning during their
    trial, on a copy of the tables (``qtables.npz`` keeps the trained ones)."""
    out = Path(out)
    world = world if world is not None else load_map(config.map)
    model, policy, ctl = load_inputs(out, config)
    tables = load_qtables(out, config).copy()
    ev = config.evaluate
    tc = TrialConfig(ev.max_ticks, ev.max_restarts, learn=True)
    em = model.event_model()
    results = {}
    for name, q in (("rl", tables), ("hand", None)):
        controller = Controller(em, policy, name, q, ctl)
        seed = np.random.SeedSequence(config.seed, spawn_key=(STAGE_EVALUATE,))
        trial = run_trial(
            world, controller, tc, seed=seed, faults=ev.faults, progress=progress, desc=name
        )
        results[name] = trial.metrics.as_dict()
    info = read_plan_info(out)
    metrics = {
        "rl": results["rl"],
        "hand": results["hand"],
        "seed": config.seed,
        "map": config.map,
        "solver": info.get("solver", "unknown"),
        "solve_seconds": info.get("solve_seconds"),
        "plan": info,
        "faults": {
            "impairment": ev.faults.impairment,
            "impairment_mode": str(ev.faults.impairment_mode),
            "actuator_delta": list(ev.faults.actuator_delta),
        },
        "max_ticks": ev.max_ticks,
        "max_restarts": ev.max_restarts,
    }
    path = out / FILES["metrics"]
    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(metrics, indent=2) + "\n")
    inputs = tuple(FILES[k] for k in ("model", "dwell", "policy", "plan", "qtables"))
    record_stage(out, "evaluate", config, inputs, (FILES["metrics"],))
    return metrics
