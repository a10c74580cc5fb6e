"""The controller loop of the two-layer architecture, written once as a compiled kernel.

One tick (:func:`_tick_loop`), in order:

1. the low level turns the readings of the last tick into wheel commands: the hand-coded
   behaviour (:func:`twolayer.arch.behaviours.hand_command_nb`) or the active RL module's
   chosen action;
2. the simulator moves and senses (:func:`twolayer.sim.kernels.step`);
3. the coder turns the 8 new readings into an observation
   (:func:`~twolayer.arch.coder.encode_nb`);
4. the tracker updates the belief and gives the reward: the particle tracker
   (:func:`~twolayer.arch.particles.pf_step_nb`) or the event tracker
   (:func:`~twolayer.arch.tracker.tracker_step_nb`); with ``TrackerConfig.confirm_ticks``
   the reward for a change of the most-likely state waits until the new state has held
   that many ticks, and then goes to the module that was active when the old state was left
   (:func:`_confirmed_update_nb`);
5. the planner picks the behaviour of the next tick, ``actions[argmax_k α_k · b]``;
6. with the RL low level: the module that acted learns from (s, a, r, s') — only it —
   (:func:`~twolayer.rl.qlearning.q_update_nb`) when learning is on, then the module of the
   next tick chooses its action ε-greedily in s' (:func:`~twolayer.rl.qlearning.choose_nb`).

An episode ends when the true state is the goal (success) or after ``max_ticks`` ticks.
Before the first tick the robot senses its start pose, the tracker multiplies that
observation into the initial belief and the first behaviour (and RL action) is chosen.

The kernel takes its inputs as named records, one per part (:class:`SimArrays`,
:class:`CoderArgs`, :class:`HandArgs`, :class:`TrackerArrays`, :class:`ParticleArrays`,
:class:`PolicyArrays`, :class:`RLArrays`, :class:`LoopArgs`), each built by one helper
(``_tracker_arrays``, ``_particle_arrays``, ...); a part that is off (the particle tracker
with the event tracker, the RL modules with the hand-coded level) gets stand-ins of the same
types, so one compiled specialisation serves every configuration.

:func:`run_episode` runs the kernel to the end of the episode; :func:`controller_records` is
the same loop as a Python generator of :class:`ControllerRecord` s: it runs the same kernel,
asking it to return after every tick on which the most-likely state or the behaviour changed,
so the per-tick loop exists only once. The data-collection primitive (one hand-coded
behaviour until the true state changes) is :mod:`twolayer.arch.behaviour_run`.

Random streams as in :mod:`twolayer.arch.streams`.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from twolayer.arch.adapt import EventCounts
from twolayer.arch.behaviours import Behaviour, hand_command_nb, next_turned_nb
from twolayer.arch.coder import encode_nb, encode_nb_entry
from twolayer.arch.config import (
    CoderConfig,
    ControllerConfig,
    LowLevel,
    Replan,
    TrackerConfig,
    TrackerKind,
)
from twolayer.arch.observation_table import particle_map
from twolayer.arch.particles import (
    META_SIZE,
    PARAM_SIZE,
    init_particles,
    n_bins,
    pack_params,
    pf_step_nb,
    pf_step_nb_entry,
    stepped,
)
from twolayer.arch.streams import BLOCK, Streams, start_sim
from twolayer.arch.tracker import (
    TS_MOST_LIKELY,
    EventModel,
    SparseEvents,
    _argmax,
    observe_nb,
    sparse_events,
    tracker_arrays,
    tracker_state,
    tracker_step_nb,
)
from twolayer.errors import InputError
from twolayer.rl.discretise import discretise_nb, discretise_nb_entry
from twolayer.rl.qlearning import (
    TRACE_SIZE,
    QTables,
    choose_nb,
    choose_nb_entry,
    is_greedy_nb,
    q_trace_update_nb,
)
from twolayer.sim import World, kernels
from twolayer.sim._compiled import entry
from twolayer.sim.faults import Faults
from twolayer.sim.kernels import S_READ, S_STATE, S_WHEEL, S_X

__all__ = [
    "ControllerRecord",
    "EpisodeResult",
    "RecordKind",
    "controller_records",
    "run_episode",
]

# controller state ``cs`` (int64): behaviour, RL state row, RL action, ticks, hits, ticks
# since the behaviour's activation, the forward behaviour's odometry, overshoot ticks left,
# then the particle tracker's
_C_BEH, _C_QS, _C_QA, _C_TICKS, _C_HITS, _C_AGE, _C_TURNED, _C_OVER = 0, 1, 2, 3, 4, 5, 6, 7
# the particle tracker's pending ticks, their command and the last observation it used
_C_PEND, _C_PL, _C_PR, _C_PO = 8, 9, 10, 11
# the ticks with a reward, and those whose reward was right (+1 exactly when the true state
# is the expected next state of the behaviour and the last most-likely state)
_C_REWARDS, _C_RIGHT = 12, 13
# ticks since the most-likely state or the behaviour last changed (the tracker's dwell)
_C_SEG = 14
# the reward's confirmation (``TrackerConfig.confirm_ticks``): the confirmed most-likely
# state, the candidate that left it (-1: none) and the ticks it has held, the behaviour that
# was active when the confirmed state was left, and whether that module's last pair (state
# row, action, next row) waits for the reward in the stashed trace
_C_CONF, _C_CAND, _C_HELD, _C_PBEH = 15, 16, 17, 18
_C_STASH, _C_PS, _C_PA, _C_PSN = 19, 20, 21, 22
_C_SIZE = 23
# kernel status
_ST_BLOCK, _ST_EVENT, _ST_GOAL, _ST_TIMEOUT = 0, 1, 2, 3


class EpisodeResult(NamedTuple):
    """One episode (attempt) of the controller.

    The per-tick arrays are None unless the episode was run with ``record=True``; row t is
    the tick t + 1 (after its simulator step).
    """

    ticks: int
    """Ticks run."""
    reached_goal: bool
    """Whether the true state became the goal."""
    hits: int
    """Ticks on which the most-likely state was the true state."""
    start_state: int
    """The true state of the start pose."""
    final_state: int
    """The true state after the last tick."""
    rewarded: int = 0
    """Ticks on which the tracker gave a reward (±1)."""
    rewarded_right: int = 0
    """Of those, the ticks whose reward was right: +1 exactly when the true state was the
    expected next state of the active behaviour from the last most-likely state."""
    poses: np.ndarray | None = None
    """(T, 3): x [mm], y [mm], theta [rad]."""
    true_states: np.ndarray | None = None
    """(T,) int64."""
    most_likely: np.ndarray | None = None
    """(T,) int64: the tracker's most-likely state after the tick."""
    behaviours: np.ndarray | None = None
    """(T,) int64: the behaviour that was active during the tick."""
    actions: np.ndarray | None = None
    """(T,) int64: the RL action index used during the tick (−1 with the hand-coded level)."""
    rewards: np.ndarray | None = None
    """(T,) int64: the tracker's reward of the tick (−1, 0, +1)."""
    observations: np.ndarray | None = None
    """(T,) int64: the observation after the tick (0..15)."""
    particle_updates: int = 0
    """The particles the particle tracker stepped over the episode (each moved and weighed;
    its start's observation included): the tracker's work, the same on every machine
    (0 with the other trackers)."""

    @property
    def localisation(self) -> float:
        """Fraction of ticks whose most-likely state was the true state (0 if no tick)."""
        return self.hits / self.ticks if self.ticks else 0.0


