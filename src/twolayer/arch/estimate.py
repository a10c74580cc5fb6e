"""Counts → the smoothed event model, the planning POMDP, and their files.

The event model (docs/architecture-2layer.md, Belief tracker and reward) is estimated from a
:class:`~twolayer.arch.collect.RunData`:

* ``T[a, s, s']`` — where a run of action ``a`` from ``s`` ended: ``s' ≠ s`` when the state
  changed, ``s' = s`` when it timed out. Smoothed with a symmetric Dirichlet prior of total
  mass ``transition_prior`` per row, spread evenly over all ``S`` successors:
  ``T = (n[a, s, s'] + λ/S) / (n[a, s] + λ)``. A row without data is uniform.
* ``dwell[a, s]`` — the mean run length [ticks], shrunk towards the action's mean over all
  states with ``dwell_prior`` pseudo-runs: ``(Σ ticks + κ·d̄_a) / (n[a, s] + κ)``. The tracker
  uses the hazard ``h = 1/dwell`` per tick.
* ``sensor_p[i, s] = P(bit_i = 1 | s)`` — Laplace-smoothed (``sensor_prior`` pseudo-ticks of
  each value): ``(ones + β) / (ticks + 2β)``. The joint ``O[s, o]`` is the product over the four
  pseudo-sensors (*assumption*: the sensors are independent given the state), the same for
  every action.

The planning POMDP (the contract of issue 4; the numbers are :class:`EstimateConfig` fields):
the goal is absorbing under every action (``T[a, goal, goal] = 1``) with reward 0; every other
event costs ``step_cost`` (1) and entering the goal gains ``goal_reward`` (10), so
``R[a, s] = −1 + 10·T[a, s, goal]`` for ``s ≠ goal``; the discount is 0.95 per event; the start
belief is uniform over the non-goal states.

Reward shaping (``shaping``, on by default): the rewards get the potential-based term
``F(s, a) = γ·Σ_s' T[a, s, s']·Φ(s') − Φ(s)`` with ``Φ`` the optimal value of the fully
observable event model (the MDP with the same T, R and γ; ``Φ(goal) = 0``). A state potential
telescopes along every trajectory (``Σ_t γ^t F_t = −Φ(s_0) + γ^N Φ(s_N)``), so it changes the
value of every policy by ``−Φ·b₀`` alone and leaves the optimal POMDP policy as it is (Ng,
Harada & Russell 1999; for beliefs, whose expected potential is linear, the same argument
holds), but it puts the goal's pull into every step's reward: a value function of a few
epochs of exact value iteration then already leads towards the goal instead of only looking
a few events ahead. **Assumption**: measured, the unshaped model needs more epochs than
incremental pruning can finish in a minute to give a policy that reaches the goal
(docs/pipeline.md).

Files: ``model.POMDP`` (Cassandra's format, readable by any POMDP tool) and ``dwell.npz``
(``T`` (A, S, S) the event transitions without the absorbing goal, for the tracker,
``dwell`` (A, S), ``sensor_p`` (4, S), ``counts`` (A, S, S) raw transition counts,
``ticks`` (A, S) and ``runs`` (A, S) raw totals, ``bit_ones`` (S, 4), ``bit_ticks`` (S,), the
coder configuration ``pairs`` (4, 2), ``combine``, ``threshold``, and ``goal``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twolayer.arch.collect import N_ACTIONS, N_SENSORS, RunData, atomic_output
from twolayer.errors import InputError, read_npz
from twolayer.pomdp import POMDP
from twolayer.pomdp.io import read_pomdp, write_pomdp

__all__ = [
    "ACTION_NAMES",
    "EstimateConfig",
    "EstimatedModel",
    "estimate",
    "joint_observations",
    "load_model",
    "mdp_values",
    "planning_pomdp",
    "save_model",
    "smoothed_events",
    "state_names",
]

ACTION_NAMES = ("forward", "left", "right")
"""POMDP action names, in the order of `twolayer.arch.behaviours.Behaviour`."""
_HEADING_LETTERS = "NESW"


def state_names(n_states: int) -> tuple[str, ...]:
    """``p<position><heading letter>``, e.g. state 13 = ``p3E``."""
    return tuple(f"p{s // 4}{_HEADING_LETTERS[s % 4]}" for s in range(n_states))


@dataclass(frozen=True)
class EstimateConfig:
    """Smoothing and the planning problem's rewards (see the module docstring)."""

    transition_prior: float = 0.5
    """λ, Dirichlet pseudo-counts per (a, s) row, spread over S successors [events]."""
    dwell_prior: float = 1.0
    """κ, pseudo-runs of the action's mean dwell time [runs]."""
    sensor_prior: float = 1.0
    """β, Laplace pseudo-ticks per bit value [ticks]."""
    goal_reward: float = 10.0
    """Reward for an event that enters the goal [reward units]."""
    step_cost: float = 1.0
    """Cost of every event outside the goal [reward units]."""
    discount: float = 0.95
    """Discount per event, in (0, 1)."""
    goal: int | None = None
    """The goal state; None = the map's."""
    shaping: bool = True
    """Whether the planning rewards carry the MDP-value potential (module docstring)."""

    def __post_init__(self) -> None:
        for name in ("transition_prior", "dwell_prior", "sensor_prior"):
            if not getattr(self, name) > 0.0:
                raise InputError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0.0 < self.discount < 1.0:
            raise InputError(f"discount must be in (0, 1), got {self.discount}")


