"""Plain NumPy references of the learner's compiled kernels (the test oracles), which are
also the vectorised forms for use from Python.

* :func:`discretise`: :func:`twolayer.rl.discretise.discretise_nb` (8 IR readings → a table
  row), for one reading vector or a batch;
* :func:`choose`: :func:`twolayer.rl.qlearning.choose_nb` (the ε-greedy choice from one
  uniform draw); :func:`is_greedy`: :func:`twolayer.rl.qlearning.is_greedy_nb`;
* :func:`q_update`: :func:`twolayer.rl.qlearning.q_update_nb` (one Q-learning update);
* :func:`q_trace_update`: :func:`twolayer.rl.qlearning.q_trace_update_nb` (one Q(λ) update
  with a replacing trace, here a list of [s, a, e]).
"""

from __future__ import annotations

import numpy as np

from twolayer.errors import InputError
from twolayer.rl.discretise import N_READINGS, check_edges
from twolayer.rl.qlearning import TRACE_FLOOR, TRACE_SIZE

__all__ = ["choose", "discretise", "is_greedy", "q_trace_update", "q_update"]


def discretise(readings: np.ndarray, edges: tuple[float, ...] | np.ndarray) -> np.ndarray | int:
    """The row index of readings (8,) → int, or of a batch (K, 8) → (K,) int64 (NumPy).

    The plain-NumPy reference of :func:`twolayer.rl.discretise.discretise_nb`.
    """
    e = check_edges(edges)
    r = np.asarray(readings, dtype=float)
    if r.shape[-1] != N_READINGS:
        raise InputError(f"readings must have 8 values in the last axis, got shape {r.shape}")
    levels = np.searchsorted(e, r, side="right")
    weights = (len(e) + 1) ** np.arange(N_READINGS, dtype=np.int64)
    rows = (levels.astype(np.int64) * weights).sum(axis=-1)
    return int(rows) if r.ndim == 1 else rows


def choose(row: np.ndarray, u: float, epsilon: float) -> int:
    """NumPy reference of :func:`twolayer.rl.qlearning.choose_nb`."""
    row = np.asarray(row, dtype=float)
    if u < epsilon:
        return min(int(u / epsilon * row.size), row.size - 1)
    return int(np.argmax(row))


def is_greedy(row: np.ndarray, a: int) -> bool:
    """NumPy reference of :func:`twolayer.rl.qlearning.is_greedy_nb`."""
    row = np.asarray(row, dtype=float)
    return bool(row[a] >= row.max())


def q_update(
    table: np.ndarray,
    s: int,
    a: int,
    reward: float,
    s_next: int,
    alpha: float,
    gamma: float,
    terminal: bool,
) -> float:
    """NumPy reference of :func:`twolayer.rl.qlearning.q_update_nb` (updates ``table`` in place)."""
    target = reward if terminal else reward + gamma * float(np.max(table[s_next]))
    delta = target - float(table[s, a])
    table[s, a] += alpha * delta
    return delta


def q_trace_update(
    table: np.ndarray,
    s: int,
    a: int,
    reward: float,
    s_next: int,
    alpha: float,
    gamma: float,
    lam: float,
    terminal: bool,
    consistent: bool,
    trace: list[list[float]],
) -> float:
    """NumPy reference of :func:`twolayer.rl.qlearning.q_trace_update_nb`; ``trace`` is a
    list of [s, a, e] in insertion order, updated in place."""
    if terminal:
        target = reward
    else:
        after = float(table[s, a]) if consistent and s_next == s else float(np.max(table[s_next]))
        target = reward + gamma * after
    delta = target - float(table[s, a])
    for entry in trace:
        if entry[0] == s and entry[1] == a:
            entry[2] = 1.0
            break
    else:
        if len(trace) == TRACE_SIZE:
            trace.pop(0)
        trace.append([s, a, 1.0])
    for entry in trace:
        table[int(entry[0]), int(entry[1])] += alpha * delta * entry[2]
        entry[2] *= gamma * lam
    trace[:] = [] if terminal else [e for e in trace if e[2] >= TRACE_FLOOR]
    return delta
