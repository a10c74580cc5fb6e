"""IR readings → one row index of a Q-table.

Each of the 8 readings [raw units, 0..1023] falls into one of ``B = len(edges) + 1`` levels
(level j when ``edges[j-1] <= reading < edges[j]``; the edges are ascending), and the 8 levels
are the digits of a base-B number with sensor 0 as the least significant digit:
``row = Σ_k level_k · B^k``, so a table has ``B^8`` rows.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from twolayer.errors import InputError
from twolayer.sim._compiled import entry

__all__ = ["N_READINGS", "check_edges", "discretise_nb", "n_rows"]

N_READINGS = 8
"""Readings per tick (the Khepera's 8 IR sensors)."""


def check_edges(edges: tuple[float, ...] | np.ndarray) -> np.ndarray:
    """The bin edges as a float64 array (E,), checked: finite, strictly ascending, E ≥ 1.

    Raises:
        InputError: the edges are empty, not finite or not strictly ascending.
    """
    arr = np.asarray(edges, dtype=float).ravel()
    if arr.size == 0:
        raise InputError("the discretisation needs at least one bin edge")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"bin edges must be finite, got {arr.tolist()}")
    if np.any(np.diff(arr) <= 0):
        raise InputError(f"bin edges must be strictly ascending, got {arr.tolist()}")
    return np.ascontiguousarray(arr)


def n_rows(edges: tuple[float, ...] | np.ndarray) -> int:
    """Number of table rows ``(len(edges) + 1) ** 8``."""
    return (len(check_edges(edges)) + 1) ** N_READINGS


@njit(cache=True)
def discretise_nb(readings: np.ndarray, edges: np.ndarray) -> int:
    """The row index of readings (8,) with ascending edges (E,) (compiled)."""
    base = edges.shape[0] + 1
    row = 0
    scale = 1
    for k in range(readings.shape[0]):
        value = readings[k]
        level = 0
        while level < edges.shape[0] and value >= edges[level]:
            level += 1
        row += level * scale
        scale *= base
    return row


# The Python callers of these kernels call them through their entries (numba's dispatcher, or
# the module compiled ahead of time by `twolayer compile`: twolayer/sim/_compiled.py).
discretise_nb_entry = entry(discretise_nb)