@dataclass(frozen=True, eq=False)
class EstimatedModel:
    """The estimated event model and the planning POMDP built from it."""

    pomdp: POMDP
    """The planning POMDP (T, O, R, discount, start of the module docstring)."""
    event_T: NDArray[np.float64]
    """(A, S, S) the estimated event transitions *without* the absorbing goal: what the tracker
    uses (the robot does move on from the goal's cell when it overshoots, and the tracker must
    be able to follow it)."""
    dwell: NDArray[np.float64]
    """(A, S) mean ticks per event."""
    sensor_p: NDArray[np.float64]
    """(4, S) P(bit_i = 1 | s)."""
    goal: int
    """The goal state."""
    counts: NDArray[np.int64]
    """(A, S, S) raw transition counts (zeros when loaded from a bare ``.POMDP``)."""
    coder: dict[str, Any]
    """``{"pairs": ((i, j), ...), "combine": str, "threshold": float}`` of the data."""
    raw: dict[str, NDArray[Any]]
    """The other raw totals saved in ``dwell.npz`` (``ticks``, ``runs``, ``bit_ones``,
    ``bit_ticks``), by name."""

    @property
    def n_states(self) -> int:
        return self.pomdp.n_states

    def event_model(self) -> Any:
        """The core tracker's :class:`~twolayer.arch.tracker.EventModel` of this model."""
        from twolayer.arch.tracker import EventModel

        return EventModel(
            T=np.ascontiguousarray(self.event_T, dtype=np.float64),
            dwell=np.ascontiguousarray(self.dwell, dtype=np.float64),
            sensor_p=np.ascontiguousarray(self.sensor_p, dtype=np.float64),
            goal=int(self.goal),
        )


def joint_observations(sensor_p: NDArray[np.float64]) -> NDArray[np.float64]:
    """(S, 16) ``O[s, o] = Π_i p_i(s)^bit_i (1 − p_i(s))^(1 − bit_i)``, ``o = Σ bit_i 2^i``."""
    sensor_p = np.asarray(sensor_p, dtype=np.float64)
    n_o = 1 << N_SENSORS
    out = np.ones((sensor_p.shape[1], n_o))
    for o in range(n_o):
        for i in range(N_SENSORS):
            out[:, o] *= sensor_p[i] if (o >> i) & 1 else 1.0 - sensor_p[i]
    return out


def mdp_values(
    T: NDArray[np.float64], R: NDArray[np.float64], discount: float, tol: float = 1e-10
) -> NDArray[np.float64]:
    """(S,) the optimal values of the MDP (T (A, S, S), R (A, S), discount), by value
    iteration until the largest change is below ``tol``."""
    v = np.zeros(T.shape[1])
    for _ in range(100_000):
        new = (R + discount * (T @ v)).max(axis=0)
        if np.max(np.abs(new - v)) < tol:
            return new
        v = new
    return v


