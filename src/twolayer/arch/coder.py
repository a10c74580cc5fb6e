"""The observation coder: 8 IR readings → 4 pseudo-sensors → 4 bits → observation 0..15.

As in the paper's §3, the sensors are grouped in pairs (default: left {0, 1}, front {2, 3},
right {4, 5}, back {6, 7}); a pair's value is the max (or the mean) of its two readings, and
its bit is 1 when that value is at least the threshold. The observation is
``o = Σ_i bit_i · 2^i`` with i = 0 left, 1 front, 2 right, 3 back.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from twolayer.arch.config import CoderConfig
from twolayer.errors import InputError
from twolayer.sim._compiled import entry

__all__ = ["N_OBSERVATIONS", "N_PSEUDO", "CoderConfig", "bits", "bits_nb", "encode", "encode_nb"]

N_PSEUDO = 4
"""Pseudo-sensors (bits) per observation."""
N_OBSERVATIONS = 2**N_PSEUDO
"""Distinct observations."""


def _readings(readings: np.ndarray) -> np.ndarray:
    r = np.asarray(readings, dtype=float)
    if r.ndim not in (1, 2) or r.shape[-1] != 8:
        raise InputError(f"readings must have shape (8,) or (K, 8), got {r.shape}")
    return r


def bits(readings: np.ndarray, config: CoderConfig | None = None) -> np.ndarray:
    """The 4 bits of readings (8,) → (4,) uint8, or of a batch (K, 8) → (K, 4) uint8."""
    config = CoderConfig() if config is None else config
    r = _readings(readings)
    pairs = r[..., config.pair_array()]  # (..., 4, 2)
    value = pairs.max(axis=-1) if config.combine == "max" else pairs.mean(axis=-1)
    return (value >= config.threshold).astype(np.uint8)


def encode(readings: np.ndarray, config: CoderConfig | None = None) -> int | np.ndarray:
    """The observation of readings (8,) → int, or of a batch (K, 8) → (K,) int64."""
    b = bits(readings, config).astype(np.int64)
    o = (b << np.arange(N_PSEUDO, dtype=np.int64)).sum(axis=-1)
    return int(o) if b.ndim == 1 else o


@njit(cache=True)
def bits_nb(
    readings: np.ndarray, pairs: np.ndarray, combine: int, threshold: float, out: np.ndarray
) -> None:
    """Compiled :func:`bits` of readings (8,) into ``out`` (4,): ``pairs`` (4, 2) int64,
    ``combine`` 0 = max, 1 = mean (:attr:`CoderConfig.combine_code`)."""
    for i in range(N_PSEUDO):
        a = readings[pairs[i, 0]]
        b = readings[pairs[i, 1]]
        value = max(a, b) if combine == 0 else 0.5 * (a + b)
        out[i] = 1 if value >= threshold else 0


@njit(cache=True)
def encode_nb(readings: np.ndarray, pairs: np.ndarray, combine: int, threshold: float) -> int:
    """Compiled :func:`encode` of readings (8,) (arguments as :func:`bits_nb`)."""
    o = 0
    for i in range(N_PSEUDO):
        a = readings[pairs[i, 0]]
        b = readings[pairs[i, 1]]
        value = max(a, b) if combine == 0 else 0.5 * (a + b)
        if value >= threshold:
            o += 1 << i
    return o


# The Python callers of these kernels call them through their entries (numba's dispatcher, or
# the module compiled ahead of time by `twolayer compile`: twolayer/sim/_compiled.py).
encode_nb_entry = entry(encode_nb)
