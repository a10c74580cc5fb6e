"""Plain-NumPy references of the numba kernels of :mod:`twolayer.pomdp` (the test oracles).

Written for clarity, not speed; the tests hold each kernel equal to its reference here:

* :func:`blind_sweeps` — the blind-policy sweeps of
  :func:`~twolayer.pomdp.solvers._pointbased.blind_lower_bound`, with scipy's sparse
  products summed in the same order (equal to the last bit);
* :func:`fib_backup` — one sweep of the fast informed bound (``_fib_kernel``);
* :func:`sawtooth_reference` — the sawtooth upper bound (``_sawtooth_kernel``);
* :func:`respace_rows` — the in-place re-spacing of the lower bound's storage when it grows
  or shrinks (``_respace_rows``);
* :func:`lookahead` — both bounds at every child of a belief, SARSOP's fused look-ahead
  (``_lookahead._lookahead_kernel``), from the point-based backup's NumPy parts;
* the exact solvers' kernels' references, which live beside those kernels in
  :mod:`twolayer.pomdp.solvers.kernels` and are re-exported here: :func:`cross_sum_reference`,
  :func:`dominated_reference`, :func:`best_at_reference`;
* the Monte-Carlo evaluation's reference is its NumPy path,
  ``twolayer.pomdp.evaluate._returns_numpy``, which also serves policies the kernel does not.
"""

from __future__ import annotations

import numpy as np

from twolayer.pomdp.solvers._pointbased import (
    PointModel,
    Scratch,
    expand,
    lower_children,
)
from twolayer.pomdp.solvers.kernels import (
    best_at_reference,
    cross_sum_reference,
    dominated_reference,
)

__all__ = [
    "best_at_reference",
    "blind_sweeps",
    "cross_sum_reference",
    "dominated_reference",
    "fib_backup",
    "lookahead",
    "respace_rows",
    "sawtooth_reference",
]


def blind_sweeps(pm: PointModel, alpha: np.ndarray, sweeps: int) -> np.ndarray:
    """``sweeps`` sweeps ``α_a ← R[a] + γ T[a] α_a`` of the (A, S) vectors ``alpha``."""
    for _ in range(sweeps):
        alpha = np.stack(
            [pm.R[a] + pm.discount * (pm.T[a] @ alpha[a]) for a in range(pm.n_actions)]
        )
    return alpha


def fib_backup(pm: PointModel, alpha: np.ndarray) -> np.ndarray:
    """One sweep of the fast informed bound (Hauskrecht 2000, eq. 14), (A, S) → (A, S)::

    α'_a(s) = R[a, s] + γ Σ_o max_a' Σ_s' T[a][s, s'] O[a][s', o] α_a'(s')
    """
    n_a, n_s, n_z = pm.n_actions, pm.n_states, pm.n_observations
    out = np.empty_like(alpha)
    for a in range(n_a):
        # y[s', o, a'] = O[a][s', o] α_a'(s'), then one sparse product with T[a].
        y = pm.O[a][:, :, None] * alpha.T[:, None, :]
        proj = (pm.T[a] @ y.reshape(n_s, n_z * n_a)).reshape(n_s, n_z, n_a)
        out[a] = pm.R[a] + pm.discount * proj.max(axis=2).sum(axis=1)
    return out


def sawtooth_reference(
    beliefs: np.ndarray, corner: np.ndarray, points: np.ndarray, values: np.ndarray
) -> np.ndarray:
    """The sawtooth bound at each row of ``beliefs`` (m, S): corner values ``corner`` (S,),
    point beliefs ``points`` (N, S) with upper values ``values`` (N,)."""
    beliefs = np.atleast_2d(np.asarray(beliefs, dtype=np.float64))
    points = np.atleast_2d(np.asarray(points, dtype=np.float64))
    base = beliefs @ corner
    out = base.copy()
    for p, v in zip(points, values, strict=True):
        d = v - p @ corner
        if d >= 0.0:
            continue
        supp = p > 0.0
        ratio = np.min(beliefs[:, supp] / p[supp], axis=1)
        out = np.minimum(out, base + ratio * d)
    return out


def lookahead(
    pm: PointModel,
    alphas_t: np.ndarray,
    fib: np.ndarray,
    points: np.ndarray,
    values: np.ndarray,
    belief: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bounds at every unnormalised child ``τ(b, a, o)`` of the dense belief ``belief``
    (S,): ``(lo (A·Z,), up (A·Z,), probs (A·Z,))``, with the lower bound ``alphas_t`` (S, K),
    the informed bound ``fib`` (A, S) and the sawtooth points ``points`` (N, S) / ``values``
    (N,) over the corners ``max_a fib``. Children of zero probability have no meaning."""
    idx = np.flatnonzero(belief > 0.0)
    ch = expand(pm, idx, belief[idx], Scratch(pm))
    lo, _ = lower_children(alphas_t, ch)
    taus = np.zeros((ch.weights.shape[1], pm.n_states))
    taus[:, ch.states] = ch.weights.T
    corner = fib.max(axis=0)
    up = np.minimum(sawtooth_reference(taus, corner, points, values), np.max(taus @ fib.T, axis=1))
    return lo, up, ch.probs.ravel()


def respace_rows(flat: np.ndarray, n_rows: int, old: int, new: int, k: int) -> np.ndarray:
    """The flat (n_rows · new,) array whose rows of ``new`` entries begin with the first
    ``k`` entries of the rows of ``flat`` read as (n_rows, old); the rest as in ``flat``
    where the rows were not moved over it."""
    out = np.array(flat[: n_rows * new] if new <= old else np.resize(flat, n_rows * new))
    rows = np.asarray(flat[: n_rows * old]).reshape(n_rows, old)[:, :k].copy()
    out.reshape(n_rows, new)[:, :k] = rows
    return out