class RecordKind(NamedTuple):
    """Why a :class:`ControllerRecord` was emitted (flags, several may hold)."""

    most_likely_changed: bool
    behaviour_changed: bool
    end: bool


class ControllerRecord(NamedTuple):
    """One event of the controller loop (see :func:`controller_records`)."""

    tick: int
    """Ticks run so far."""
    pose: tuple[float, float, float]
    """(x [mm], y [mm], theta [rad]) after the tick."""
    true_state: int
    most_likely: int
    behaviour: int
    """The behaviour active from the next tick on."""
    previous_behaviour: int
    """The behaviour that was active during this tick."""
    reward: int
    """The reward of this tick."""
    observation: int
    belief: np.ndarray
    """(S,) a copy of the belief."""
    kind: RecordKind
    reached_goal: bool


# ---- the kernel's inputs: named records (numba takes NamedTuples of arrays and scalars) ----


class SimArrays(NamedTuple):
    """The simulated robot (:mod:`twolayer.sim.kernels`)."""

    field: np.ndarray
    """(ny, nx) the occupancy grid's clearance field [mm] (``kernels.clearance_field``)."""
    model: np.ndarray
    """The packed fixed inputs of the robot (``kernels.pack_model``)."""
    state: np.ndarray
    """(STATE_SIZE,) the robot's state (pose, readings, true state), updated in place."""


class CoderArgs(NamedTuple):
    """The observation coder (:class:`~twolayer.arch.config.CoderConfig`)."""

    pairs: np.ndarray
    """(4, 2) int64: the two IR sensors of each pseudo-sensor."""
    combine: int
    """How a pair is combined (``CoderConfig.combine_code``)."""
    threshold: float
    """A pseudo-sensor's bit is 1 above this reading [raw IR units]."""


class HandArgs(NamedTuple):
    """The hand-coded low level and how long a behaviour runs past its state change."""

    params: np.ndarray
    """The hand-coded behaviours' packed settings (``HandCodedConfig.pack``)."""
    turn_ticks: int
    """Ticks of a quarter turn [ticks] (0 = turns are not quarter turns; 0 with RL)."""
    overshoot: int
    """Ticks a turn goes on after its state change [ticks] (0 = none)."""
    forward_overshoot: int
    """Ticks forward goes on after its state change [ticks] (0 = none)."""


class TrackerArrays(NamedTuple):
    """The event tracker (:func:`~twolayer.arch.tracker.tracker_step_nb`) and the belief,
    which the particle tracker writes too."""

    T: np.ndarray
    """(A, S, S) the event model's transitions."""
    hazard: np.ndarray
    """(A, S) per-tick probability of an event [1 / tick]."""
    hazard_on: np.ndarray
    """(A, S) all ones: the hazard at the end of a quarter turn."""
    hazard_off: np.ndarray
    """(A, S) all zeros: the hazard while a behaviour runs past its state change."""
    likelihood: np.ndarray
    """(16, S) the observation likelihood the tracker multiplies in."""
    expected: np.ndarray
    """(A, S) int64: the expected next state of each (behaviour, state)."""
    rule: int
    """The observation rule (``TrackerConfig.rule_code``)."""
    event_mass: float
    """Belief mass of an event the ``event`` rule waits for (``TrackerConfig.event_mass``)."""
    prune: float
    """Belief entries below this are set to 0 (``TrackerConfig.prune``)."""
    belief: np.ndarray
    """(S,) the belief, updated in place."""
    scratch: np.ndarray
    """(S,) work space."""
    ts: np.ndarray
    """(4,) the tracker's state (``TS_*`` offsets: most-likely state first)."""
    events: SparseEvents
    """T split into a floor and a sparse rest, for the prediction."""
    oracle: bool
    """Whether the belief is the true state (``TrackerKind.ORACLE``)."""
    confirm: int
    """Ticks a new most-likely state must hold before its reward (``confirm_ticks``)."""


class ParticleArrays(NamedTuple):
    """The particle tracker (:func:`~twolayer.arch.particles.pf_step_nb`); stand-ins of
    the same types when the event tracker is used."""

    on: bool
    """Whether the particle tracker is used (else the event tracker)."""
    pf: np.ndarray
    """(N, 4) the particles, updated in place."""
    meta: np.ndarray
    """(5,) the filter's running figures, updated in place."""
    seed: np.uint64
    """The filter's generator key."""
    table: np.ndarray
    """(headings, ny, nx, 4) uint8: the observation table (``ParticleMap.table``)."""
    params: np.ndarray
    """(PARAM_SIZE,) the filter's packed settings (``pack_params``)."""
    field: np.ndarray
    """The map's clearance field for the particles' collisions."""
    model: np.ndarray
    """The noise-free packed robot model for the particles' motion."""
    cells: np.ndarray
    """int32: the ring table for the particles' collisions (``ParticleMap.cells``)."""
    free: np.ndarray
    """(F, 2) free positions for re-injected particles [mm]."""
    scratch: np.ndarray
    """(N, 4) work space."""
    stamps: np.ndarray
    """(bins,) int64 work space of the histogram."""
    every: int
    """Most ticks batched into one particle update [ticks]."""


