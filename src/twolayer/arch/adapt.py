"""The top layer adapts: the event model re-estimated from the tracker's own events during
the trials, and the plan solved again, every K trials.

Pyeatt & Howe (§1.3) describe a planning layer whose model of the behaviours is learned; their
experiments keep the model of the collection fixed. Here, with :class:`AdaptConfig` ``every``
= K > 0, a sequence of trials (:func:`twolayer.experiments.trial.run_sequence`) counts the
tracker's events as it runs (:class:`EventCounts`, filled by the controller loop's kernel:
an event is a change of the most-likely state from s to s' while behaviour a is active, its
dwell the ticks since the most-likely state or the behaviour last changed), and before
trials K, 2K, ... it

1. pools the collection's raw counts (``counts``, ``ticks``, ``runs`` of ``dwell.npz``) with
   the events counted since the sequence began, and smooths them as the collection's are
   (:func:`twolayer.arch.estimate.smoothed_events`): new transitions ``T`` and dwell times;
2. rebuilds the planning POMDP from them (:func:`twolayer.arch.estimate.planning_pomdp`) and
   solves it with the profile's :class:`~twolayer.arch.plan.PlanConfig`;
3. goes on with the new event model (its expected next states decide the rewards, its
   ``T`` and dwell times drive the event tracker) and the new policy.

**Only transitions the collection saw are counted** (the *support*: ``counts[a, s, s'] > 0``
in ``dwell.npz``); the tracker's other changes of its most-likely state are dropped. Measured
(docs/notes/2026-12-18-model-adaptation.md): of ~5600 events in five RL trials about 1600
are outside the support — jumps when the particle filter re-localises, flicker at a cell's
edge — and with them counted the re-planned policy took the hand-coded system from 226–310 to
8647–11342 average steps (28–38 of 64 starts), on three seeds: the planner exploits the
spurious shortcuts. Within the support, the probabilities and dwell times adapt; a successor
the collection never saw cannot appear.

**Assumptions.** The observation model stays the collection's: the tracker labels its own
observations with its most-likely state, and counting them would confirm its errors rather
than correct them. Events are pooled with the collection's counts at equal weight per event
(the tracker's events are many more per trial than the collection's ~10 runs per state and
behaviour, so after a few trials they dominate where the robot goes). A sequence starts from
the collection's model every time (the counts are the sequence's own).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from twolayer.errors import InputError

if TYPE_CHECKING:
    from twolayer.arch.estimate import EstimateConfig, EstimatedModel
    from twolayer.arch.plan import PlanConfig
    from twolayer.pomdp import AlphaVectorPolicy

__all__ = ["AdaptConfig", "EventCounts", "ModelAdapter", "reestimate"]


@dataclass(frozen=True)
class AdaptConfig:
    """Whether and how often the top layer re-estimates its model (module docstring)."""

    every: int = 0
    """Trials between re-estimations and re-plans [trials]; 0: the model stays the
    collection's (the paper's experiments)."""

    def __post_init__(self) -> None:
        if int(self.every) != self.every or self.every < 0:
            raise InputError(f"AdaptConfig.every must be a whole number >= 0, got {self.every}")
        object.__setattr__(self, "every", int(self.every))

    @property
    def on(self) -> bool:
        return self.every > 0


@dataclass(eq=False)
class EventCounts:
    """The tracker's events counted by the controller loop (updated in place)."""

    counts: NDArray[np.int64]
    """(A, S, S) int64: events from most-likely state s to s' under behaviour a."""
    ticks: NDArray[np.int64]
    """(A, S) int64: their dwell ticks in all [ticks]."""
    runs: NDArray[np.int64]
    """(A, S) int64: their number."""
    support: NDArray[np.bool_] | None = None
    """(A, S, S) bool: the transitions that are counted (None: all of them)."""
    dropped: NDArray[np.int64] | None = None
    """(1,) int64: the events outside the support (not counted)."""

    def __post_init__(self) -> None:
        self.counts = np.ascontiguousarray(self.counts, dtype=np.int64)
        self.ticks = np.ascontiguousarray(self.ticks, dtype=np.int64)
        self.runs = np.ascontiguousarray(self.runs, dtype=np.int64)
        n_a, n_s = self.ticks.shape
        if self.counts.shape != (n_a, n_s, n_s) or self.runs.shape != (n_a, n_s):
            raise InputError(
                f"event counts of shapes {self.counts.shape}, {self.ticks.shape}, "
                f"{self.runs.shape} do not fit (A, S, S), (A, S), (A, S)"
            )
        if self.support is None:
            self.support = np.ones(self.counts.shape, dtype=np.bool_)
        self.support = np.ascontiguousarray(self.support, dtype=np.bool_)
        if self.support.shape != self.counts.shape:
            raise InputError(
                f"the support has shape {self.support.shape}, the counts {self.counts.shape}"
            )
        if self.dropped is None:
            self.dropped = np.zeros(1, dtype=np.int64)
        self.dropped = np.ascontiguousarray(self.dropped, dtype=np.int64).reshape(1)

    @classmethod
    def zeros(
        cls, n_actions: int, n_states: int, support: NDArray[np.bool_] | None = None
    ) -> EventCounts:
        return cls(
            np.zeros((n_actions, n_states, n_states), dtype=np.int64),
            np.zeros((n_actions, n_states), dtype=np.int64),
            np.zeros((n_actions, n_states), dtype=np.int64),
            support,
        )

    @property
    def shape(self) -> tuple[int, int]:
        """(actions, states)."""
        n_a, n_s = self.ticks.shape
        return int(n_a), int(n_s)

    @property
    def events(self) -> int:
        """Events counted."""
        return int(self.runs.sum())

    @property
    def n_dropped(self) -> int:
        """Events outside the support."""
        assert self.dropped is not None
        return int(self.dropped[0])


