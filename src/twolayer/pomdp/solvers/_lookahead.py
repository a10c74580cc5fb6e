"""SARSOP's look-ahead: both bounds at a belief and at all its successors, in one numba pass.

:class:`Lookahead` holds the prepared model, the lower bound (an
:class:`~._pointbased.AlphaSet`), the fast informed bound and the sawtooth
:class:`~._pointbased.PointSet`; one call gives, for every child ``τ(b, a, o)``, the maximal
vector and the sawtooth value capped by the informed bound, and the backed-up ``Q`` bounds of
``b``. Its plain-NumPy equivalent is :func:`~._pointbased.expand` +
:func:`~._pointbased.lower_children` + :func:`~._pointbased.sawtooth` (see
:mod:`twolayer.pomdp.reference`). The kernels take the model, the bounds and the scratch
arrays as three named records (:class:`~._pointbased.KernelModel`, :class:`Bounds`,
:class:`Work`).
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numba
import numpy as np
import scipy.sparse as sp

from twolayer.pomdp.solvers._pointbased import (
    AlphaSet,
    KernelModel,
    PointModel,
    PointSet,
    Scratch,
    _predict_stacked,
)

__all__ = ["Bounds", "Lookahead", "Work"]


class Bounds(NamedTuple):
    """The two bounds as the look-ahead kernel reads them."""

    vt: np.ndarray
    """(S, capacity) lower-bound vectors, transposed."""
    n_vec: int
    """Vectors in use (the first columns of ``vt``)."""
    fib_t: np.ndarray
    """(S, A) the fast informed bound, transposed."""
    corner: np.ndarray
    """(S,) the sawtooth's corner values."""
    p_indptr: np.ndarray
    """CSR row pointers of the sawtooth points."""
    p_indices: np.ndarray
    """CSR states of the points, heaviest first in each row."""
    p_inv: np.ndarray
    """``1 / b_i(s)`` of those entries."""
    p_delta: np.ndarray
    """``v_i − c.b_i`` of each point."""
    n_points: int
    """Points in use (0: the informed bound alone)."""


class Work(NamedTuple):
    """Scratch arrays of one solve, zeroed between calls (or ``-1`` for ``pos``)."""

    acc: np.ndarray
    """(A·S,) float accumulator of the sparse row product."""
    mark: np.ndarray
    """(A·S,) bool marks of the touched columns."""
    pos: np.ndarray
    """(S,) int64 row of each state in the successor table, ``-1`` when absent."""