class PolicyArrays(NamedTuple):
    """The planner: ``actions[argmax_k α_k · b]``."""

    alpha_t: np.ndarray
    """(S, K) the alpha vectors, transposed."""
    actions: np.ndarray
    """(K,) int64: the behaviour of each vector."""
    acc: np.ndarray
    """(K,) work space."""
    every_tick: bool
    """Whether to choose on every tick (else on a change of the most-likely state)."""


class RLArrays(NamedTuple):
    """The RL low level (:mod:`twolayer.rl.qlearning`); stand-ins with the hand-coded one."""

    on: bool
    """Whether the RL modules act (else the hand-coded behaviours)."""
    q: np.ndarray
    """(3, states, actions) the modules' Q-tables, updated in place when ``learn``."""
    actions: np.ndarray
    """(actions, 2) int64: the wheel commands (left, right) of each action [speed units]."""
    edges: np.ndarray
    """The IR discretisation's bin edges [raw IR units]."""
    alpha: float
    """Learning rate."""
    gamma: float
    """Discount per tick."""
    epsilon: float
    """Exploration probability of the ε-greedy choice."""
    learn: bool
    """Whether the active module learns."""
    terminal_on_reward: bool
    """Whether a non-zero reward ends the module's return (no bootstrap)."""
    step_cost: float
    """The learner's reward on a tick without a planner reward (−step_cost)."""
    trace_decay: float
    """λ of the eligibility traces (0 = one-step Q-learning)."""
    consistent: bool
    """Whether a step within one table row bootstraps from the action taken."""
    tr_s: np.ndarray
    """(TRACE_SIZE,) int64: the states of the active module's trace."""
    tr_a: np.ndarray
    """(TRACE_SIZE,) int64: their actions."""
    tr_e: np.ndarray
    """(TRACE_SIZE,): their eligibilities."""
    tr_n: np.ndarray
    """(1,) int64: the live entries of the trace."""
    ps_s: np.ndarray
    """(TRACE_SIZE,) int64: the stashed trace's states (the module whose reward waits for
    its confirmation); ``ps_a``, ``ps_e``, ``ps_n`` as ``tr_*``."""
    ps_a: np.ndarray
    ps_e: np.ndarray
    ps_n: np.ndarray


class EventCountArrays(NamedTuple):
    """The tracker's own events, counted for the model's re-estimation
    (:mod:`twolayer.arch.adapt`); stand-ins when they are not counted.

    An event is a change of the most-likely state from s to s' while behaviour a is active;
    where ``support[a, s, s']`` holds, ``counts[a, s, s']`` and ``runs[a, s]`` grow by one and
    ``ticks[a, s]`` by the ticks since the most-likely state or the behaviour last changed
    (the dwell, as a collection run measures it from the behaviour's start); elsewhere
    ``dropped[0]`` grows by one."""

    on: bool
    """Whether the events are counted."""
    counts: np.ndarray
    """(A, S, S) int64 [behaviour, most-likely state, next most-likely state], in place."""
    ticks: np.ndarray
    """(A, S) int64: the dwell ticks of those events, in place."""
    runs: np.ndarray
    """(A, S) int64: the events counted per (behaviour, state), in place."""
    support: np.ndarray
    """(A, S, S) bool: the transitions that are counted."""
    dropped: np.ndarray
    """(1,) int64: the events outside the support, in place."""


class LoopArgs(NamedTuple):
    """The loop's counters and where an episode ends."""

    cs: np.ndarray
    """(_C_SIZE,) int64: the controller's state (``_C_*`` offsets), updated in place."""
    goal: int
    """The goal state: the episode succeeds when the true state becomes it."""
    max_ticks: int
    """The episode fails after this many ticks [ticks]."""


# ---- compiled kernels ----------------------------------------------------------------------


@njit(cache=True)
def _policy_nb(
    belief: np.ndarray, alpha_t: np.ndarray, actions: np.ndarray, acc: np.ndarray
) -> int:
    """``actions[argmax_k Σ_s belief[s] · alpha_t[s, k]]`` (first among equals); ``alpha_t`` is
    (S, K), ``acc`` (K,) work space."""
    k_n = alpha_t.shape[1]
    acc[:] = np.dot(belief, alpha_t)
    best = 0
    for k in range(1, k_n):
        if acc[k] > acc[best]:
            best = k
    return actions[best]


@njit(cache=True)
def _choose_nb(belief: np.ndarray, policy: PolicyArrays) -> int:
    """The planner's behaviour for ``belief``."""
    return _policy_nb(belief, policy.alpha_t, policy.actions, policy.acc)


@njit(cache=True)
def _confirmed_update_nb(
    rl: RLArrays, cs: np.ndarray, beh: int, qa: int, s_next: int, reward: int, stash: bool
) -> None:
    """The learning step of a tick when the planner's rewards wait for their confirmation.

    When the most-likely state has just left the confirmed one (``stash``), the active
    module's task ends: its trace and last pair (``cs[_C_QS]``, ``qa``) are stashed
    unchanged and the live trace is cut; otherwise the module learns from the step cost.
    A confirmed ``reward`` then updates the stashed trace's module (``cs[_C_PBEH]``) as the
    tick of the change would have (a cancelled change drops the stash)."""
    if stash:
        n = rl.tr_n[0]
        for i in range(n):
            rl.ps_s[i] = rl.tr_s[i]
            rl.ps_a[i] = rl.tr_a[i]
            rl.ps_e[i] = rl.tr_e[i]
        rl.ps_n[0] = n
        rl.tr_n[0] = 0
        cs[_C_STASH] = 1
        cs[_C_PS] = cs[_C_QS]
        cs[_C_PA] = qa
        cs[_C_PSN] = s_next
    else:
        q_trace_update_nb(
            rl.q[beh], cs[_C_QS], qa, -rl.step_cost, s_next, rl.alpha, rl.gamma,
            rl.trace_decay, False, rl.consistent, rl.tr_s, rl.tr_a, rl.tr_e, rl.tr_n,
        )  # fmt: skip
    if reward != 0 and cs[_C_STASH] == 1:
        q_trace_update_nb(
            rl.q[cs[_C_PBEH]], cs[_C_PS], cs[_C_PA], float(reward), cs[_C_PSN], rl.alpha,
            rl.gamma, rl.trace_decay, rl.terminal_on_reward, rl.consistent, rl.ps_s, rl.ps_a,
            rl.ps_e, rl.ps_n,
        )  # fmt: skip
        cs[_C_STASH] = 0


