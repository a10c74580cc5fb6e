"""Experiments as data: conditions, their trial sequences, and the tasks of a sweep.

An experiment (``fig3``, ``fig4``, ...) is a list of :class:`Condition` s. A condition is a
sequence of trials, each a :class:`Step` (the level stored with the trial and the robot's
faults during it), run by both systems (or only the hand-coded one). A **task** is the unit
of work sent to a worker:

* for the RL system with learning on, the whole sequence — trial ``k`` learns on the tables
  that trial ``k − 1`` left, so the trials of one sequence cannot run in parallel; the
  tables are copied from the seed's trained ones at the start of the sequence;
* for the stateless hand-coded system, one trial (its result does not depend on the
  trials before it), so the long hand-coded trials at high impairment spread over the
  workers.

Streams: trial ``k`` of every condition of a seed uses ``SeedSequence(seed,
spawn_key=(STAGE_SWEEP, k))`` — the same start poses for both systems and for every
condition at the same step (common random numbers: the control sequence of Fig. 4 and the
faulty ones start from the same poses, trial by trial).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twolayer.errors import InputError
from twolayer.sim.faults import Faults

__all__ = ["STAGE_SWEEP", "SYSTEMS", "Condition", "Step", "Task", "tasks_of", "trial_seed"]

STAGE_SWEEP = 4
"""Spawn key of the sweeps' trial streams (0..3 are the pipeline's stages)."""

SYSTEMS = ("rl", "hand")
"""The low levels compared: the RL modules and the hand-coded behaviours."""


@dataclass(frozen=True)
class Step:
    """One trial of a sequence.

    Attributes:
        level: the value stored with the trial (the impairment f for Fig. 3, the trial's
            index for Fig. 4).
        faults: the robot's faults during the trial.
    """

    level: float
    faults: Faults


@dataclass(frozen=True)
class Condition:
    """A sequence of trials under one condition of an experiment.

    Attributes:
        experiment: the experiment's name (``fig3``, ``fig4``, ...).
        name: the condition (Fig. 3: the impairment mode; Fig. 4: mild, severe, control).
        steps: the trials in order.
        systems: the systems that run it.
        bump_threshold: the hand-coded bump threshold [raw IR units] for this condition
            (None: the profile's).
    """

    experiment: str
    name: str
    steps: tuple[Step, ...]
    systems: tuple[str, ...] = SYSTEMS
    bump_threshold: float | None = None

    def __post_init__(self) -> None:
        if not self.steps:
            raise InputError(f"{self.experiment}/{self.name}: a condition needs trials")
        bad = [s for s in self.systems if s not in SYSTEMS]
        if bad:
            raise InputError(f"{self.experiment}/{self.name}: unknown system {bad[0]!r}")


@dataclass(frozen=True)
class Task:
    """Trials ``steps`` of ``condition`` by ``system`` for ``seed`` (see the module
    docstring)."""

    condition: Condition
    system: str
    seed: int
    steps: tuple[int, ...]

    @property
    def experiment(self) -> str:
        return self.condition.experiment

    @property
    def key(self) -> str:
        """A stable, unique name of the task (the ``tasks`` table's key)."""
        first, last = self.steps[0], self.steps[-1]
        span = f"{first}" if first == last else f"{first}-{last}"
        return f"{self.experiment}/{self.condition.name}/{self.system}/seed={self.seed}/{span}"

    @property
    def weight(self) -> float:
        """A guess of the task's cost, for scheduling the longest first: its trials, the
        impaired and faulty ones counted double (they fail and restart more)."""
        w = 0.0
        for k in self.steps:
            f = self.condition.steps[k].faults
            hard = f.impairment > 0.2 or any(f.actuator_delta) or f.dead or f.stuck
            w += 2.0 if hard else 1.0
        return w


def tasks_of(
    conditions: list[Condition], seeds: list[int], *, hand_sequences: bool = False
) -> list[Task]:
    """Every task of ``conditions`` for ``seeds`` (RL: one per sequence; hand-coded: one per
    trial, or one per sequence with ``hand_sequences``: when the top layer adapts, the
    hand-coded system's trials depend on the ones before them too)."""
    out = []
    for seed in seeds:
        for c in conditions:
            for system in c.systems:
                if system == "rl" or hand_sequences:
                    out.append(Task(c, system, seed, tuple(range(len(c.steps)))))
                else:
                    out.extend(Task(c, system, seed, (k,)) for k in range(len(c.steps)))
    return out


def trial_seed(seed: int, step: int) -> np.random.SeedSequence:
    """The stream of trial ``step`` of every condition of ``seed``."""
    return np.random.SeedSequence(seed, spawn_key=(STAGE_SWEEP, step))