def planning_pomdp(
    T: NDArray[np.float64],
    sensor_p: NDArray[np.float64],
    goal: int,
    config: EstimateConfig,
) -> POMDP:
    """The planning POMDP of the module docstring from an event model's ``T`` (A, S, S)."""
    T = np.array(T, dtype=np.float64)
    n_a, n_s, _ = T.shape
    T[:, goal, :] = 0.0
    T[:, goal, goal] = 1.0
    O = np.broadcast_to(joint_observations(sensor_p), (n_a, n_s, 1 << N_SENSORS)).copy()
    R = -config.step_cost + config.goal_reward * T[:, :, goal]
    R[:, goal] = 0.0
    if config.shaping:
        phi = mdp_values(T, R, config.discount)
        R = R + config.discount * (T @ phi) - phi[None, :]
    start = np.full(n_s, 1.0 / (n_s - 1))
    start[goal] = 0.0
    return POMDP.from_arrays(
        T,
        O,
        R,
        config.discount,
        start,
        states=state_names(n_s),
        actions=ACTION_NAMES[:n_a],
        observations=tuple(f"o{o}" for o in range(1 << N_SENSORS)),
        sparse=False,
    )


def _coder_dict(coder: Any) -> dict[str, Any]:
    if coder is None:
        from twolayer.arch.config import CoderConfig

        coder = CoderConfig()
    if isinstance(coder, dict):
        return dict(coder)
    return {
        "pairs": tuple(tuple(int(i) for i in p) for p in coder.pairs),
        "combine": str(coder.combine),
        "threshold": float(coder.threshold),
    }