@njit(cache=True)
def _tick_loop(
    sim: SimArrays,
    coder: CoderArgs,
    hand: HandArgs,
    tracker: TrackerArrays,
    particles: ParticleArrays,
    policy: PolicyArrays,
    rl: RLArrays,
    events: EventCountArrays,
    loop: LoopArgs,
    rand: np.ndarray,
    ctl: np.ndarray,
    t0: int,
    stop_on_event: bool,
    record: bool,
    rec_int: np.ndarray,
    rec_pose: np.ndarray,
) -> tuple[int, int]:
    """Runs ticks on random rows t0, t0 + 1, ... of ``rand`` (the simulator's draws) and
    ``ctl`` (the controller's uniforms) until the block ends, the goal, max_ticks or (with
    ``stop_on_event``) an event; returns (next row, status). With ``record`` row ``tick`` of
    ``rec_int`` (T, 6) gets the true state, most likely state, behaviour, RL action, reward
    and observation, and of ``rec_pose`` (T, 3) the pose."""
    state = sim.state
    readings = state[S_READ : S_READ + 8]
    cs = loop.cs
    belief = tracker.belief
    ts = tracker.ts
    ev = tracker.events
    pf = particles
    t = t0
    while t < rand.shape[0]:
        beh = cs[_C_BEH]
        qa = cs[_C_QA]
        age = cs[_C_AGE]
        if rl.on:
            left = rl.actions[qa, 0]
            right = rl.actions[qa, 1]
        else:
            left, right = hand_command_nb(beh, readings, hand.params, age, cs[_C_TURNED])
            cs[_C_TURNED] = next_turned_nb(beh, readings, hand.params, cs[_C_TURNED], left, right)
        kernels.step(sim.field, sim.model, state, left, right, rand, t)
        o = encode_nb(readings, coder.pairs, coder.combine, coder.threshold)
        old_ml = int(ts[TS_MOST_LIKELY])
        macro = hand.turn_ticks > 0 and beh != 0 and not rl.on
        over = cs[_C_OVER]
        age += 1
        if pf.on:
            # the particles move by the wheel encoders' speeds (the commands after any motor
            # fault), in batches of ticks with one speed pair (see particles.py): a new pair
            # first updates them by the pending ticks of the old one
            wl = int(state[S_WHEEL])
            wr = int(state[S_WHEEL + 1])
            pend = cs[_C_PEND]
            key = 2 * cs[_C_TICKS] + 2
            if pend > 0 and (wl != cs[_C_PL] or wr != cs[_C_PR]):
                pf_step_nb(
                    pf.pf, pf.meta, pf.seed, key, cs[_C_PL], cs[_C_PR], pend, cs[_C_PO],
                    pf.table, pf.params, pf.field, pf.model, pf.cells, pf.free, pf.scratch,
                    pf.stamps, belief,
                )  # fmt: skip
                pend = 0
            cs[_C_PL] = wl
            cs[_C_PR] = wr
            pend += 1
            if pend >= pf.every or o != cs[_C_PO]:
                pf_step_nb(
                    pf.pf, pf.meta, pf.seed, key + 1, wl, wr, pend, o, pf.table,
                    pf.params, pf.field, pf.model, pf.cells, pf.free, pf.scratch, pf.stamps,
                    belief,
                )  # fmt: skip
                pend = 0
            cs[_C_PEND] = pend
            cs[_C_PO] = o
            ml = _argmax(belief)
            ts[TS_MOST_LIKELY] = ml
            reward = 0 if ml == old_ml else (1 if ml == tracker.expected[beh, old_ml] else -1)
        elif tracker.oracle:
            ml = int(state[S_STATE])
            if 0 <= old_ml < belief.shape[0]:
                belief[old_ml] = 0.0
            belief[ml] = 1.0
            ts[TS_MOST_LIKELY] = ml
            reward = 0 if ml == old_ml else (1 if ml == tracker.expected[beh, old_ml] else -1)
        elif macro and age < hand.turn_ticks:
            reward = 0  # inside a quarter turn: one event at its end, no observation
        else:
            h = tracker.hazard_on if macro else (tracker.hazard_off if over > 0 else tracker.hazard)
            reward = tracker_step_nb(
                belief, tracker.scratch, tracker.T, h, tracker.likelihood, tracker.expected, beh,
                o, tracker.rule, tracker.event_mass, tracker.prune, ts, ev.floor, ev.start,
                ev.cols, ev.value,
            )  # fmt: skip
        ml = int(ts[TS_MOST_LIKELY])
        true_state = int(state[S_STATE])
        if ml == true_state:
            cs[_C_HITS] += 1
        rew_beh = beh
        rew_from = old_ml
        stash = False
        if tracker.confirm > 0:
            # the reward waits until the new most-likely state has held confirm ticks
            reward = 0
            conf = cs[_C_CONF]
            if ml == conf:
                cs[_C_CAND] = -1  # back in the confirmed state: the change is cancelled
                cs[_C_STASH] = 0
            else:
                if ml != old_ml:
                    if cs[_C_CAND] < 0:
                        cs[_C_PBEH] = beh  # the confirmed state is left under this behaviour
                        stash = rl.on and rl.learn
                    cs[_C_CAND] = ml
                    cs[_C_HELD] = 0
                else:
                    cs[_C_HELD] += 1
                if cs[_C_HELD] >= tracker.confirm:
                    rew_beh = cs[_C_PBEH]
                    rew_from = conf
                    reward = 1 if ml == tracker.expected[rew_beh, conf] else -1
                    cs[_C_CONF] = ml
                    cs[_C_CAND] = -1
        if reward != 0:
            cs[_C_REWARDS] += 1
            if (reward == 1) == (true_state == tracker.expected[rew_beh, rew_from]):
                cs[_C_RIGHT] += 1
        run_on = hand.forward_overshoot if beh == 0 else hand.overshoot
        if macro:
            if age >= hand.turn_ticks:
                new_beh = _choose_nb(belief, policy)
                age = 0
            else:
                new_beh = beh
        elif over > 0:
            cs[_C_OVER] = over - 1
            if over == 1:
                new_beh = _choose_nb(belief, policy)
                age = 0
            else:
                new_beh = beh
        elif ml != old_ml and run_on > 0:
            # the behaviour goes on past the state change
            cs[_C_OVER] = run_on
            new_beh = beh
        elif policy.every_tick or ml != old_ml:
            new_beh = _choose_nb(belief, policy)
        else:
            new_beh = beh
        if new_beh != beh:
            age = 0
            cs[_C_TURNED] = 0
        cs[_C_AGE] = age
        seg = cs[_C_SEG] + 1
        if ml != old_ml:
            if events.on and 0 <= old_ml < events.runs.shape[1]:
                if events.support[beh, old_ml, ml]:
                    events.counts[beh, old_ml, ml] += 1
                    events.runs[beh, old_ml] += 1
                    events.ticks[beh, old_ml] += seg
                else:
                    events.dropped[0] += 1
            seg = 0
        elif new_beh != beh:
            seg = 0
        cs[_C_SEG] = seg
        if rl.on:
            s_next = discretise_nb(readings, rl.edges)
            if tracker.confirm > 0 and rl.learn:
                _confirmed_update_nb(rl, cs, beh, qa, s_next, reward, stash)
            elif rl.learn:
                q_trace_update_nb(
                    rl.q[beh],
                    cs[_C_QS],
                    qa,
                    float(reward) if reward != 0 else -rl.step_cost,
                    s_next,
                    rl.alpha,
                    rl.gamma,
                    rl.trace_decay,
                    rl.terminal_on_reward and reward != 0,
                    rl.consistent,
                    rl.tr_s,
                    rl.tr_a,
                    rl.tr_e,
                    rl.tr_n,
                )
            cs[_C_QS] = s_next
            cs[_C_QA] = choose_nb(rl.q[new_beh, s_next], ctl[t], rl.epsilon)
            if new_beh != beh or not is_greedy_nb(rl.q[new_beh, s_next], cs[_C_QA]):
                # the next module starts a task of its own; an exploratory action ends the
                # trace (Watkins's Q(λ): the earlier pairs' return no longer follows)
                rl.tr_n[0] = 0
        cs[_C_BEH] = new_beh
        tick = cs[_C_TICKS]
        if record:
            rec_int[tick, 0] = true_state
            rec_int[tick, 1] = ml
            rec_int[tick, 2] = beh
            rec_int[tick, 3] = qa if rl.on else -1
            rec_int[tick, 4] = reward
            rec_int[tick, 5] = o
            for i in range(3):
                rec_pose[tick, i] = state[S_X + i]
        cs[_C_TICKS] = tick + 1
        t += 1
        if true_state == loop.goal:
            return t, _ST_GOAL
        if tick + 1 >= loop.max_ticks:
            return t, _ST_TIMEOUT
        if stop_on_event and (ml != old_ml or new_beh != beh):
            return t, _ST_EVENT
    return t, _ST_BLOCK