@numba.njit(cache=True)
def _lookahead_kernel(
    b_idx: np.ndarray,
    b_val: np.ndarray,
    model: KernelModel,
    bounds: Bounds,
    work: Work,
    discount: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(lo, up, best, probs, rewards, q_lo, q_up)`` at ``b``: see :meth:`Lookahead.__call__`."""
    t_indptr, t_indices, t_data = model.t_indptr, model.t_indices, model.t_data
    obs, o_indptr, o_indices, o_data = model.obs, model.o_indptr, model.o_indices, model.o_data
    rew = model.rew
    vt, n_vec, fib_t, corner = bounds.vt, bounds.n_vec, bounds.fib_t, bounds.corner
    p_indptr, p_indices, p_inv = bounds.p_indptr, bounds.p_indices, bounds.p_inv
    p_delta, n_points = bounds.p_delta, bounds.n_points
    acc, mark, pos = work.acc, work.mark, work.pos
    n_a, n_s, n_z = obs.shape
    m = n_a * n_z + 1
    cols, vals = _predict_stacked(b_idx, b_val, t_indptr, t_indices, t_data, acc, mark)
    # Distinct states of the successors and of b itself; pos[s] is a state's row in w.
    states = np.empty(cols.shape[0] + b_idx.shape[0], dtype=np.int64)
    n_u = 0
    for c in cols:
        s = c % n_s
        if pos[s] < 0:
            pos[s] = n_u
            states[n_u] = s
            n_u += 1
    for s in b_idx:
        if pos[s] < 0:
            pos[s] = n_u
            states[n_u] = s
            n_u += 1
    probs = np.zeros(m - 1)
    for e in range(cols.shape[0]):
        a = cols[e] // n_s
        for q in range(o_indptr[cols[e]], o_indptr[cols[e] + 1]):
            probs[a * n_z + o_indices[q]] += vals[e] * o_data[q]
    # Only children with positive probability (and b itself, last) get a column.
    col_of = np.full(m, -1, dtype=np.int64)
    used = np.empty(m, dtype=np.int64)
    n_c = 0
    for j in range(m - 1):
        if probs[j] > 0.0:
            col_of[j] = n_c
            used[n_c] = j
            n_c += 1
    col_of[m - 1] = n_c
    used[n_c] = m - 1
    n_c += 1
    wt = np.zeros((n_c, n_u))
    for e in range(cols.shape[0]):
        a = cols[e] // n_s
        s = cols[e] - a * n_s
        u = pos[s]
        for q in range(o_indptr[cols[e]], o_indptr[cols[e] + 1]):
            c = col_of[a * n_z + o_indices[q]]
            if c >= 0:
                wt[c, u] = vals[e] * o_data[q]
    for e in range(b_idx.shape[0]):
        wt[n_c - 1, pos[b_idx[e]]] = b_val[e]
    rewards = np.zeros(n_a)
    for e in range(b_idx.shape[0]):
        for a in range(n_a):
            rewards[a] += rew[a, b_idx[e]] * b_val[e]
    # Lower bound: max_k alpha_k . child. A child of action a has mass at a's successors
    # alone, so when the children are sparse each is summed over its own support; when they
    # are dense (hallway-like beliefs) one BLAS product over the gathered rows is faster.
    n_f = fib_t.shape[1]
    fib = np.zeros((n_c, n_f))
    up_c = np.zeros(n_c)
    lo = np.zeros(m)
    up = np.zeros(m)
    best = np.zeros(m, dtype=np.int64)
    n_nonzero = 0
    for c in range(n_c):
        for u in range(n_u):
            x = wt[c, u]
            if x != 0.0:
                n_nonzero += 1
                s = states[u]
                for k in range(n_f):
                    fib[c, k] += x * fib_t[s, k]
                up_c[c] += x * corner[s]
    if n_vec > 0 and 3 * n_nonzero > n_c * n_u:
        gathered = np.empty((n_u, n_vec))
        for u in range(n_u):
            gathered[u] = vt[states[u], :n_vec]
        table = np.dot(wt, gathered)
        for c in range(n_c):
            kb = 0
            vb = table[c, 0]
            for k in range(1, n_vec):
                if table[c, k] > vb:
                    vb = table[c, k]
                    kb = k
            best[used[c]] = kb
            lo[used[c]] = vb
    elif n_vec > 0:
        scores = np.empty(n_vec)
        for c in range(n_c):
            scores[:] = 0.0
            for u in range(n_u):
                x = wt[c, u]
                if x != 0.0:
                    row = vt[states[u]]
                    for k in range(n_vec):
                        scores[k] += x * row[k]
            kb = 0
            vb = scores[0]
            for k in range(1, n_vec):
                if scores[k] > vb:
                    vb = scores[k]
                    kb = k
            best[used[c]] = kb
            lo[used[c]] = vb
    # Upper bound: the sawtooth over the points, capped by the informed bound.
    # The sawtooth is c.τ + min(0, min_i ratio_i · delta_i), then capped by FIB: start the
    # running minimum ("dip") at the cap, and for each point follow only the columns where
    # it can still go lower (ratio_i ≤ mass of τ, and ratio_i · delta_i < dip needs
    # ratio_i > dip / delta_i).
    w = np.ascontiguousarray(wt.T)
    dip = np.zeros(n_c)
    mass = np.ones(n_c)
    for c in range(n_c):
        fb = fib[c, 0]
        for k in range(1, fib.shape[1]):
            fb = max(fb, fib[c, k])
        dip[c] = min(0.0, fb - up_c[c])
        if c < n_c - 1:
            mass[c] = probs[used[c]]
    # nz_col[nz_ptr[u]:nz_ptr[u + 1]]: the columns with positive mass at state row u. A
    # point's scan starts at its heaviest state (stored first), so only the children with mass
    # there can be alive after the first step.
    nz_ptr = np.zeros(n_u + 1, dtype=np.int64)
    nz_col = np.empty(n_u * n_c, dtype=np.int64)
    n_nz = 0
    for u in range(n_u):
        for c in range(n_c):
            if w[u, c] > 0.0:
                nz_col[n_nz] = c
                n_nz += 1
        nz_ptr[u + 1] = n_nz
    ratios = np.empty(n_c)
    floor = np.empty(n_c)
    alive = np.empty(n_c, dtype=np.int64)
    for i in range(n_points):
        d = p_delta[i]
        q0 = p_indptr[i]
        if d >= 0.0 or q0 == p_indptr[i + 1]:
            continue
        u = pos[p_indices[q0]]
        if u < 0:
            continue
        inv = p_inv[q0]
        n_alive = 0
        for k in range(nz_ptr[u], nz_ptr[u + 1]):
            c = nz_col[k]
            r = w[u, c] * inv
            if r * d < dip[c] and mass[c] * d < dip[c]:
                alive[n_alive] = c
                n_alive += 1
                floor[c] = dip[c] / d
                ratios[c] = r
        for q in range(q0 + 1, p_indptr[i + 1]):
            if n_alive == 0:
                break
            u = pos[p_indices[q]]
            if u < 0:
                n_alive = 0
                break
            inv = p_inv[q]
            kept = 0
            for t in range(n_alive):
                c = alive[t]
                r = w[u, c] * inv
                if r < ratios[c]:
                    ratios[c] = r
                if ratios[c] > floor[c]:
                    alive[kept] = c
                    kept += 1
            n_alive = kept
        for t in range(n_alive):
            c = alive[t]
            dip[c] = min(dip[c], ratios[c] * d)
    for c in range(n_c):
        up[used[c]] = up_c[c] + dip[c]
    for u in range(n_u):
        pos[states[u]] = -1
    q_lo = rewards.copy()
    q_up = rewards.copy()
    for a in range(n_a):
        for o in range(n_z):
            q_lo[a] += discount * lo[a * n_z + o]
            q_up[a] += discount * up[a * n_z + o]
    return lo, up, best, probs, rewards, q_lo, q_up


@numba.njit(cache=True)
def _lookahead_flat(
    b_idx: np.ndarray,
    b_val: np.ndarray,
    t_indptr: np.ndarray,
    t_indices: np.ndarray,
    t_data: np.ndarray,
    obs: np.ndarray,
    o_indptr: np.ndarray,
    o_indices: np.ndarray,
    o_data: np.ndarray,
    rew: np.ndarray,
    vt: np.ndarray,
    n_vec: int,
    fib_t: np.ndarray,
    corner: np.ndarray,
    p_indptr: np.ndarray,
    p_indices: np.ndarray,
    p_inv: np.ndarray,
    p_delta: np.ndarray,
    n_points: int,
    acc: np.ndarray,
    mark: np.ndarray,
    pos: np.ndarray,
    discount: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_lookahead_kernel` called with the three records' fields in their order (the
    Python side splats the records): numba dispatches plain arrays several microseconds
    faster than records, and a small solve makes thousands of these calls."""
    model = KernelModel(t_indptr, t_indices, t_data, obs, o_indptr, o_indices, o_data, rew)
    bounds = Bounds(vt, n_vec, fib_t, corner, p_indptr, p_indices, p_inv, p_delta, n_points)
    return _lookahead_kernel(b_idx, b_val, model, bounds, Work(acc, mark, pos), discount)


@numba.njit(cache=True)
def _corner_round(
    states: np.ndarray,
    model: KernelModel,
    bounds: Bounds,
    c_indptr: np.ndarray,
    c_rows: np.ndarray,
    c_data: np.ndarray,
    work: Work,
    discount: float,
) -> int:
    """Upper backups at the corners ``e_s`` of ``states``, in order, in place (Gauss-Seidel).

    Each lowered corner ``c_s`` at once raises ``delta_i = v_i − c.b_i`` by
    ``(c_s_old − c_s_new) b_i(s)`` for every point with mass at ``s`` (the CSC arrays
    ``c_*`` of the point matrix), so every point keeps its value and the next corner's backup
    already sees the lower corner. Returns the number of corners lowered. ``bounds`` comes
    with ``n_vec = 0``: the lower bound is not needed here.
    """
    corner, p_delta = bounds.corner, bounds.p_delta
    one_idx = np.zeros(1, dtype=np.int64)
    one_val = np.ones(1)
    lowered = 0
    for s in states:
        one_idx[0] = s
        q_up = _lookahead_kernel(one_idx, one_val, model, bounds, work, discount)[6]
        new = q_up.max()
        if new < corner[s] - 1e-12 * (1.0 + abs(corner[s])):
            diff = corner[s] - new
            corner[s] = new
            for k in range(c_indptr[s], c_indptr[s + 1]):
                p_delta[c_rows[k]] += diff * c_data[k]
            lowered += 1
    return lowered


class Lookahead:
    """Both bounds at a belief and at all its successors, in one numba pass.

    Holds the prepared model, the lower bound (:class:`AlphaSet`), the informed bound
    ``fib`` (A, S) and the sawtooth :class:`PointSet` whose corners are ``max_a fib``. The
    plain-NumPy equivalent is :func:`expand` + :func:`lower_children` + :func:`sawtooth`.
    """

    def __init__(self, pm: PointModel, alphas: AlphaSet, fib: np.ndarray) -> None:
        self.pm = pm
        self.model = pm.kernel
        self.alphas = alphas
        self.fib_t = np.ascontiguousarray(np.asarray(fib, dtype=np.float64).T)
        self.points = PointSet(self.fib_t.max(axis=1))
        self.scratch = Scratch(pm)
        self.pos = np.full(pm.n_states, -1, dtype=np.int64)
        self.work = Work(self.scratch.acc, self.scratch.mark, self.pos)

    def bounds(self, lower_only: bool = False) -> Bounds:
        """Both bounds' current arrays as the kernels' record (``lower_only``: no points)."""
        al, ps = self.alphas, self.points
        return Bounds(
            al.vt,
            al.k,
            self.fib_t,
            ps.corner,
            ps.indptr,
            ps.indices,
            ps.inv,
            ps.delta,
            0 if lower_only else ps.n,
        )

    def __call__(
        self, b_idx: np.ndarray, b_val: np.ndarray, *, lower_only: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(lo, up, best, probs, rewards, q_lo, q_up)`` at ``b``.

        ``lo``/``up`` (A·Z + 1,) are the bounds at each unnormalised child ``τ(b, a, o)``
        (column ``a·Z + o``) and, last, at ``b``; ``best`` (A·Z + 1,) the maximal vectors;
        ``probs`` (A·Z,) ``P(o | b, a)``; ``rewards`` (A,) ``R[a] . b``; ``q_lo``/``q_up``
        (A,) the backed-up ``Q`` bounds ``R[a] . b + γ Σ_o bound(τ(b, a, o))``.

        With ``lower_only`` the sawtooth is skipped: ``up`` and ``q_up`` are then only the
        informed bound (still valid upper bounds, but looser), at a fraction of the cost.
        """
        al, ps = self.alphas, self.points
        # The fields of self.bounds(lower_only), inline: this is the solver's hottest call.
        return _lookahead_flat(
            b_idx,
            b_val,
            *self.model,
            al.vt,
            al.k,
            self.fib_t,
            ps.corner,
            ps.indptr,
            ps.indices,
            ps.inv,
            ps.delta,
            0 if lower_only else ps.n,
            *self.work,
            self.pm.discount,
        )

    def child(
        self, b_idx: np.ndarray, b_val: np.ndarray, action: int, observation: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """The normalised successor ``b_ao`` as a sparse pair."""
        pm = self.pm
        cols, vals = _predict_stacked(
            b_idx, b_val, pm.t_indptr, pm.t_indices, pm.t_data, self.scratch.acc, self.scratch.mark
        )
        lo, hi = action * pm.n_states, (action + 1) * pm.n_states
        keep = (cols >= lo) & (cols < hi)
        states = cols[keep] - lo
        mass = vals[keep] * pm.O[action, states, observation]
        pos = mass > 0.0
        return states[pos], mass[pos] / mass[pos].sum()

    def sample_child(
        self, b_idx: np.ndarray, b_val: np.ndarray, action: int, rng: np.random.Generator
    ) -> tuple[int, np.ndarray, np.ndarray]:
        """``(o, b_ao)`` for ``o ~ P(o | b, a)``, the successor as a normalised sparse pair."""
        pm = self.pm
        cols, vals = _predict_stacked(
            b_idx, b_val, pm.t_indptr, pm.t_indices, pm.t_data, self.scratch.acc, self.scratch.mark
        )
        lo, hi = action * pm.n_states, (action + 1) * pm.n_states
        keep = (cols >= lo) & (cols < hi)
        states = cols[keep] - lo
        pred = vals[keep]
        probs = pred @ pm.O[action, states, :]
        # rng.choice(Z, p=probs / probs.sum()) without its checks: the same draw.
        cdf = (probs / probs.sum()).cumsum()
        cdf /= cdf[-1]
        o = int(cdf.searchsorted(rng.random(), side="right"))
        mass = pred * pm.O[action, states, o]
        pos = mass > 0.0
        return o, states[pos], mass[pos] / mass[pos].sum()

    def corner_round(self, states: np.ndarray, deadline: float, *, chunk: int = 256) -> int:
        """Upper backups at the corner beliefs ``e_s`` (Gauss-Seidel, see
        :func:`_corner_round`), in chunks until ``deadline``; returns how many corners dropped.

        ``V̄(e_s) ← max_a R[a, s] + γ Σ_o V̄(τ(e_s, a, o))`` is a valid upper bound whenever
        ``V̄`` is, and a lower corner tightens the sawtooth everywhere.
        """
        pm, ps = self.pm, self.points
        csc = sp.csr_array(
            (ps.data[: ps.nnz], ps.indices[: ps.nnz], ps.indptr[: ps.n + 1]),
            shape=(ps.n, pm.n_states),
        ).tocsc()
        c_indptr = csc.indptr.astype(np.int64)
        c_rows = csc.indices.astype(np.int64)
        c_data = csc.data
        lowered = 0
        for start in range(0, states.shape[0], chunk):
            if time.perf_counter() > deadline:
                break
            lowered += _corner_round(
                np.asarray(states[start : start + chunk], dtype=np.int64),
                self.model,
                self.bounds()._replace(n_vec=0),
                c_indptr,
                c_rows,
                c_data,
                self.work,
                pm.discount,
            )
        return lowered