def smoothed_events(
    counts: NDArray[np.int64],
    ticks: NDArray[np.int64],
    runs: NDArray[np.int64],
    fallback_dwell: float,
    config: EstimateConfig,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(T (A, S, S), dwell (A, S)) of the module docstring from raw transition counts
    (A, S, S) and tick and run totals (A, S); an action without any run gets the dwell
    ``fallback_dwell`` [ticks] as its mean."""
    n_s = counts.shape[1]
    lam = config.transition_prior
    T = (counts + lam / n_s) / (counts.sum(axis=2, keepdims=True) + lam)
    total_runs = runs.sum(axis=1)
    per_action = np.where(
        total_runs > 0, ticks.sum(axis=1) / np.maximum(total_runs, 1), fallback_dwell
    )
    kappa = config.dwell_prior
    dwell = np.maximum((ticks + kappa * per_action[:, None]) / (runs + kappa), 1.0)
    return T, dwell


def estimate(
    data: RunData, goal: int, config: EstimateConfig | None = None, *, coder: Any = None
) -> EstimatedModel:
    """The smoothed event model and planning POMDP of ``data`` (see the module docstring).

    ``goal`` is the map's goal state (``config.goal`` overrides it); ``coder`` is the coder
    configuration the data were collected with (recorded in ``dwell.npz``).
    """
    config = config if config is not None else EstimateConfig()
    goal = config.goal if config.goal is not None else goal
    n_s = data.n_states
    if not 0 <= goal < n_s:
        raise InputError(f"goal state {goal} is not in 0..{n_s - 1}")
    counts = data.transition_counts()
    ticks, runs = data.tick_totals()
    T, dwell = smoothed_events(counts, ticks, runs, float(data.timeout), config)
    beta = config.sensor_prior
    sensor_p = ((data.bit_ones + beta) / (data.bit_ticks[:, None] + 2.0 * beta)).T.copy()
    return EstimatedModel(
        pomdp=planning_pomdp(T, sensor_p, goal, config),
        event_T=T,
        dwell=dwell,
        sensor_p=sensor_p,
        goal=int(goal),
        counts=counts,
        coder=_coder_dict(coder),
        raw={
            "ticks": ticks,
            "runs": runs,
            "bit_ones": data.bit_ones.copy(),
            "bit_ticks": data.bit_ticks.copy(),
        },
    )


def save_model(model: EstimatedModel, folder: str | Path) -> tuple[Path, Path]:
    """Write ``model.POMDP`` and ``dwell.npz`` into ``folder`` (each atomically)."""
    folder = Path(folder)
    pomdp_path, dwell_path = folder / "model.POMDP", folder / "dwell.npz"
    with atomic_output(pomdp_path) as tmp:
        write_pomdp(model.pomdp, tmp)
    with atomic_output(dwell_path) as tmp:
        arrays: dict[str, Any] = dict(model.raw)
        np.savez_compressed(
            tmp,
            T=model.event_T,
            dwell=model.dwell,
            sensor_p=model.sensor_p,
            counts=model.counts,
            goal=np.int64(model.goal),
            pairs=np.array(model.coder["pairs"], dtype=np.int64),
            combine=np.str_(model.coder["combine"]),
            threshold=np.float64(model.coder["threshold"]),
            **arrays,
        )
    return pomdp_path, dwell_path


def load_model(folder: str | Path) -> EstimatedModel:
    """Read ``model.POMDP`` and ``dwell.npz`` from ``folder``.

    The ``.POMDP`` may be a user's own (any Cassandra-format model with the same states and
    three actions); its goal is taken from ``dwell.npz``. The tracker uses ``dwell.npz``'s
    ``T`` when it has one of the right shape, else the ``.POMDP``'s.

    Raises:
        InputError: a malformed file, or shapes that do not agree (naming the file).
    """
    folder = Path(folder)
    pomdp_path, dwell_path = folder / "model.POMDP", folder / "dwell.npz"
    pomdp = read_pomdp(pomdp_path).to_dense()
    keys = ("dwell", "sensor_p", "goal", "counts", "pairs", "combine", "threshold")
    raw_keys = ("ticks", "runs", "bit_ones", "bit_ticks")
    z = read_npz(dwell_path, "a dwell-time archive", keys + raw_keys)
    try:
        dwell = np.asarray(z["dwell"], dtype=np.float64)
        sensor_p = np.asarray(z["sensor_p"], dtype=np.float64)
        goal = int(z["goal"])
        counts = np.asarray(z["counts"], dtype=np.int64)
        event_T = np.asarray(z["T"], dtype=np.float64) if "T" in z else None
        coder = {
            "pairs": tuple(tuple(int(i) for i in p) for p in z["pairs"]),
            "combine": str(z["combine"]),
            "threshold": float(z["threshold"]),
        }
        raw = {k: np.asarray(z[k]) for k in raw_keys}
    except (TypeError, ValueError):
        raise InputError(
            "not a dwell-time archive: arrays of the wrong type", path=str(dwell_path)
        ) from None
    n_a, n_s = pomdp.n_actions, pomdp.n_states
    expected = {"dwell": (n_a, n_s), "sensor_p": (N_SENSORS, n_s)}
    for name, arr in (("dwell", dwell), ("sensor_p", sensor_p)):
        if arr.shape != expected[name]:
            raise InputError(
                f"{name} has shape {arr.shape} but {pomdp_path.name} has {n_a} actions and "
                f"{n_s} states: expected {expected[name]}",
                path=str(dwell_path),
            )
    if n_a != N_ACTIONS:
        raise InputError(
            f"the model has {n_a} actions; the architecture needs {N_ACTIONS} "
            "(forward, left, right)",
            path=str(pomdp_path),
        )
    if not 0 <= goal < n_s:
        raise InputError(f"goal {goal} is not in 0..{n_s - 1}", path=str(dwell_path))
    if np.any(dwell <= 0.0) or not np.all(np.isfinite(dwell)):
        raise InputError("dwell times must be finite and > 0", path=str(dwell_path))
    if np.any((sensor_p < 0.0) | (sensor_p > 1.0)):
        raise InputError("sensor probabilities must be in [0, 1]", path=str(dwell_path))
    if counts.shape != (n_a, n_s, n_s):
        counts = np.zeros((n_a, n_s, n_s), dtype=np.int64)
    if event_T is None or event_T.shape != (n_a, n_s, n_s):
        event_T = np.asarray(pomdp.T, dtype=np.float64)
    return EstimatedModel(pomdp, event_T, dwell, sensor_p, goal, counts, coder, raw)