# ---- Python side ---------------------------------------------------------------------------


_EVENT_CACHE: dict[int, tuple[EventModel, TrackerConfig, tuple]] = {}


def _event_arrays(
    event_model: EventModel, tracker: TrackerConfig
) -> tuple[np.ndarray, np.ndarray, SparseEvents]:
    """(hazard, likelihood, sparse events) of an event model under a tracker configuration,
    cached per model (by identity; the cache holds the model, so an id is never reused)."""
    hit = _EVENT_CACHE.get(id(event_model))
    if hit is not None and hit[0] is event_model and hit[1] == tracker:
        return hit[2]
    hazard, likelihood = tracker_arrays(event_model, tracker)
    arrays = (hazard, likelihood, sparse_events(event_model.T))
    if len(_EVENT_CACHE) >= 16:
        _EVENT_CACHE.clear()
    _EVENT_CACHE[id(event_model)] = (event_model, tracker, arrays)
    return arrays


def _policy_arrays(
    vectors: np.ndarray, actions: np.ndarray, n_states: int, n_actions: int
) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(vectors, dtype=float)
    a = np.asarray(actions).astype(np.int64, copy=False).ravel()
    if v.ndim != 2 or v.shape[1] != n_states or v.shape[0] < 1:
        raise InputError(f"policy vectors must have shape (K, {n_states}), got {v.shape}")
    if a.shape != (v.shape[0],):
        raise InputError(f"policy actions must have shape ({v.shape[0]},), got {a.shape}")
    if np.any((a < 0) | (a >= n_actions)):
        raise InputError(f"policy actions must be in 0..{n_actions - 1}")
    if not np.all(np.isfinite(v)):
        raise InputError("policy vectors hold a value that is not finite")
    return np.ascontiguousarray(v.T), np.ascontiguousarray(a)


