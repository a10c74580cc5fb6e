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
* :func:`sarsop_trial` and :func:`sarsop_sweep` — one SARSOP trial and one lower-bound
  sweep (``_trials._trial_kernel``, ``_trials._sweep_kernel``), written with the NumPy
  building blocks: every look-ahead done afresh (no snapshots), the point set's and the
  lower bound's own methods, the tree's Python look-ups. :meth:`AlphaSet.prune
  <twolayer.pomdp.solvers._pointbased.AlphaSet.prune>` (scipy's product) is the reference
  of the pruning kernel ``_trials._maximal_vectors``;
* the exact solvers' kernels' references, which live beside those kernels in
  :mod:`twolayer.pomdp.solvers.kernels` and are re-exported here: :func:`cross_sum_reference`,
  :func:`dominated_reference`, :func:`best_at_reference`;
* the Monte-Carlo evaluation's reference is its NumPy path,
  ``twolayer.pomdp.evaluate._returns_numpy``, which also serves policies the kernel does not.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from twolayer.pomdp.solvers._pointbased import (
    PointModel,
    Scratch,
    backed_vector,
    expand,
    lower_children,
)
from twolayer.pomdp.solvers.kernels import (
    best_at_reference,
    cross_sum_reference,
    dominated_reference,
)

if TYPE_CHECKING:
    from twolayer.pomdp.solvers._trials import SearchState

__all__ = [
    "best_at_reference",
    "blind_sweeps",
    "cross_sum_reference",
    "dominated_reference",
    "fib_backup",
    "lookahead",
    "respace_rows",
    "sarsop_sweep",
    "sarsop_trial",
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


_Evaluation = tuple[
    np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, float
]
"""``(lo, up, best, probs, rewards, q_lo, q_up, v_lo, v_up)`` of a look-ahead at a node."""


def _evaluate(state: SearchState, node: int) -> _Evaluation:
    """A fresh look-ahead at ``node`` (lowering its upper point when the backup is tighter):
    ``(lo, up, best, probs, rewards, q_lo, q_up, v_lo, v_up)``."""
    b_idx, b_val = (x.copy() for x in state.tree[node])
    lo, up, best, probs, rewards, q_lo, q_up = state.look(b_idx, b_val)
    state.looks += 1
    v_up = float(up[-1])
    backed = float(q_up.max())
    if backed < v_up - 1e-12 * (1.0 + abs(v_up)):
        state.points.set(node, b_idx, b_val, backed)
        v_up = backed
    return lo, up, best, probs, rewards, q_lo, q_up, float(lo[-1]), v_up


def _add_if_better(state: SearchState, best: np.ndarray, q_lo: np.ndarray, v_lo: float) -> float:
    """The lower-bound half of a backup: the backed vector of the best action if it raises
    the bound at the belief; returns the bound afterwards."""
    pm = state.pm
    a = int(np.argmax(q_lo))
    if q_lo[a] > v_lo + 1e-10 * (1.0 + abs(v_lo)):
        n_z = pm.n_observations
        vec = backed_vector(pm, a, best[a * n_z : (a + 1) * n_z], state.alphas.vt)
        state.alphas.add(vec, a)
        return float(q_lo[a])
    return v_lo


def sarsop_trial(
    state: SearchState, target: float, depth_cap: int, epsilon: float
) -> tuple[int, float, float]:
    """One SARSOP trial on ``state`` (``SearchState.trial``): descend from the root by the
    upper ``Q`` and the largest weighted excess gap until the node's upper bound meets the
    target, then back up the path (both bounds) from the leaf; returns ``(path length,
    lower, upper)`` at the root and leaves the path in ``state.path``."""
    pm, tree = state.pm, state.tree
    g, n_z = pm.discount, pm.n_observations
    node, path = 0, [0]
    for t in range(depth_cap):
        lo, up, _, probs, rewards, q_lo, q_up, v_lo, v_up = _evaluate(state, node)
        level = epsilon * g ** (-t)
        goal = max(target, max(v_lo, float(q_lo.max())) + level)
        if v_up <= goal:
            break
        a = int(np.argmax(q_up))
        cols = slice(a * n_z, (a + 1) * n_z)
        gaps = np.where(
            probs[cols] > 0.0, up[cols] - lo[:-1][cols] - probs[cols] * level / g, -np.inf
        )
        o = int(np.argmax(gaps))
        j = a * n_z + o
        target = (goal - rewards[a] - g * (up[cols].sum() - up[j])) / (g * probs[j])
        child = tree.child(node, j)
        if child < 0:
            child = tree.add(*state.look.child(*tree[node], a, o))
            tree.set_child(node, j, child)
        node = child
        path.append(node)
    lo_root = up_root = 0.0
    for node in reversed(path):
        _, _, best, _, _, q_lo, _, v_lo, up_root = _evaluate(state, node)
        state.backups += 1
        lo_root = _add_if_better(state, best, q_lo, v_lo)
    state.path = np.array(path, dtype=np.int64)
    return len(path), lo_root, up_root


def sarsop_sweep(
    state: SearchState, budget: float, share: float, depth_cap: int, rng: np.random.Generator
) -> int:
    """About ``budget`` lower-bound-only backups on ``state`` (``SearchState.sweep``):
    simulations of the lower bound's policy from the root (each then backed up from its last
    belief) until ``share · budget`` of them, then backups at tree nodes drawn uniformly;
    returns how many were made."""
    al, tree, look = state.alphas, state.tree, state.look

    def backup_lower(b_idx: np.ndarray, b_val: np.ndarray) -> None:
        lo, _, best, _, _, q_lo, _ = look(b_idx, b_val, lower_only=True)
        state.looks += 1
        state.backups += 1
        _add_if_better(state, best, q_lo, float(lo[-1]))

    done = 0
    while done < share * budget:
        b_idx, b_val = (x.copy() for x in tree[0])
        path = [(b_idx, b_val)]
        for _ in range(depth_cap):
            k = int(np.argmax(b_val @ al.vt[b_idx, : al.k]))
            _, n_idx, n_val = look.sample_child(b_idx, b_val, int(al.actions[k]), rng)
            if (
                n_idx.shape == b_idx.shape
                and bool(np.all(n_idx == b_idx))
                and float(np.max(np.abs(n_val - b_val))) <= 1e-12
            ):
                break
            b_idx, b_val = n_idx, n_val
            path.append((b_idx, b_val))
        for b in reversed(path):
            backup_lower(*b)
        for b in path:
            state.visited.append(*b)
        done += len(path)
    rest = int(budget - done)
    if rest > 0 and len(tree) > 1:
        for node in rng.integers(0, len(tree), size=rest):
            backup_lower(*(x.copy() for x in tree[int(node)]))
        done += rest
    return done
