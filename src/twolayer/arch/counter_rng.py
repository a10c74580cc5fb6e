"""A counter-based random generator for the particle tracker: splitmix64 of a seed and a
counter.

A draw is a pure function of (seed, tick, index, draw), so a compiled kernel and its NumPy
reference (:mod:`twolayer.arch.reference`) draw the same numbers without sharing a stream,
and a run depends only on its seed, whatever the order in which particles are visited.
The hash is splitmix64 (Steele, Lea & Flood, "Fast splittable pseudorandom number
generators", OOPSLA 2014) of ``seed + (counter + 1) · 0x9E3779B97F4A7C15``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

__all__ = ["MASK21", "STRIDE_BITS", "U21", "U53", "splitmix", "uniform", "uniform3"]

STRIDE_BITS = 22
"""The counter is ``(tick << 22) | (index << 2) | draw``: 2**20 indices, 4 draws each."""


@njit(cache=True, inline="always")
def splitmix(seed: np.uint64, tick: np.uint64, index: Any, draw: np.uint64) -> Any:
    """splitmix64 (Steele, Lea & Flood 2014) of ``seed`` plus the counter
    ``(tick << 22) | (index << 2) | draw`` times the golden-ratio increment; all uint64
    (scalars here; the NumPy reference calls the plain function on arrays of indices)."""
    c = (tick << np.uint64(STRIDE_BITS)) | ((index << np.uint64(2)) | draw)
    z = seed + (c + np.uint64(1)) * np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


U53 = 1.0 / 9007199254740992.0
"""2⁻⁵³: the top 53 bits of a hash as a float in [0, 1)."""
U21 = 1.0 / (1 << 21)
"""2⁻²¹: a 21-bit field of a hash as a float in [0, 1)."""
MASK21 = (1 << 21) - 1
"""The low 21 bits."""


@njit(cache=True, inline="always")
def uniform(seed: np.uint64, tick: int, index: int, draw: int) -> float:
    """A U[0, 1) draw: the top 53 bits of :func:`splitmix` of the counter."""
    z = splitmix(seed, np.uint64(tick), np.uint64(index), np.uint64(draw))
    return float(z >> np.uint64(11)) * U53


@njit(cache=True, inline="always")
def uniform3(seed: np.uint64, tick: int, index: int) -> tuple[float, float, float]:
    """Three U[0, 1) draws on a 2⁻²¹ grid from the bits 43..63, 22..42 and 1..21 of one
    :func:`splitmix` hash (draw 3 of the counter)."""
    z = splitmix(seed, np.uint64(tick), np.uint64(index), np.uint64(3))
    m = np.uint64(MASK21)
    return (
        float(z >> np.uint64(43)) * U21,
        float((z >> np.uint64(22)) & m) * U21,
        float((z >> np.uint64(1)) & m) * U21,
    )