@dataclass
class _Episode:
    """The kernel's inputs for one episode and the calls that advance it."""

    sim: SimArrays
    coder: CoderArgs
    hand: HandArgs
    tracker: TrackerArrays
    particles: ParticleArrays
    policy: PolicyArrays
    rl: RLArrays
    events: EventCountArrays
    loop: LoopArgs
    streams: Streams
    rec_int: np.ndarray
    rec_pose: np.ndarray
    start_state: int
    finished: bool = False
    reached: bool = False

    @property
    def cs(self) -> np.ndarray:
        """The controller's state (``_C_*`` offsets)."""
        return self.loop.cs

    @property
    def ts(self) -> np.ndarray:
        """The tracker's state (``TS_*`` offsets)."""
        return self.tracker.ts

    @property
    def belief(self) -> np.ndarray:
        """(S,) the belief."""
        return self.tracker.belief

    @property
    def state(self) -> np.ndarray:
        """(STATE_SIZE,) the robot's state."""
        return self.sim.state

    def advance(self, stop_on_event: bool, record: bool) -> int:
        """Runs the kernel until an event (when asked) or the end; returns the status."""
        while True:
            self.streams.ensure()
            s = self.streams
            t, status = _tick_loop_entry(
                self.sim,
                self.coder,
                self.hand,
                self.tracker,
                self.particles,
                self.policy,
                self.rl,
                self.events,
                self.loop,
                s.rand,
                s.ctl,
                s.t,
                stop_on_event,
                record,
                self.rec_int,
                self.rec_pose,
            )
            s.t = t
            if status != _ST_BLOCK:
                if status in (_ST_GOAL, _ST_TIMEOUT):
                    self.finished = True
                    self.reached = status == _ST_GOAL
                return status


def _coder_args(coder: CoderConfig) -> CoderArgs:
    return CoderArgs(coder.pair_array(), coder.combine_code, float(coder.threshold))


def _hand_args(config: ControllerConfig, use_rl: bool) -> HandArgs:
    """The hand-coded settings; with the RL low level no quarter turns, and the run-on
    ticks only with ``config.rl_run_on``."""
    hand = config.hand
    run_on = not use_rl or config.rl_run_on
    return HandArgs(
        hand.pack(),
        0 if use_rl else int(hand.turn_ticks),
        int(hand.turn_overshoot) if run_on else 0,
        int(hand.forward_overshoot) if run_on else 0,
    )


def _start_belief(
    config: ControllerConfig, n_s: int, start_state: int, initial_belief: np.ndarray | None
) -> np.ndarray:
    """(S,) the belief before the first observation: ``initial_belief`` normalised, or
    ``config.start_confidence`` on the start pose's true state and the rest spread evenly
    (uniform when the confidence is 0 or the start is off the state grid)."""
    if initial_belief is None:
        c = float(config.start_confidence)
        if c > 0.0 and 0 <= start_state < n_s:
            belief = np.full(n_s, (1.0 - c) / (n_s - 1))
            belief[start_state] = c
        else:
            belief = np.full(n_s, 1.0 / n_s)
        return belief
    belief = np.array(initial_belief, dtype=float)
    if belief.shape != (n_s,) or np.any(belief < 0) or not belief.sum() > 0:
        raise InputError(f"the initial belief must be {n_s} non-negative numbers, sum > 0")
    belief /= belief.sum()
    return belief


def _tracker_arrays(
    event_model: EventModel, tracker: TrackerConfig, belief: np.ndarray
) -> TrackerArrays:
    hazard, likelihood, events = _event_arrays(event_model, tracker)
    return TrackerArrays(
        T=event_model.T,
        hazard=hazard,
        hazard_on=np.ones_like(hazard),
        hazard_off=np.zeros_like(hazard),
        likelihood=likelihood,
        expected=event_model.expected,
        rule=tracker.rule_code,
        event_mass=float(tracker.event_mass),
        prune=float(tracker.prune),
        belief=belief,
        scratch=np.empty(belief.shape[0]),
        ts=tracker_state(),
        events=events,
        oracle=tracker.kind == TrackerKind.ORACLE,
        confirm=int(tracker.confirm_ticks),
    )


def _particle_arrays(
    world: World,
    config: ControllerConfig,
    sim: SimArrays,
    belief: np.ndarray,
    seed: np.uint64,
    goal: int,
) -> ParticleArrays:
    """The particle tracker's arrays, its particles drawn from ``belief``, no particle kept
    in the ``goal`` state (the episode would have ended); with the event tracker, stand-ins
    of the same types (the kernel is compiled once for both)."""
    tc = config.tracker
    if tc.kind == TrackerKind.PARTICLES:
        pm = particle_map(world, config.coder, noise=config.noise)
        pf = init_particles(pm, belief, tc.particles, int(seed))
        return ParticleArrays(
            on=True,
            pf=pf[0],
            meta=pf[1],
            seed=seed,
            table=pm.table,
            params=pack_params(pm, tc, goal),
            field=pm.field,
            model=pm.model,
            cells=pm.cells,
            free=pm.free_xy,
            scratch=np.zeros_like(pf[0]),
            stamps=np.zeros(n_bins(pm), dtype=np.int64),
            every=int(tc.update_ticks),
        )
    return ParticleArrays(
        on=False,
        pf=np.zeros((1, 4)),
        meta=np.zeros(META_SIZE),
        seed=seed,
        table=np.zeros((1, 1, 1, 4), dtype=np.uint8),
        params=np.zeros(PARAM_SIZE),
        field=sim.field,
        model=sim.model,
        cells=np.zeros(1, dtype=np.int32),
        free=np.zeros((1, 2)),
        scratch=np.zeros((1, 4)),
        stamps=np.zeros(1, dtype=np.int64),
        every=int(tc.update_ticks),
    )


def _observe_start(
    tracker: TrackerArrays,
    particles: ParticleArrays,
    o0: int,
    seed: np.uint64,
    start_state: int,
) -> None:
    """Multiplies the start pose's observation ``o0`` into the belief (through the particles
    with the particle tracker; the oracle puts all of it on ``start_state``) and sets the
    most-likely state."""
    if tracker.oracle and 0 <= start_state < tracker.belief.shape[0]:
        tracker.belief[:] = 0.0
        tracker.belief[start_state] = 1.0
    elif particles.on:
        p = particles
        pf_step_nb_entry(
            p.pf, p.meta, seed, 1, 0, 0, 1, o0, p.table, p.params, p.field, p.model, p.cells,
            p.free, p.scratch, p.stamps, tracker.belief,
        )  # fmt: skip
    else:
        observe_nb(tracker.belief, tracker.likelihood, o0, tracker.ts)
    tracker.ts[TS_MOST_LIKELY] = int(np.argmax(tracker.belief))


