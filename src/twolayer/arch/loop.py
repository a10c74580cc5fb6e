"""The controller loop of the two-layer architecture, written once as a compiled kernel.

One tick (:func:`_tick_loop`), in order:

1. the low level turns the readings of the last tick into wheel commands: the hand-coded
   behaviour (:func:`twolayer.arch.behaviours.hand_command_nb`) or the active RL module's
   chosen action;
2. the simulator moves and senses (:func:`twolayer.sim.kernels.step`);
3. the coder turns the 8 new readings into an observation
   (:func:`~twolayer.arch.coder.encode_nb`);
4. the tracker updates the belief and gives the reward
   (:func:`~twolayer.arch.tracker.tracker_step_nb`);
5. the planner picks the behaviour of the next tick, ``policy_actions[argmax_k α_k · b]``;
6. with the RL low level: the module that acted learns from (s, a, r, s') — only it —
   (:func:`~twolayer.rl.qlearning.q_update_nb`) when learning is on, then the module of the
   next tick chooses its action ε-greedily in s' (:func:`~twolayer.rl.qlearning.choose_nb`).

An episode ends when the true state is the goal (success) or after ``max_ticks`` ticks.
Before the first tick the robot senses its start pose, the tracker multiplies that
observation into the initial belief and the first behaviour (and RL action) is chosen.

:func:`run_episode` runs the kernel to the end of the episode; :func:`controller_records` is
the same loop as a Python generator of :class:`ControllerRecord` s: it runs the same kernel,
asking it to return after every tick on which the most-likely state or the behaviour changed,
so the per-tick loop exists only once. :func:`run_behaviour` is the data-collection primitive
(one hand-coded behaviour until the true state changes), also compiled.

Random streams. The generator passed in is split with ``rng.spawn(3)`` into: the simulator's
uniforms (13 per tick) and standard normals (8 per tick), laid out as in
:mod:`twolayer.sim.kernels` (the start pose's sensing takes the first row), and the
controller's uniforms (one per ε-greedy choice: the first choice, then one per tick, drawn
whether or not the RL low level is on). Each stream is drawn in order in blocks, so the result
depends only on the seed, never on the block size.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from twolayer.arch.behaviours import Behaviour, hand_command_nb, next_turned_nb
from twolayer.arch.coder import N_PSEUDO, bits_nb, encode_nb
from twolayer.arch.config import CoderConfig, ControllerConfig, HandCodedConfig, TrackerConfig
from twolayer.arch.particles import (
    PARAM_SIZE,
    init_particles,
    n_bins,
    pack_params,
    particle_map,
    pf_step_nb,
)
from twolayer.arch.tracker import (
    TS_MOST_LIKELY,
    EventModel,
    _argmax,
    observe_nb,
    sparse_events,
    tracker_arrays,
    tracker_step_nb,
)
from twolayer.errors import InputError
from twolayer.rl.discretise import discretise_nb
from twolayer.rl.qlearning import QTables, choose_nb, q_update_nb
from twolayer.sim import World, kernels
from twolayer.sim.faults import Faults, actuator_table, range_scale, sensor_table
from twolayer.sim.kernels import S_READ, S_STATE, S_X, STATE_SIZE
from twolayer.sim.robot import RING_DIRECTIONS, RING_RADIUS_MM, probe_table

__all__ = [
    "BehaviourRun",
    "ControllerRecord",
    "EpisodeResult",
    "RecordKind",
    "controller_records",
    "run_behaviour",
    "run_episode",
]

_BLOCK = 1024
"""Most rows of random draws per block (any value gives the same result)."""

# controller state ``cs`` (int64): behaviour, RL state row, RL action, ticks, hits, ticks
# since the behaviour's activation, the forward behaviour's odometry, overshoot ticks left,
# then the particle tracker's
_C_BEH, _C_QS, _C_QA, _C_TICKS, _C_HITS, _C_AGE, _C_TURNED, _C_OVER = 0, 1, 2, 3, 4, 5, 6, 7
# the particle tracker's pending ticks, their command and the last observation it used
_C_PEND, _C_PL, _C_PR, _C_PO = 8, 9, 10, 11
_C_SIZE = 12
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


class BehaviourRun(NamedTuple):
    """One hand-coded behaviour run until the true state changed or the timeout."""

    ticks: int
    start_state: int
    """The true state of the start pose."""
    end_state: int
    """The true state after the last tick (= start_state when timed out)."""
    timed_out: bool
    bits: np.ndarray
    """(T, 4) uint8: the pseudo-sensor bits after each tick (the last row is seen from the
    end state when the state changed)."""
    states: np.ndarray
    """(T,) int64: the true state after each tick."""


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
def _tick_loop(
    field: np.ndarray,
    model: np.ndarray,
    sim: np.ndarray,
    rand: np.ndarray,
    ctl: np.ndarray,
    t0: int,
    pairs: np.ndarray,
    combine: int,
    threshold: float,
    hand: np.ndarray,
    turn_ticks: int,
    overshoot: int,
    forward_overshoot: int,
    T: np.ndarray,
    hazard: np.ndarray,
    hazard_on: np.ndarray,
    hazard_off: np.ndarray,
    likelihood: np.ndarray,
    expected: np.ndarray,
    rule: int,
    event_mass: float,
    prune: float,
    belief: np.ndarray,
    scratch: np.ndarray,
    ts: np.ndarray,
    floor: np.ndarray,
    start: np.ndarray,
    index: np.ndarray,
    value: np.ndarray,
    pf_on: bool,
    pf: np.ndarray,
    pf_meta: np.ndarray,
    pf_seed: np.uint64,
    pf_table: np.ndarray,
    pf_params: np.ndarray,
    pf_field: np.ndarray,
    pf_model: np.ndarray,
    pf_free: np.ndarray,
    pf_scratch: np.ndarray,
    pf_stamps: np.ndarray,
    pf_every: int,
    alpha_t: np.ndarray,
    policy_actions: np.ndarray,
    acc: np.ndarray,
    use_rl: bool,
    q: np.ndarray,
    q_actions: np.ndarray,
    edges: np.ndarray,
    q_alpha: float,
    q_gamma: float,
    q_epsilon: float,
    learn: bool,
    terminal_on_reward: bool,
    cs: np.ndarray,
    goal: int,
    max_ticks: int,
    replan_every_tick: bool,
    stop_on_event: bool,
    record: bool,
    rec_int: np.ndarray,
    rec_pose: np.ndarray,
) -> tuple[int, int]:
    """Runs ticks on random rows t0, t0 + 1, ... until the block ends, the goal, max_ticks or
    (with ``stop_on_event``) an event; returns (next row, status). ``rec_int`` is (T, 6):
    true state, most likely, behaviour, RL action, reward, observation."""
    readings = sim[S_READ : S_READ + 8]
    t = t0
    while t < rand.shape[0]:
        beh = cs[_C_BEH]
        qa = cs[_C_QA]
        age = cs[_C_AGE]
        if use_rl:
            left = q_actions[qa, 0]
            right = q_actions[qa, 1]
        else:
            left, right = hand_command_nb(beh, readings, hand, age, cs[_C_TURNED])
            cs[_C_TURNED] = next_turned_nb(beh, readings, hand, cs[_C_TURNED], left, right)
        kernels.step(field, model, sim, left, right, rand, t)
        o = encode_nb(readings, pairs, combine, threshold)
        old_ml = int(ts[TS_MOST_LIKELY])
        macro = turn_ticks > 0 and beh != 0 and not use_rl
        over = cs[_C_OVER]
        age += 1
        if pf_on:
            # the particles move in batches of ticks with one command (see particles.py): a
            # new command first updates them by the pending ticks of the old one
            pend = cs[_C_PEND]
            key = 2 * cs[_C_TICKS] + 2
            if pend > 0 and (left != cs[_C_PL] or right != cs[_C_PR]):
                pf_step_nb(
                    pf, pf_meta, pf_seed, key, cs[_C_PL], cs[_C_PR], pend, cs[_C_PO],
                    pf_table, pf_params, pf_field, pf_model, pf_free, pf_scratch, pf_stamps,
                    belief,
                )  # fmt: skip
                pend = 0
            cs[_C_PL] = left
            cs[_C_PR] = right
            pend += 1
            if pend >= pf_every or o != cs[_C_PO]:
                pf_step_nb(
                    pf, pf_meta, pf_seed, key + 1, left, right, pend, o, pf_table, pf_params,
                    pf_field, pf_model, pf_free, pf_scratch, pf_stamps, belief,
                )  # fmt: skip
                pend = 0
            cs[_C_PEND] = pend
            cs[_C_PO] = o
            ml = _argmax(belief)
            ts[TS_MOST_LIKELY] = ml
            reward = 0 if ml == old_ml else (1 if ml == expected[beh, old_ml] else -1)
        elif macro and age < turn_ticks:
            reward = 0  # inside a quarter turn: one event at its end, no observation
        else:
            h = hazard_on if macro else (hazard_off if over > 0 else hazard)
            reward = tracker_step_nb(
                belief, scratch, T, h, likelihood, expected, beh, o, rule, event_mass, prune,
                ts, floor, start, index, value,
            )  # fmt: skip
        ml = int(ts[TS_MOST_LIKELY])
        true_state = int(sim[S_STATE])
        if ml == true_state:
            cs[_C_HITS] += 1
        if macro:
            if age >= turn_ticks:
                new_beh = _policy_nb(belief, alpha_t, policy_actions, acc)
                age = 0
            else:
                new_beh = beh
        elif over > 0:
            cs[_C_OVER] = over - 1
            if over == 1:
                new_beh = _policy_nb(belief, alpha_t, policy_actions, acc)
                age = 0
            else:
                new_beh = beh
        elif ml != old_ml and (forward_overshoot if beh == 0 else overshoot) > 0:
            # the behaviour goes on past the state change
            cs[_C_OVER] = forward_overshoot if beh == 0 else overshoot
            new_beh = beh
        elif replan_every_tick or ml != old_ml:
            new_beh = _policy_nb(belief, alpha_t, policy_actions, acc)
        else:
            new_beh = beh
        if new_beh != beh:
            age = 0
            cs[_C_TURNED] = 0
        cs[_C_AGE] = age
        if use_rl:
            s_next = discretise_nb(readings, edges)
            if learn:
                q_update_nb(
                    q[beh],
                    cs[_C_QS],
                    qa,
                    float(reward),
                    s_next,
                    q_alpha,
                    q_gamma,
                    terminal_on_reward and reward != 0,
                )
            cs[_C_QS] = s_next
            cs[_C_QA] = choose_nb(q[new_beh, s_next], ctl[t], q_epsilon)
        cs[_C_BEH] = new_beh
        tick = cs[_C_TICKS]
        if record:
            rec_int[tick, 0] = true_state
            rec_int[tick, 1] = ml
            rec_int[tick, 2] = beh
            rec_int[tick, 3] = qa if use_rl else -1
            rec_int[tick, 4] = reward
            rec_int[tick, 5] = o
            for i in range(3):
                rec_pose[tick, i] = sim[S_X + i]
        cs[_C_TICKS] = tick + 1
        t += 1
        if true_state == goal:
            return t, _ST_GOAL
        if tick + 1 >= max_ticks:
            return t, _ST_TIMEOUT
        if stop_on_event and (ml != old_ml or new_beh != beh):
            return t, _ST_EVENT
    return t, _ST_BLOCK


@njit(cache=True)
def _behaviour_loop(
    field: np.ndarray,
    model: np.ndarray,
    sim: np.ndarray,
    rand: np.ndarray,
    t0: int,
    behaviour: int,
    hand: np.ndarray,
    pairs: np.ndarray,
    combine: int,
    threshold: float,
    start_state: int,
    done: int,
    timeout: int,
    macro_ticks: int,
    overshoot: int,
    turned: np.ndarray,
    bits_out: np.ndarray,
    states_out: np.ndarray,
) -> tuple[int, int, bool]:
    """Ticks of one hand-coded behaviour from row t0 with ``done`` ticks already run; returns
    (next row, ticks run in all, whether the run is over). With ``macro_ticks`` > 0 the
    behaviour runs exactly that many ticks (a quarter turn) and only the last tick's bits
    and state are written (row 0). With ``overshoot`` > 0 the run goes on for that many
    ticks after the state changed (``turned[1]`` counts them; their bits and states are
    written after the run's own rows). ``turned`` (3,) int64 carries the forward odometry,
    whether the state changed and the overshoot ticks run, from call to call."""
    readings = sim[S_READ : S_READ + 8]
    t = t0
    if macro_ticks > 0:
        while t < rand.shape[0] and done < macro_ticks:
            left, right = hand_command_nb(behaviour, readings, hand, done, 0)
            kernels.step(field, model, sim, left, right, rand, t)
            done += 1
            t += 1
        if done >= macro_ticks:
            bits_nb(readings, pairs, combine, threshold, bits_out[0])
            states_out[0] = int(sim[S_STATE])
            return t, done, True
        return t, done, False
    while t < rand.shape[0] and (done < timeout or turned[1] == 1):
        left, right = hand_command_nb(behaviour, readings, hand, done, int(turned[0]))
        turned[0] = next_turned_nb(behaviour, readings, hand, int(turned[0]), left, right)
        kernels.step(field, model, sim, left, right, rand, t)
        row = done + int(turned[2])
        bits_nb(readings, pairs, combine, threshold, bits_out[row])
        state = int(sim[S_STATE])
        states_out[row] = state
        t += 1
        if turned[1] == 1:
            turned[2] += 1
            if turned[2] >= overshoot:
                return t, done, True
            continue
        done += 1
        if state != start_state:
            if overshoot > 0:
                turned[1] = 1
                continue
            return t, done, True
    return t, done, False


# ---- Python side ---------------------------------------------------------------------------


@functools.lru_cache(maxsize=16)
def _sim_inputs(world: World, faults: Faults, noise: bool) -> tuple[np.ndarray, np.ndarray]:
    """(clearance field, packed model) of the simulator kernels for a world and faults
    (cached: a world is compared by identity, faults by value; the arrays are read-only)."""
    field = kernels.clearance_field(np.asarray(world.grid), float(world.resolution_mm))
    model = kernels.pack_model(
        float(world.resolution_mm),
        probe_table(range_scale(faults)),
        RING_DIRECTIONS * RING_RADIUS_MM,
        sensor_table(faults),
        actuator_table(faults),
        noise=noise,
        accel_limit=None,
        state_grid=world.state_grid,
    )
    field.setflags(write=False)
    model.setflags(write=False)
    return field, model


_EVENT_CACHE: dict[int, tuple[EventModel, TrackerConfig, tuple]] = {}


def _event_arrays(
    event_model: EventModel, tracker: TrackerConfig
) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
    """(hazard, likelihood, sparse events) of an event model under a tracker configuration,
    cached per model (by identity; the cache holds the model, so an id is never reused)."""
    hit = _EVENT_CACHE.get(id(event_model))
    if hit is not None and hit[0] is event_model and hit[1] == tracker:
        return hit[2]
    hazard, likelihood = tracker_arrays(event_model, tracker)
    arrays = (hazard, likelihood, tuple(sparse_events(event_model.T)))
    if len(_EVENT_CACHE) >= 16:
        _EVENT_CACHE.clear()
    _EVENT_CACHE[id(event_model)] = (event_model, tracker, arrays)
    return arrays


class _Streams:
    """The three random streams, drawn in blocks (module docstring). Blocks start at 64 rows
    and double up to ``block`` rows, so short runs draw little."""

    def __init__(self, rng: np.random.Generator, block: int = _BLOCK) -> None:
        self._u_rng, self._n_rng, self._c_rng, p_rng = rng.spawn(4)
        self.pf_seed = np.uint64(int(p_rng.integers(0, 2**63)))
        """The particle tracker's generator key."""
        self.first = float(self._c_rng.random())
        """The controller stream's first value (the first ε-greedy choice)."""
        self._cap = max(1, block)
        self._next = min(64, self._cap)
        self.rand = np.empty((0, kernels.RAND_PER_TICK))
        self.ctl = np.empty(0)
        self.t = 0

    def ensure(self) -> None:
        """Draws the next block when the current one is used up."""
        if self.t >= self.rand.shape[0]:
            n = self._next
            self._next = min(2 * n, self._cap)
            self.rand = np.empty((n, kernels.RAND_PER_TICK))
            self.rand[:, : kernels.UNIFORMS_PER_TICK] = self._u_rng.random(
                (n, kernels.UNIFORMS_PER_TICK)
            )
            self.rand[:, kernels.UNIFORMS_PER_TICK :] = self._n_rng.standard_normal(
                (n, kernels.NORMALS_PER_TICK)
            )
            self.ctl = self._c_rng.random(n)
            self.t = 0


def _start_sim(
    world: World,
    faults: Faults | None,
    noise: bool,
    start_pose: tuple[float, float, float],
    streams: _Streams,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    faults = Faults() if faults is None else faults
    if not isinstance(faults, Faults):
        raise InputError(f"faults must be a Faults value, got {type(faults).__name__}")
    field, model = _sim_inputs(world, faults, noise)
    try:
        x, y, theta = (float(v) for v in start_pose)
    except (TypeError, ValueError):
        raise InputError(f"start pose must be (x, y, theta), got {start_pose!r}") from None
    if not np.all(np.isfinite([x, y, theta])) or not kernels.ring_clear(field, model, x, y):
        raise InputError(f"start pose ({x:g}, {y:g}) mm is not a free pose of the map")
    sim = np.zeros(STATE_SIZE)
    sim[:3] = x, y, float(kernels.wrap_angle(theta))
    streams.ensure()
    kernels.sense(field, model, sim, streams.rand, streams.t)
    streams.t += 1
    return field, model, sim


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
    """All arrays of one episode and the calls that advance it."""

    args: tuple
    cs: np.ndarray
    ts: np.ndarray
    sim: np.ndarray
    belief: np.ndarray
    streams: _Streams
    rec_int: np.ndarray
    rec_pose: np.ndarray
    start_state: int
    finished: bool = False
    reached: bool = False

    def advance(self, stop_on_event: bool, record: bool) -> int:
        """Runs the kernel until an event (when asked) or the end; returns the status."""
        while True:
            self.streams.ensure()
            s = self.streams
            t, status = _tick_loop(  # type: ignore[call-arg]
                *self.args[:3],
                s.rand,
                s.ctl,
                s.t,
                *self.args[3:],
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
) -> _Episode:
    config = ControllerConfig() if config is None else config
    if low_level not in ("hand", "rl"):
        raise InputError(f"low_level must be 'hand' or 'rl', got {low_level!r}")
    use_rl = low_level == "rl"
    if use_rl and q_tables is None:
        raise InputError("the RL low level needs Q-tables")
    n_s = event_model.n_states
    if n_s != world.n_states:
        raise InputError(f"the event model has {n_s} states but the map has {world.n_states}")
    if event_model.n_actions != len(Behaviour):
        raise InputError(f"the event model must have {len(Behaviour)} actions")
    alpha_t, p_actions = _policy_arrays(policy_vectors, policy_actions, n_s, len(Behaviour))
    max_ticks = config.max_ticks if max_ticks is None else int(max_ticks)
    if max_ticks < 1:
        raise InputError(f"max_ticks must be >= 1, got {max_ticks}")
    streams = _Streams(rng, min(_BLOCK, max_ticks + 1))
    field, model, sim = _start_sim(world, faults, config.noise, start_pose, streams)
    coder = config.coder
    pairs = coder.pair_array()
    readings = sim[S_READ : S_READ + 8]
    if initial_belief is None:
        c = float(config.start_confidence)
        start_state = int(sim[S_STATE])
        if c > 0.0 and 0 <= start_state < n_s:
            belief = np.full(n_s, (1.0 - c) / (n_s - 1))
            belief[start_state] = c
        else:
            belief = np.full(n_s, 1.0 / n_s)
    else:
        belief = np.array(initial_belief, dtype=float)
        if belief.shape != (n_s,) or np.any(belief < 0) or not belief.sum() > 0:
            raise InputError(f"the initial belief must be {n_s} non-negative numbers, sum > 0")
        belief /= belief.sum()
    ts = np.array([-1.0, 0.0, 0.0, 0.0])
    o0 = encode_nb(readings, pairs, coder.combine_code, coder.threshold)
    hazard, likelihood, events = _event_arrays(event_model, config.tracker)
    tc = config.tracker
    pf_on = tc.kind == "particles"
    if pf_on:
        pm = particle_map(world, coder, noise=config.noise)
        pf_params = pack_params(pm, tc)
        pf, pf_meta = init_particles(pm, belief, tc.particles, int(streams.pf_seed))
        pf_scratch = np.zeros_like(pf)
        pf_stamps = np.zeros(n_bins(pm), dtype=np.int64)
        pf_step_nb(
            pf, pf_meta, streams.pf_seed, 1, 0, 0, 1, o0, pm.table, pf_params, pm.field,
            pm.model, pm.free_xy, pf_scratch, pf_stamps, belief,
        )  # fmt: skip
        pf_arrays = (pm.table, pf_params, pm.field, pm.model, pm.free_xy)
    else:
        observe_nb(belief, likelihood, o0, ts)
        pf = pf_scratch = np.zeros((1, 4))
        pf_stamps = np.zeros(1, dtype=np.int64)
        pf_meta = np.zeros(5)
        pf_arrays = (np.zeros((1, 1, 1, 4), dtype=np.uint8), np.zeros(PARAM_SIZE), field, model,
                     np.zeros((1, 2)))  # fmt: skip
    ts[TS_MOST_LIKELY] = int(np.argmax(belief))
    acc = np.empty(alpha_t.shape[1])
    beh0 = _policy_nb(belief, alpha_t, p_actions, acc)
    u0 = streams.first
    cs = np.zeros(_C_SIZE, dtype=np.int64)
    cs[_C_BEH] = beh0
    cs[_C_PO] = o0
    if use_rl:
        assert q_tables is not None
        qc = q_tables.config
        q = q_tables.q
        q_actions = qc.action_array()
        edges = qc.edge_array()
        q_alpha, q_gamma, q_eps, terminal = qc.alpha, qc.gamma, qc.epsilon, qc.terminal_on_reward
        cs[_C_QS] = discretise_nb(readings, edges)
        cs[_C_QA] = choose_nb(q[beh0, cs[_C_QS]], u0, q_eps)
    else:
        q = np.zeros((1, 1, 1))
        q_actions = np.zeros((1, 2), dtype=np.int64)
        edges = np.zeros(1)
        q_alpha, q_gamma, q_eps, terminal = 0.0, 0.0, 0.0, False
    n_rec = max_ticks if record else 1
    run_on = not use_rl or config.rl_run_on
    args = (
        field,
        model,
        sim,
        pairs,
        coder.combine_code,
        float(coder.threshold),
        config.hand.pack(),
        0 if use_rl else config.hand.turn_ticks,
        int(config.hand.turn_overshoot) if run_on else 0,
        int(config.hand.forward_overshoot) if run_on else 0,
        event_model.T,
        hazard,
        np.ones_like(hazard),
        np.zeros_like(hazard),
        likelihood,
        event_model.expected,
        config.tracker.rule_code,
        float(config.tracker.event_mass),
        float(config.tracker.prune),
        belief,
        np.empty(n_s),
        ts,
        *events,
        pf_on,
        pf,
        pf_meta,
        streams.pf_seed,
        *pf_arrays,
        pf_scratch,
        pf_stamps,
        int(tc.update_ticks),
        alpha_t,
        p_actions,
        acc,
        use_rl,
        q,
        q_actions,
        edges,
        float(q_alpha),
        float(q_gamma),
        float(q_eps),
        bool(learn),
        bool(terminal),
        cs,
        int(event_model.goal),
        max_ticks,
        config.replan == "tick",
    )
    return _Episode(
        args=args,
        cs=cs,
        ts=ts,
        sim=sim,
        belief=belief,
        streams=streams,
        rec_int=np.zeros((n_rec, 6), dtype=np.int64),
        rec_pose=np.zeros((n_rec, 3)),
        start_state=int(sim[S_STATE]),
        reached=int(sim[S_STATE]) == int(event_model.goal),
        finished=int(sim[S_STATE]) == int(event_model.goal),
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
) -> EpisodeResult:
    """One episode of the two-layer controller, from ``start_pose`` until the true state is
    the goal or ``max_ticks`` (default ``config.max_ticks``) ticks.

    Args:
        world: the map.
        faults: the robot's faults (None = none).
        event_model: the tracker's model (its ``goal`` ends the episode).
        policy_vectors: (K, S) alpha vectors of the planner's policy.
        policy_actions: (K,) the behaviour (0 forward, 1 left, 2 right) of each vector.
        low_level: ``"hand"`` (hand-coded behaviours) or ``"rl"`` (the Q-learning modules).
        q_tables: the modules' tables (RL only); updated in place when ``learn``. Their own
            ``config`` (actions, bins, α, γ, ε) is used.
        config: coder, hand-coded, tracker and noise settings (default
            :meth:`ControllerConfig.default`).
        start_pose: (x [mm], y [mm], theta [rad]).
        rng: the source of all randomness (module docstring).
        learn: whether the RL modules learn.
        record: whether to return the per-tick arrays.
        initial_belief: (S,) the tracker's start belief before the first observation
            (default uniform).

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
    )
    if not ep.finished:
        ep.advance(False, record)
    n = int(ep.cs[_C_TICKS])
    final = int(ep.sim[S_STATE])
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
        **rec,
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
            pose=(float(ep.sim[0]), float(ep.sim[1]), float(ep.sim[2])),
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


def run_behaviour(
    world: World,
    faults: Faults | None,
    behaviour: Behaviour | int,
    hand_config: HandCodedConfig | None,
    coder_config: CoderConfig | None,
    start_pose: tuple[float, float, float],
    timeout: int,
    rng: np.random.Generator,
    *,
    noise: bool = True,
) -> BehaviourRun:
    """Runs one hand-coded behaviour from ``start_pose`` until the true state changes or
    ``timeout`` ticks (data collection). Random streams as in the module docstring (the
    controller stream is not used)."""
    try:
        b = int(Behaviour(int(behaviour)))
    except ValueError:
        raise InputError(f"unknown behaviour {behaviour!r} (expected 0, 1 or 2)") from None
    if int(timeout) != timeout or timeout < 1:
        raise InputError(f"timeout must be a positive number of ticks, got {timeout}")
    hand = HandCodedConfig() if hand_config is None else hand_config
    coder = CoderConfig() if coder_config is None else coder_config
    streams = _Streams(rng, min(_BLOCK, int(timeout) + 1))
    field, model, sim = _start_sim(world, faults, noise, start_pose, streams)
    start = int(sim[S_STATE])
    macro = hand.turn_ticks if b != Behaviour.FORWARD else 0
    rows = max(int(timeout), 1) + max(int(hand.turn_overshoot), int(hand.forward_overshoot))
    bits_out = np.zeros((rows, N_PSEUDO), dtype=np.uint8)
    states_out = np.zeros(rows, dtype=np.int64)
    done = 0
    changed = False
    pairs = coder.pair_array()
    params = hand.pack()
    limit = max(int(timeout), macro)
    turned = np.zeros(3, dtype=np.int64)
    over = int(hand.turn_overshoot) if b != Behaviour.FORWARD else int(hand.forward_overshoot)
    over = 0 if macro else over
    while not changed and (done < limit or turned[1] == 1):
        streams.ensure()
        streams.t, done, changed = _behaviour_loop(
            field,
            model,
            sim,
            streams.rand,
            streams.t,
            b,
            params,
            pairs,
            coder.combine_code,
            float(coder.threshold),
            start,
            done,
            int(timeout),
            macro,
            over,
            turned,
            bits_out,
            states_out,
        )
    if macro:
        end = int(sim[S_STATE])
        return BehaviourRun(
            ticks=done,
            start_state=start,
            end_state=end,
            timed_out=end == start,
            bits=bits_out[:1].copy(),
            states=states_out[:1].copy(),
        )
    if over and changed:
        n = done + int(turned[2])
        return BehaviourRun(
            ticks=done,
            start_state=start,
            end_state=int(states_out[done - 1]),
            timed_out=False,
            bits=bits_out[:n].copy(),
            states=states_out[:n].copy(),
        )
    return BehaviourRun(
        ticks=done,
        start_state=start,
        end_state=int(sim[S_STATE]) if changed else start,
        timed_out=not changed,
        bits=bits_out[:done].copy(),
        states=states_out[:done].copy(),
    )