def reestimate(
    model: EstimatedModel, events: EventCounts, config: EstimateConfig
) -> EstimatedModel:
    """``model`` with its transitions and dwell times estimated again from its raw counts
    and ``events`` pooled (module docstring); the observation model, the goal and the coder
    stay as they are."""
    from twolayer.arch.estimate import EstimatedModel, planning_pomdp, smoothed_events

    n_a, n_s = model.dwell.shape
    if events.shape != (n_a, n_s):
        raise InputError(f"event counts for {events.shape}, the model has {(n_a, n_s)}")
    zeros = np.zeros((n_a, n_s), dtype=np.int64)
    counts = np.asarray(model.counts, dtype=np.int64) + events.counts
    ticks = np.asarray(model.raw.get("ticks", zeros), dtype=np.int64) + events.ticks
    runs = np.asarray(model.raw.get("runs", zeros), dtype=np.int64) + events.runs
    T, dwell = smoothed_events(counts, ticks, runs, float(np.mean(model.dwell)), config)
    return EstimatedModel(
        pomdp=planning_pomdp(T, model.sensor_p, model.goal, config),
        event_T=T,
        dwell=dwell,
        sensor_p=model.sensor_p,
        goal=model.goal,
        counts=counts,
        coder=dict(model.coder),
        raw={**model.raw, "ticks": ticks, "runs": runs},
    )


@dataclass(frozen=True, eq=False)
class ModelAdapter:
    """What a sequence needs to re-estimate and re-plan: the collection's model, the
    smoothing and planning settings, and K."""

    model: EstimatedModel
    estimate: EstimateConfig
    plan: PlanConfig
    every: int

    def __post_init__(self) -> None:
        if self.every < 1:
            raise InputError(f"a model adapter needs every >= 1, got {self.every}")
        if not np.any(self.model.counts):
            raise InputError(
                "re-estimating the model needs the collection's transition counts "
                "(dwell.npz from twolayer collect/estimate; a bare .POMDP has none)"
            )

    @property
    def support(self) -> NDArray[np.bool_]:
        """(A, S, S): the transitions the collection saw, the only ones counted."""
        return np.asarray(self.model.counts) > 0

    def fresh_counts(self) -> EventCounts:
        n_a, n_s = self.model.dwell.shape
        return EventCounts.zeros(int(n_a), int(n_s), self.support)

    def due(self, trial: int) -> bool:
        """Whether the model is re-estimated before trial ``trial`` (0-based)."""
        return trial > 0 and trial % self.every == 0

    def replan(self, events: EventCounts) -> tuple[EstimatedModel, AlphaVectorPolicy]:
        """The re-estimated model and the policy solved on its planning POMDP."""
        from twolayer.arch.plan import plan

        new = reestimate(self.model, events, self.estimate)
        return new, plan(new.pomdp, self.plan).policy