def _rl_arrays(q_tables: QTables | None, learn: bool) -> RLArrays:
    """The RL modules' tables and settings (their own ``config``); stand-ins when None."""
    if q_tables is None:
        return RLArrays(
            on=False,
            q=np.zeros((1, 1, 1)),
            actions=np.zeros((1, 2), dtype=np.int64),
            edges=np.zeros(1),
            alpha=0.0,
            gamma=0.0,
            epsilon=0.0,
            learn=bool(learn),
            terminal_on_reward=False,
            step_cost=0.0,
            trace_decay=0.0,
            consistent=False,
            tr_s=np.zeros(1, dtype=np.int64),
            tr_a=np.zeros(1, dtype=np.int64),
            tr_e=np.zeros(1),
            tr_n=np.zeros(1, dtype=np.int64),
            ps_s=np.zeros(1, dtype=np.int64),
            ps_a=np.zeros(1, dtype=np.int64),
            ps_e=np.zeros(1),
            ps_n=np.zeros(1, dtype=np.int64),
        )
    qc = q_tables.config
    return RLArrays(
        on=True,
        q=q_tables.q,
        actions=qc.action_array(),
        edges=qc.edge_array(),
        alpha=float(qc.alpha),
        gamma=float(qc.gamma),
        epsilon=float(qc.epsilon),
        learn=bool(learn),
        terminal_on_reward=bool(qc.terminal_on_reward),
        step_cost=float(qc.step_cost),
        trace_decay=float(qc.trace_decay),
        consistent=bool(qc.consistent),
        tr_s=np.zeros(TRACE_SIZE, dtype=np.int64),
        tr_a=np.zeros(TRACE_SIZE, dtype=np.int64),
        tr_e=np.zeros(TRACE_SIZE),
        tr_n=np.zeros(1, dtype=np.int64),
        ps_s=np.zeros(TRACE_SIZE, dtype=np.int64),
        ps_a=np.zeros(TRACE_SIZE, dtype=np.int64),
        ps_e=np.zeros(TRACE_SIZE),
        ps_n=np.zeros(1, dtype=np.int64),
    )


def _event_count_arrays(counts: EventCounts | None) -> EventCountArrays:
    """The kernel's view of ``counts`` (stand-ins when None)."""
    if counts is None:
        return EventCountArrays(
            False,
            np.zeros((1, 1, 1), dtype=np.int64),
            np.zeros((1, 1), dtype=np.int64),
            np.zeros((1, 1), dtype=np.int64),
            np.zeros((1, 1, 1), dtype=np.bool_),
            np.zeros(1, dtype=np.int64),
        )
    assert counts.support is not None and counts.dropped is not None  # set by __post_init__
    return EventCountArrays(
        True, counts.counts, counts.ticks, counts.runs, counts.support, counts.dropped
    )


def _make_episode(
    world: World,
    faults: Faults | None,
    event_model: EventModel,
    policy_vectors: np.ndarray,
    policy_actions: np.ndarray,
    low_level: str,
    q_tables: QTables | None,
    config: ControllerConfig | None,
    start_pose: tuple[float, float, float],
    max_ticks: int | None,
    rng: np.random.Generator,
    learn: bool,
    record: bool,
    initial_belief: np.ndarray | None,
    event_counts: EventCounts | None = None,
) -> _Episode:
    config = ControllerConfig() if config is None else config
    try:
        use_rl = LowLevel(low_level) == LowLevel.RL
    except ValueError:
        raise InputError(f"low_level must be 'hand' or 'rl', got {low_level!r}") from None
    if use_rl and q_tables is None:
        raise InputError("the RL low level needs Q-tables")
    n_s = event_model.n_states
    if n_s != world.n_states:
        raise InputError(f"the event model has {n_s} states but the map has {world.n_states}")
    if event_model.n_actions != len(Behaviour):
        raise InputError(f"the event model must have {len(Behaviour)} actions")
    if event_counts is not None and event_counts.shape != (event_model.n_actions, n_s):
        raise InputError(
            f"the event counts are for {event_counts.shape} (actions, states), the model has "
            f"{(event_model.n_actions, n_s)}"
        )
    alpha_t, p_actions = _policy_arrays(policy_vectors, policy_actions, n_s, len(Behaviour))
    max_ticks = config.max_ticks if max_ticks is None else int(max_ticks)
    if max_ticks < 1:
        raise InputError(f"max_ticks must be >= 1, got {max_ticks}")
    streams = Streams(rng, min(BLOCK, max_ticks + 1))
    sim = SimArrays(*start_sim(world, faults, config.noise, start_pose, streams))
    start_state = int(sim.state[S_STATE])
    coder = _coder_args(config.coder)
    readings = sim.state[S_READ : S_READ + 8]
    belief = _start_belief(config, n_s, start_state, initial_belief)
    o0 = encode_nb_entry(readings, coder.pairs, coder.combine, coder.threshold)
    tracker = _tracker_arrays(event_model, config.tracker, belief)
    particles = _particle_arrays(world, config, sim, belief, streams.pf_seed, int(event_model.goal))
    _observe_start(tracker, particles, o0, streams.pf_seed, start_state)
    policy = PolicyArrays(
        alpha_t, p_actions, np.empty(alpha_t.shape[1]), config.replan == Replan.TICK
    )
    beh0 = _choose_nb_entry(belief, policy)
    rl = _rl_arrays(q_tables if use_rl else None, learn)
    cs = np.zeros(_C_SIZE, dtype=np.int64)
    cs[_C_BEH] = beh0
    cs[_C_PO] = o0
    cs[_C_CONF] = int(tracker.ts[TS_MOST_LIKELY])
    cs[_C_CAND] = -1
    cs[_C_PBEH] = -1
    if rl.on:
        cs[_C_QS] = discretise_nb_entry(readings, rl.edges)
        cs[_C_QA] = choose_nb_entry(rl.q[beh0, cs[_C_QS]], streams.first, rl.epsilon)
    n_rec = max_ticks if record else 1
    return _Episode(
        sim=sim,
        coder=coder,
        hand=_hand_args(config, use_rl),
        tracker=tracker,
        particles=particles,
        policy=policy,
        rl=rl,
        events=_event_count_arrays(event_counts),
        loop=LoopArgs(cs, int(event_model.goal), max_ticks),
        streams=streams,
        rec_int=np.zeros((n_rec, 6), dtype=np.int64),
        rec_pose=np.zeros((n_rec, 3)),
        start_state=start_state,
        reached=start_state == int(event_model.goal),
        finished=start_state == int(event_model.goal),
    )


