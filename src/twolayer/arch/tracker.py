"""The belief tracker of the POMDP layer and the reward it gives the active behaviour.

The planner's model is an *event* model (docs/architecture-2layer.md): ``T[a, s, s']`` is the
distribution of the next abstract state when the state changes while behaviour a runs (s' = s
for runs that time out), ``dwell[a, s]`` the mean ticks until it does, and ``sensor_p[i, s] =
P(bit_i = 1 | s)`` the per-pseudo-sensor observation model. The tracker runs per tick.

Prediction (eq. 1 of Pyeatt & Howe made per tick, with the hazard h = 1/dwell):

    b'(s') = (1 − h[a, s'])·b(s') + Σ_s h[a, s]·T[a, s, s']·b(s).

Correction (eq. 2, all four pseudo-sensors at once, since they are independent given s):

    b''(s') ∝ b'(s') · Π_i p_i(bit_i | s'),

applied according to :class:`twolayer.arch.config.ObservationRule`: every tick, only when
the observation changed, or (the default, ``"event"``) when it changed or when an event is
expected to have happened since the last correction (the accumulated Σ_s h[a, s]·b(s)
reached ``event_mass``). Multiplying the same likelihood in on every tick of a long dwell
treats thousands of correlated readings as independent evidence and makes the belief
over-confident; the last two rules count one reading per (possible) state visit.

Most-likely state and reward (paper §4): m = argmax b (the lowest index among equals). When
m changes to m' while behaviour a is active, the reward is +1 if m' is the expected next
state ``argmax_{s' ≠ m} T[a, m, s']`` (:func:`expected_next`), −1 otherwise; 0 on every other
tick.

:func:`tracker_step_nb` is the compiled tick that the controller loop calls, on the arrays of
an :class:`EventModel`; :func:`twolayer.arch.reference.tracker_step` is its NumPy reference;
:class:`Tracker` wraps the compiled one for use from Python.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from twolayer.arch.coder import N_OBSERVATIONS, N_PSEUDO, encode
from twolayer.arch.config import CoderConfig, TrackerConfig
from twolayer.errors import InputError

__all__ = [
    "EventModel",
    "SparseEvents",
    "Tracker",
    "TrackerConfig",
    "TrackerStep",
    "expected_next",
    "observe_nb",
    "reward_of",
    "sparse_events",
    "tracker_arrays",
    "tracker_state",
    "tracker_step_nb",
]

_ROW_TOL = 1e-6

# layout of the tracker's float64 scratch state ``ts`` (4,)
TS_LAST_OBS, TS_EVENTS, TS_MOST_LIKELY = 0, 1, 2
TS_SIZE = 4


def tracker_state() -> np.ndarray:
    """A fresh ``ts`` (TS_SIZE,): no observation used yet (−1), no events, most likely 0."""
    ts = np.zeros(TS_SIZE)
    ts[TS_LAST_OBS] = -1.0
    return ts


def expected_next(T: np.ndarray, a: int, m: int) -> int:
    """The expected next state ``argmax_{s' ≠ m} T[a, m, s']`` (lowest index among equals).

    Args:
        T: event transitions, (A, S, S) [action, state, next state].
        a: the action (behaviour).
        m: the current (most-likely) state.
    """
    row = np.array(T[a, m], dtype=float)
    row[m] = -np.inf
    return int(np.argmax(row))


def _likelihoods(sensor_p: np.ndarray) -> np.ndarray:
    """(16, S): ``L[o, s] = Π_i p_i(s)^bit_i(o) · (1 − p_i(s))^(1 − bit_i(o))``."""
    obs = np.arange(N_OBSERVATIONS)
    bit = (obs[:, None] >> np.arange(N_PSEUDO)[None, :]) & 1  # (16, 4)
    p = sensor_p[None, :, :]  # (1, 4, S)
    per = np.where(bit[:, :, None] == 1, p, 1.0 - p)
    return np.ascontiguousarray(per.prod(axis=1))


@dataclass(frozen=True, eq=False)
class EventModel:
    """The event model the tracker uses (a value: frozen; arrays read-only)."""

    T: np.ndarray
    """(A, S, S) [action, state, next state] event transitions; rows sum to 1."""
    dwell: np.ndarray
    """(A, S) mean ticks in state s under action a before the state changes (≥ 1)."""
    sensor_p: np.ndarray
    """(4, S) ``P(bit_i = 1 | s)`` for pseudo-sensor i (0 left, 1 front, 2 right, 3 back)."""
    goal: int
    """The goal state."""
    joint: np.ndarray | None = field(default=None, repr=False)
    """Optional (16, S) ``P(o | s)`` for the joint observation (columns sum to 1), e.g.
    estimated from the 16 observation counts per state; when given it is the likelihood instead
    of the product of the per-sensor ``sensor_p``."""
    hazard: np.ndarray = field(init=False, repr=False)
    """Derived, (A, S): ``min(1, 1 / dwell)``, the per-tick event probability."""
    likelihood: np.ndarray = field(init=False, repr=False)
    """Derived, (16, S): the observation likelihood ``P(o | s)`` (``joint``, or the product of
    the per-sensor probabilities)."""
    expected: np.ndarray = field(init=False, repr=False)
    """Derived, (A, S) int64: :func:`expected_next` of every (a, s)."""

    def __post_init__(self) -> None:
        T = np.ascontiguousarray(self.T, dtype=np.float64)
        if T.ndim != 3 or T.shape[1] != T.shape[2]:
            raise InputError(f"EventModel.T must have shape (A, S, S), got {T.shape}")
        n_a, n_s = T.shape[0], T.shape[1]
        if not np.all(np.isfinite(T)) or np.any(T < 0):
            a, s = np.argwhere(~(np.isfinite(T) & (T >= 0)).all(axis=2))[0]
            raise InputError(f"EventModel.T[{a}, {s}] holds a negative or non-finite entry")
        sums = T.sum(axis=2)
        bad = np.argwhere(np.abs(sums - 1.0) > _ROW_TOL)
        if bad.size:
            a, s = bad[0]
            raise InputError(f"EventModel.T[{a}, {s}] sums to {sums[a, s]:.9g}, not 1")
        dwell = np.ascontiguousarray(self.dwell, dtype=np.float64)
        if dwell.shape != (n_a, n_s):
            raise InputError(f"EventModel.dwell must have shape {(n_a, n_s)}, got {dwell.shape}")
        if not np.all(np.isfinite(dwell)) or np.any(dwell <= 0):
            a, s = np.argwhere(~(np.isfinite(dwell) & (dwell > 0)))[0]
            raise InputError(f"EventModel.dwell[{a}, {s}] = {dwell[a, s]} is not a positive time")
        p = np.ascontiguousarray(self.sensor_p, dtype=np.float64)
        if p.shape != (N_PSEUDO, n_s):
            raise InputError(
                f"EventModel.sensor_p must have shape {(N_PSEUDO, n_s)}, got {p.shape}"
            )
        if not np.all((p >= 0) & (p <= 1)):
            i, s = np.argwhere(~((p >= 0) & (p <= 1)))[0]
            raise InputError(f"EventModel.sensor_p[{i}, {s}] = {p[i, s]} is not a probability")
        if not 0 <= int(self.goal) < n_s:
            raise InputError(f"EventModel.goal {self.goal} is not a state (0..{n_s - 1})")
        likelihood = _likelihoods(p)
        joint = None
        if self.joint is not None:
            joint = np.ascontiguousarray(self.joint, dtype=np.float64)
            if joint.shape != (N_OBSERVATIONS, n_s):
                raise InputError(
                    f"EventModel.joint must have shape {(N_OBSERVATIONS, n_s)}, got {joint.shape}"
                )
            col = joint.sum(axis=0)
            if not np.all(np.isfinite(joint)) or np.any(joint < 0):
                raise InputError("EventModel.joint holds a negative or non-finite entry")
            bad_s = np.flatnonzero(np.abs(col - 1.0) > _ROW_TOL)
            if bad_s.size:
                s0 = int(bad_s[0])
                raise InputError(f"EventModel.joint[:, {s0}] sums to {col[s0]:.9g}, not 1")
            likelihood = joint
        hazard = np.minimum(1.0, 1.0 / np.maximum(dwell, 1.0))
        masked = T.copy()
        idx = np.arange(n_s)
        masked[:, idx, idx] = -np.inf
        expected = np.ascontiguousarray(np.argmax(masked, axis=2), dtype=np.int64)
        values = {
            "T": T,
            "dwell": dwell,
            "sensor_p": p,
            "goal": int(self.goal),
            "hazard": np.ascontiguousarray(hazard),
            "joint": joint,
            "likelihood": np.ascontiguousarray(likelihood),
            "expected": expected,
        }
        for name, value in values.items():
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
            object.__setattr__(self, name, value)

    @property
    def n_actions(self) -> int:
        """A."""
        return int(self.T.shape[0])

    @property
    def n_states(self) -> int:
        """S."""
        return int(self.T.shape[1])


def tracker_arrays(model: EventModel, config: TrackerConfig) -> tuple[np.ndarray, np.ndarray]:
    """The (hazard (A, S), likelihood (16, S)) the tracker uses under ``config``: the hazard
    ``min(1, 1 / max(1, dwell_scale · dwell))`` and the likelihood mixed with ``obs_mix`` and
    raised to ``obs_weight``."""
    hazard = np.minimum(1.0, 1.0 / np.maximum(config.dwell_scale * model.dwell, 1.0))
    mixed = (1.0 - config.obs_mix) * model.likelihood + config.obs_mix / N_OBSERVATIONS
    lik = mixed**config.obs_weight
    return np.ascontiguousarray(hazard), np.ascontiguousarray(lik)


class SparseEvents(NamedTuple):
    """T split exactly into a per-row floor and a sparse rest, for a cheap prediction.

    ``T[a, s, s'] = floor[a, s] + rest[a, s, s']`` with ``floor[a, s] = min_s' T[a, s, s']``;
    the rest (the entries above the floor) is stored row by row: the entries of row (a, s)
    are ``cols[a, start[a, s]:start[a, s + 1]]`` and ``value[...]`` (padded to the longest
    action). A smoothed estimate has few entries above its floor, so the flow
    ``Σ_s f(s)·T[a, s, s']`` costs a few products per state plus one sum.
    """

    floor: np.ndarray
    """(A, S)."""
    start: np.ndarray
    """(A, S + 1) int64."""
    cols: np.ndarray
    """(A, NNZ) int64."""
    value: np.ndarray
    """(A, NNZ)."""


def sparse_events(T: np.ndarray) -> SparseEvents:
    """:class:`SparseEvents` of T (A, S, S)."""
    n_a, n_s, _ = T.shape
    floor = T.min(axis=2)
    rest = T - floor[:, :, None]
    nz = rest > 0.0
    counts = nz.sum(axis=2)
    width = max(1, int(counts.sum(axis=1).max()))
    start = np.zeros((n_a, n_s + 1), dtype=np.int64)
    start[:, 1:] = np.cumsum(counts, axis=1)
    index = np.zeros((n_a, width), dtype=np.int64)
    value = np.zeros((n_a, width))
    for a in range(n_a):
        rows, cols = np.nonzero(nz[a])
        index[a, : rows.size] = cols
        value[a, : rows.size] = rest[a, rows, cols]
    return SparseEvents(np.ascontiguousarray(floor), start, index, value)


def reward_of(expected: np.ndarray, a: int, old: int, new: int) -> int:
    """The paper's reward for a most-likely-state change old → new under action a
    (``expected`` is :attr:`EventModel.expected`): 0 when new == old, +1 when new is the
    expected next state, else −1."""
    if new == old:
        return 0
    return 1 if new == int(expected[a, old]) else -1


@njit(cache=True)
def observe_nb(belief: np.ndarray, likelihood: np.ndarray, o: int, ts: np.ndarray) -> None:
    """Multiplies in the likelihood of observation o and normalises (compiled); records o as
    the last observation used and clears the event count in ``ts``. A belief that the
    observation rules out entirely is replaced by the normalised likelihood."""
    n = belief.shape[0]
    total = 0.0
    for s in range(n):
        belief[s] *= likelihood[o, s]
        total += belief[s]
    if total > 0.0:
        inv = 1.0 / total
        for s in range(n):
            belief[s] *= inv
    else:
        total = 0.0
        for s in range(n):
            total += likelihood[o, s]
        for s in range(n):
            belief[s] = likelihood[o, s] / total
    ts[TS_LAST_OBS] = o
    ts[TS_EVENTS] = 0.0


@njit(cache=True)
def _argmax(belief: np.ndarray) -> int:
    best = 0
    for s in range(1, belief.shape[0]):
        if belief[s] > belief[best]:
            best = s
    return best


@njit(cache=True)
def tracker_step_nb(
    belief: np.ndarray,
    scratch: np.ndarray,
    T: np.ndarray,
    hazard: np.ndarray,
    likelihood: np.ndarray,
    expected: np.ndarray,
    a: int,
    o: int,
    rule: int,
    event_mass: float,
    prune: float,
    ts: np.ndarray,
    floor: np.ndarray,
    start: np.ndarray,
    index: np.ndarray,
    value: np.ndarray,
) -> int:
    """One tick of the tracker in place (compiled); returns the reward (−1, 0 or +1).

    Args:
        belief: (S,), updated in place.
        scratch: (S,) work space.
        T, expected: the arrays of an :class:`EventModel`.
        hazard, likelihood: :func:`tracker_arrays` of the model and the configuration.
        a: the behaviour active during the tick.
        o: the observation after the tick (0..15).
        rule: :attr:`TrackerConfig.rule_code`.
        event_mass, prune: as in :class:`TrackerConfig`.
        ts: (4,) float64 tracker state: last observation multiplied in (−1 = none), expected
            events since then, most-likely state; updated.
        floor, start, index, value: :func:`sparse_events` of T; the prediction's flow is
            ``Σ_s f(s)·floor[a, s]`` to every state plus the sparse rest (exactly
            ``Σ_s f(s)·T[a, s, ·]``, f = h·b; states with ``b(s) ≤ prune`` keep their mass).
    """
    n = belief.shape[0]
    events = 0.0
    base = 0.0
    for s in range(n):
        scratch[s] = belief[s] - hazard[a, s] * belief[s]
    for s in range(n):
        b = belief[s]
        flow = hazard[a, s] * b
        events += flow
        if b > prune:
            base += flow * floor[a, s]
            for k in range(start[a, s], start[a, s + 1]):
                scratch[index[a, k]] += flow * value[a, k]
        else:
            scratch[s] += flow  # a pruned state's mass stays where it is
    for s in range(n):
        scratch[s] += base
    total = 0.0
    for s in range(n):
        total += scratch[s]
    inv = 1.0 / total
    for s in range(n):
        belief[s] = scratch[s] * inv
    ts[TS_EVENTS] += events
    if rule == 0 or o != int(ts[TS_LAST_OBS]) or (rule == 2 and ts[TS_EVENTS] >= event_mass):
        observe_nb(belief, likelihood, o, ts)
    old = int(ts[TS_MOST_LIKELY])
    new = _argmax(belief)
    ts[TS_MOST_LIKELY] = new
    if new == old:
        return 0
    return 1 if new == expected[a, old] else -1


class TrackerStep(NamedTuple):
    """The tracker after one tick."""

    belief: np.ndarray
    """(S,) the belief (a copy)."""
    most_likely: int
    """argmax of the belief."""
    reward: int
    """The reward to the active behaviour: −1, 0 or +1."""


class Tracker:
    """The belief tracker as a Python object (the compiled tick underneath).

    Args:
        model: the event model.
        config: the tracker's configuration.
        coder: the observation coder applied to the readings passed to :meth:`update`.
    """

    def __init__(
        self,
        model: EventModel,
        config: TrackerConfig | None = None,
        coder: CoderConfig | None = None,
    ) -> None:
        self.model = model
        self.config = TrackerConfig() if config is None else config
        self.coder = CoderConfig() if coder is None else coder
        n = model.n_states
        self._hazard, self._likelihood = tracker_arrays(model, self.config)
        self._sparse = sparse_events(model.T)
        self._belief = np.full(n, 1.0 / n)
        self._scratch = np.empty(n)
        self._ts = tracker_state()

    @property
    def belief(self) -> np.ndarray:
        """(S,) the current belief (a copy)."""
        return self._belief.copy()

    @property
    def most_likely(self) -> int:
        """The current most-likely state."""
        return int(self._ts[TS_MOST_LIKELY])

    def reset(self, belief: np.ndarray | None = None, readings: np.ndarray | None = None) -> int:
        """Starts from ``belief`` (S,) (default uniform), optionally corrected by the first
        readings (8,) [raw IR units]; returns the most-likely state.

        Raises:
            InputError: the belief has the wrong shape, a negative entry or sums to 0.
        """
        n = self.model.n_states
        b = np.full(n, 1.0 / n) if belief is None else np.array(belief, dtype=float)
        if b.shape != (n,) or not np.all(np.isfinite(b)) or np.any(b < 0) or b.sum() <= 0:
            raise InputError(f"a belief must be {n} non-negative numbers with a positive sum")
        self._belief[:] = b / b.sum()
        self._ts[:] = tracker_state()
        if readings is not None:
            o = int(encode(np.asarray(readings, dtype=float).reshape(8), self.coder))
            observe_nb(self._belief, self._likelihood, o, self._ts)
        self._ts[TS_MOST_LIKELY] = _argmax(self._belief)
        return self.most_likely

    def update(self, action: int, readings: np.ndarray) -> TrackerStep:
        """One tick under behaviour ``action`` that ended with ``readings`` (8,) [raw units]."""
        o = int(encode(np.asarray(readings, dtype=float).reshape(8), self.coder))
        return self.update_observation(action, o)

    def update_observation(self, action: int, observation: int) -> TrackerStep:
        """One tick under behaviour ``action`` that ended with ``observation`` (0..15)."""
        if not 0 <= int(action) < self.model.n_actions:
            raise InputError(f"action {action} is not in 0..{self.model.n_actions - 1}")
        m = self.model
        reward = tracker_step_nb(
            self._belief,
            self._scratch,
            m.T,
            self._hazard,
            self._likelihood,
            m.expected,
            int(action),
            _check_obs(observation),
            self.config.rule_code,
            self.config.event_mass,
            self.config.prune,
            self._ts,
            *self._sparse,
        )
        return TrackerStep(self._belief.copy(), self.most_likely, int(reward))


def _check_obs(o: int) -> int:
    if not 0 <= int(o) < N_OBSERVATIONS:
        raise InputError(f"observation {o} is not in 0..15")
    return int(o)