def run_episode(
    world: World,
    faults: Faults | None,
    event_model: EventModel,
    policy_vectors: np.ndarray,
    policy_actions: np.ndarray,
    low_level: str,
    q_tables: QTables | None,
    config: ControllerConfig | None = None,
    *,
    start_pose: tuple[float, float, float],
    rng: np.random.Generator,
    max_ticks: int | None = None,
    learn: bool = True,
    record: bool = False,
    initial_belief: np.ndarray | None = None,
    event_counts: EventCounts | None = None,
) -> EpisodeResult:
    """One episode of the two-layer controller, from ``start_pose`` until the true state is
    the goal or ``max_ticks`` (default ``config.max_ticks``) ticks.

    Args:
        world: the map.
        faults: the robot's faults (None = none).
        event_model: the tracker's model (its ``goal`` ends the episode).
        policy_vectors: (K, S) alpha vectors of the planner's policy.
        policy_actions: (K,) the behaviour (0 forward, 1 left, 2 right) of each vector.
        low_level: :class:`~twolayer.arch.config.LowLevel` (``"hand"``: the hand-coded
            behaviours, ``"rl"``: the Q-learning modules).
        q_tables: the modules' tables (RL only); updated in place when ``learn``. Their own
            ``config`` (actions, bins, α, γ, ε) is used.
        config: coder, hand-coded, tracker and noise settings (default
            ``ControllerConfig()``).
        start_pose: (x [mm], y [mm], theta [rad]).
        rng: the source of all randomness (module docstring).
        learn: whether the RL modules learn.
        record: whether to return the per-tick arrays.
        initial_belief: (S,) the tracker's start belief before the first observation
            (default: ``config.start_confidence`` on the start pose's true state, the rest
            spread evenly).
        event_counts: when given, the tracker's events of the episode are added to it
            (:class:`EventCountArrays`; :mod:`twolayer.arch.adapt`).

    Raises:
        InputError: inconsistent inputs (shapes, a pose in an obstacle, an unknown low level).
    """
    ep = _make_episode(
        world,
        faults,
        event_model,
        policy_vectors,
        policy_actions,
        low_level,
        q_tables,
        config,
        start_pose,
        max_ticks,
        rng,
        learn,
        record,
        initial_belief,
        event_counts,
    )
    if not ep.finished:
        ep.advance(False, record)
    n = int(ep.cs[_C_TICKS])
    final = int(ep.state[S_STATE])
    rec: dict[str, np.ndarray | None] = {}
    if record:
        r = ep.rec_int[:n]
        rec = {
            "poses": ep.rec_pose[:n].copy(),
            "true_states": r[:, 0].copy(),
            "most_likely": r[:, 1].copy(),
            "behaviours": r[:, 2].copy(),
            "actions": r[:, 3].copy(),
            "rewards": r[:, 4].copy(),
            "observations": r[:, 5].copy(),
        }
    return EpisodeResult(
        ticks=n,
        reached_goal=ep.reached,
        hits=int(ep.cs[_C_HITS]),
        start_state=ep.start_state,
        final_state=final,
        rewarded=int(ep.cs[_C_REWARDS]),
        rewarded_right=int(ep.cs[_C_RIGHT]),
        **rec,
        particle_updates=stepped(ep.particles.meta),  # the stand-in's stays 0
    )


def controller_records(
    world: World,
    faults: Faults | None,
    event_model: EventModel,
    policy_vectors: np.ndarray,
    policy_actions: np.ndarray,
    low_level: str,
    q_tables: QTables | None,
    config: ControllerConfig | None = None,
    *,
    start_pose: tuple[float, float, float],
    rng: np.random.Generator,
    max_ticks: int | None = None,
    learn: bool = True,
    initial_belief: np.ndarray | None = None,
) -> Iterator[ControllerRecord]:
    """The loop of :func:`run_episode` (same arguments, same ticks for the same seed) as a
    generator: one :class:`ControllerRecord` per tick on which the most-likely state or the
    behaviour changed, and one at the end (success or ``max_ticks``)."""
    ep = _make_episode(
        world,
        faults,
        event_model,
        policy_vectors,
        policy_actions,
        low_level,
        q_tables,
        config,
        start_pose,
        max_ticks,
        rng,
        learn,
        True,
        initial_belief,
    )
    last_ml = int(ep.ts[TS_MOST_LIKELY])
    last_beh = int(ep.cs[_C_BEH])
    if ep.finished:
        return
    while not ep.finished:
        ep.advance(True, True)
        tick = int(ep.cs[_C_TICKS])
        row = ep.rec_int[tick - 1]
        ml = int(row[1])
        beh = int(ep.cs[_C_BEH])
        yield ControllerRecord(
            tick=tick,
            pose=(float(ep.state[0]), float(ep.state[1]), float(ep.state[2])),
            true_state=int(row[0]),
            most_likely=ml,
            behaviour=beh,
            previous_behaviour=int(row[2]),
            reward=int(row[4]),
            observation=int(row[5]),
            belief=ep.belief.copy(),
            kind=RecordKind(ml != last_ml, beh != last_beh, ep.finished),
            reached_goal=ep.reached,
        )
        last_ml, last_beh = ml, beh


# The Python callers of these kernels call them through their entries (numba's dispatcher, or
# the module compiled ahead of time by `twolayer compile`: twolayer/sim/_compiled.py).
_choose_nb_entry = entry(_choose_nb)
_tick_loop_entry = entry(_tick_loop)
