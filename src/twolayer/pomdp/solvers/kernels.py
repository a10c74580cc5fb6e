"""Kernels of the exact dynamic-programming backup, named after the operations of the papers.

One exact backup of a value function ``V = {alpha_k}`` (Smallwood & Sondik 1973; notation of
Cassandra, Littman & Zhang 1997, "Incremental pruning")::

    projection   Gamma^{a,o} = { R[a]/Z + gamma * T[a] diag(O[a][:, o]) alpha  :  alpha in V }
    cross-sum    A (+) B     = { x + y  :  x in A, y in B }
    Gamma^a      = (+)_o Gamma^{a,o}
    V'           = prune( U_a Gamma^a )

``prune`` keeps the *parsimonious* subset: the vectors that are strictly best somewhere on the
belief simplex (:func:`lark_filter`). It runs in three passes, cheapest first:

1. probe pass — the best vector at each corner of the simplex and at each probe belief given
   by the caller (earlier witness points) is kept without an LP when it wins there by more
   than ``max(epsilon, tol)`` (near-ties are left to the LP);
2. :func:`dominated` — pointwise dominance (a vector no better than another anywhere), on
   the vectors that no probe winner already covers;
3. Lark's filter (White 1991): for each remaining candidate one LP
   (:func:`game_simplex`, certified, HiGHS behind it) finds the belief where it beats the
   kept set by the most; if that advantage exceeds ``max(epsilon, tol)``, the vector that is
   best there among the candidates (lexicographic tie-break, so that it is a true member of
   the parsimonious set) joins the kept set, otherwise the candidate is dropped.

With ``epsilon > 0`` (epsilon-pruning) every dropped vector ``x`` satisfies
``max_b x.b - K(b) <= epsilon`` for the kept set ``K``, so ``0 <= F(b) - K(b) <= epsilon``
where ``F`` is the unpruned set: the pruned value function is at most ``epsilon`` below.

Array conventions: a vector set is ``(K, S)`` float64 (row ``k`` = alpha_k over states), a
belief set ``(M, S)``. The numba kernels have plain-NumPy references (``*_reference``) that the
tests check them against.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numba import njit

if TYPE_CHECKING:
    from twolayer.pomdp.solvers.lp import RegionLP


__all__ = [
    "CERTIFY_GAP",
    "DEFAULT_TOL",
    "Pruned",
    "accepted",
    "best_at",
    "best_at_reference",
    "certify",
    "cross_sum",
    "cross_sum_reference",
    "dominated",
    "dominated_reference",
    "game_simplex",
    "game_simplex_reference",
    "lark_filter",
    "lark_filter_reference",
    "max_min_distance",
    "projection",
    "projection_operators",
]

DEFAULT_TOL = 1e-9
"""Absolute tolerance on values: ties, near-duplicates and the smallest advantage kept."""


# ---- projection --------------------------------------------------------------------------
def projection_operators(T: np.ndarray, O: np.ndarray, discount: float) -> np.ndarray:
    """``M[a, o] = gamma * T[a] diag(O[a][:, o])``: (A, Z, S, S) from T (A, S, S), O (A, S, Z)."""
    return discount * np.einsum("ast,atz->azst", T, O)


def projection(operators: np.ndarray, R: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """The projection sets ``Gamma[a, o, k] = R[a]/Z + M[a, o] @ vectors[k]``: (A, Z, K, S).

    ``operators`` (A, Z, S, S) from :func:`projection_operators`, ``R`` (A, S), ``vectors``
    (K, S).
    """
    n_z = operators.shape[1]
    out = np.einsum("azst,kt->azks", operators, vectors)
    out += (R / n_z)[:, None, None, :]
    return out


# ---- cross-sum ---------------------------------------------------------------------------
@njit(cache=True)
def _cross_sum(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    n_a, n_s = a.shape
    n_b = b.shape[0]
    out = np.empty((n_a * n_b, n_s))
    for i in range(n_a):
        for j in range(n_b):
            row = i * n_b + j
            for s in range(n_s):
                out[row, s] = a[i, s] + b[j, s]
    return out


def cross_sum(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``A (+) B`` as (|A|·|B|, S); row ``i·|B| + j`` is ``a[i] + b[j]``."""
    return _cross_sum(np.ascontiguousarray(a, np.float64), np.ascontiguousarray(b, np.float64))


def cross_sum_reference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """NumPy reference for :func:`cross_sum`."""
    return (a[:, None, :] + b[None, :, :]).reshape(-1, a.shape[1])


# ---- pointwise dominance -----------------------------------------------------------------
@njit(cache=True)
def _dominated(v: np.ndarray, tol: float) -> np.ndarray:
    n, n_s = v.shape
    out = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        for j in range(n):
            if j == i or out[j]:
                continue
            # Does j dominate i (v[j] >= v[i] - tol everywhere)?  Is i also >= j - tol?
            covers = True
            equal = True
            for s in range(n_s):
                d = v[j, s] - v[i, s]
                if d < -tol:
                    covers = False
                    break
                if d > tol:
                    equal = False
            if covers and (not equal or j < i):
                out[i] = True
                break
    return out


def dominated(vectors: np.ndarray, tol: float = DEFAULT_TOL) -> np.ndarray:
    """(K,) bool: vector ``i`` is pointwise dominated by a vector that is kept.

    ``j`` dominates ``i`` when ``v[j] >= v[i] - tol`` in every state; of vectors equal within
    ``tol`` the lowest index is kept. A vector already found dominated does not dominate
    others, so the kept set is never empty and covers every dropped vector within ``tol``.
    """
    return _dominated(np.ascontiguousarray(vectors, np.float64), float(tol))


def dominated_reference(vectors: np.ndarray, tol: float = DEFAULT_TOL) -> np.ndarray:
    """NumPy reference for :func:`dominated` (same sequential rule, vectorised inner test)."""
    v = np.asarray(vectors, dtype=np.float64)
    n = v.shape[0]
    out = np.zeros(n, dtype=bool)
    for i in range(n):
        diff = v - v[i]
        covers = np.all(diff >= -tol, axis=1)
        equal = np.all(np.abs(diff) <= tol, axis=1)
        ok = covers & (~equal | (np.arange(n) < i)) & ~out
        ok[i] = False
        out[i] = bool(ok.any())
    return out


# ---- best vector at given beliefs --------------------------------------------------------
@njit(cache=True)
def _best_at(v: np.ndarray, beliefs: np.ndarray, tol: float) -> np.ndarray:
    n, n_s = v.shape
    m = beliefs.shape[0]
    values = beliefs @ v.T
    out = np.empty(m, dtype=np.int64)
    for p in range(m):
        top = values[p, 0]
        for k in range(1, n):
            if values[p, k] > top:
                top = values[p, k]
        best = -1
        for k in range(n):
            if values[p, k] < top - tol:
                continue
            if best < 0:
                best = k
                continue
            # Lexicographic tie-break: the larger vector in the first differing state wins.
            for s in range(n_s):
                if v[k, s] > v[best, s]:
                    best = k
                    break
                if v[k, s] < v[best, s]:
                    break
        out[p] = best
    return out


def best_at(vectors: np.ndarray, beliefs: np.ndarray, tol: float = DEFAULT_TOL) -> np.ndarray:
    """(M,) index of the best vector at each belief (K, S) x (M, S).

    Among vectors within ``tol`` of the maximum the lexicographically largest wins; that
    vector always belongs to the parsimonious set (Littman 1994), which makes the corner and
    witness-point passes safe. Of identical vectors the lowest index wins.
    """
    return _best_at(
        np.ascontiguousarray(vectors, np.float64),
        np.ascontiguousarray(beliefs, np.float64),
        float(tol),
    )


def best_at_reference(
    vectors: np.ndarray, beliefs: np.ndarray, tol: float = DEFAULT_TOL
) -> np.ndarray:
    """NumPy reference for :func:`best_at`."""
    v = np.asarray(vectors, dtype=np.float64)
    values = np.asarray(beliefs, dtype=np.float64) @ v.T
    out = np.empty(values.shape[0], dtype=np.int64)
    for p, row in enumerate(values):
        ties = np.flatnonzero(row >= row.max() - tol)
        # np.lexsort sorts by the last key first: states in reverse order, and below them
        # the negated index, so that of identical vectors the lowest index comes last.
        order = np.lexsort(np.vstack([-ties, v[ties].T[::-1]]))
        out[p] = ties[order[-1]]
    return out


# ---- distances between sets --------------------------------------------------------------
@njit(cache=True)
def max_min_distance(a: np.ndarray, b: np.ndarray) -> float:
    """``max_i min_j ||a[i] - b[j]||_inf`` for (K, S) and (L, S).

    With ``d = max(max_min_distance(a, b), max_min_distance(b, a))``,
    ``|max_i a[i].x - max_j b[j].x| <= d`` for every belief ``x``: a cheap upper bound on the
    Bellman residual without an LP.
    """
    worst = 0.0
    for i in range(a.shape[0]):
        nearest = np.inf
        for j in range(b.shape[0]):
            d = 0.0
            for s in range(a.shape[1]):
                e = abs(a[i, s] - b[j, s])
                if e > d:
                    d = e
                    if d >= nearest:
                        break
            if d < nearest:
                nearest = d
        if nearest > worst:
            worst = nearest
    return worst


# ---- the region LP's fast path ----------------------------------------------------------
CERTIFY_GAP = 1e-11
"""Largest ``upper - lower`` (value units) at which a fast solve's advantage is accepted."""

_PRICE_TOL = 1e-11
"""Smallest reduced cost that lets a column enter the basis."""
_PIVOT_TOL = 1e-12
"""Smallest entry of the entering column that may be pivoted on."""

OK, ITERATION_CAP, BREAKDOWN = 0, 1, 2
"""Status codes of :func:`game_simplex`."""


def iteration_cap(n_states: int) -> int:
    """Pivots allowed to one fast solve: far above the ``S`` to ``2 S`` it usually takes."""
    return 50 + 20 * int(n_states)


# ---- the fast path -----------------------------------------------------------------------
@njit(cache=True)
def _invert(m: np.ndarray, out: np.ndarray) -> bool:
    """``out = m^-1`` by Gauss-Jordan with partial pivoting; False if ``m`` is singular."""
    n = m.shape[0]
    work = m.copy()
    out[:, :] = 0.0
    for r in range(n):
        out[r, r] = 1.0
    for k in range(n):
        p = k
        for r in range(k + 1, n):
            if abs(work[r, k]) > abs(work[p, k]):
                p = r
        if abs(work[p, k]) < 1e-14:
            return False
        if p != k:
            for s in range(n):
                work[k, s], work[p, s] = work[p, s], work[k, s]
                out[k, s], out[p, s] = out[p, s], out[k, s]
        f = work[k, k]
        for s in range(n):
            work[k, s] /= f
            out[k, s] /= f
        for r in range(n):
            if r != k and work[r, k] != 0.0:
                g = work[r, k]
                for s in range(n):
                    work[r, s] -= g * work[k, s]
                    out[r, s] -= g * out[k, s]
    return True


@njit(cache=True)
def _refactor(
    w: np.ndarray, n: int, top: np.ndarray, basic: np.ndarray, binv: np.ndarray, xb: np.ndarray
) -> bool:
    """Recompute the basis inverse and the basic solution from the basis columns."""
    n_s = top.shape[0]
    basis = np.zeros((n_s, n_s))
    for r in range(n_s):
        q = basic[r]
        if q < n:
            for s in range(n_s):
                basis[s, r] = top[s] - w[q, s]
        else:
            basis[q - n, r] = 1.0
    fresh = np.empty((n_s, n_s))
    if not _invert(basis, fresh):
        return False
    binv[:, :] = fresh
    for r in range(n_s):
        xb[r] = max(0.0, np.sum(fresh[r]))  # B^-1 times the right-hand side of ones
    return True


_REFACTORS = 2
"""Fresh basis inverses allowed per solve, each when the updated one claims optimality."""


@njit(cache=True)
def _game_simplex(
    w: np.ndarray,
    n: int,
    c: np.ndarray,
    belief: np.ndarray,
    mix: np.ndarray,
    max_iter: int,
) -> int:
    n_s = c.shape[0]
    shift = 0.0
    for j in range(n):
        for s in range(n_s):
            d = w[j, s] - c[s]
            if d > shift:
                shift = d
    shift += 1.0
    top = np.empty(n_s)  # column j of the LP is top - w[j]
    for s in range(n_s):
        top[s] = c[s] + shift
    binv = np.eye(n_s)
    xb = np.ones(n_s)
    basic = np.empty(n_s, dtype=np.int64)
    in_basis = np.zeros(n + n_s, dtype=np.bool_)
    for r in range(n_s):
        basic[r] = n + r  # slack r
        in_basis[n + r] = True
    cb = np.zeros(n_s)
    pi = np.zeros(n_s)
    a_q = np.empty(n_s)
    col = np.empty(n_s)
    optimal = False
    refactors = 0
    for it in range(max_iter):
        bland = it >= max_iter // 2
        for s in range(n_s):
            acc = 0.0
            for r in range(n_s):
                acc += cb[r] * binv[r, s]
            pi[s] = acc
        base = 1.0
        for s in range(n_s):
            base -= pi[s] * top[s]
        q = -1
        best = _PRICE_TOL
        reduced = np.dot(w[:n], pi)  # plus base: the reduced costs of the structurals
        for j in range(n):
            d = base + reduced[j]
            if d > best and not in_basis[j]:
                q = j
                best = d
                if bland:
                    break
        if q < 0 or not bland:
            for s in range(n_s):
                if -pi[s] > best and not in_basis[n + s]:
                    q = n + s
                    best = -pi[s]
                    if bland:
                        break
        if q < 0:
            # Claimed optimal: confirm with a fresh basis inverse (the updated one drifts).
            if refactors < _REFACTORS and _refactor(w, n, top, basic, binv, xb):
                refactors += 1
                fresh = np.zeros(n_s)
                for s in range(n_s):
                    for r in range(n_s):
                        fresh[s] += cb[r] * binv[r, s]
                moved = np.max(np.abs(fresh - pi)) > _PRICE_TOL
                pi[:] = fresh
                if moved:
                    continue
            optimal = True
            break
        if q < n:
            for s in range(n_s):
                a_q[s] = top[s] - w[q, s]
        else:
            a_q[:] = 0.0
            a_q[q - n] = 1.0
        for r in range(n_s):
            acc = 0.0
            for s in range(n_s):
                acc += binv[r, s] * a_q[s]
            col[r] = acc
        p = -1
        ratio = np.inf
        for r in range(n_s):
            if col[r] > _PIVOT_TOL:
                t = xb[r] / col[r]
                if t < ratio or (bland and t == ratio and basic[r] < basic[p]):
                    ratio = t
                    p = r
        if p < 0:
            return BREAKDOWN
        piv = col[p]
        for s in range(n_s):
            binv[p, s] /= piv
        xb[p] /= piv
        for r in range(n_s):
            if r != p and col[r] != 0.0:
                f = col[r]
                for s in range(n_s):
                    binv[r, s] -= f * binv[p, s]
                xb[r] -= f * xb[p]
        in_basis[basic[p]] = False
        in_basis[q] = True
        basic[p] = q
        cb[p] = 1.0 if q < n else 0.0
    if not optimal:
        return ITERATION_CAP
    total_y = 0.0
    mix[:n] = 0.0
    for r in range(n_s):
        if basic[r] < n and xb[r] > 0.0:
            mix[basic[r]] = xb[r]
            total_y += xb[r]
    total_u = 0.0
    for s in range(n_s):
        u = pi[s] if pi[s] > 0.0 else 0.0
        belief[s] = u
        total_u += u
    if total_y <= 0.0 or total_u <= 0.0:
        return BREAKDOWN
    for j in range(n):
        mix[j] /= total_y
    for s in range(n_s):
        belief[s] /= total_u
    return OK


def game_simplex(
    w: np.ndarray, c: np.ndarray, max_iter: int | None = None
) -> tuple[int, np.ndarray, np.ndarray]:
    """``(status, belief (S,), mix (K,))`` of the region LP of ``c`` (S,) over ``w`` (K, S).

    ``belief`` is the belief player's optimal strategy (the witness belief), ``mix`` the
    vector player's (weights on the rows of ``w``); status 0 = optimal, 1 = iteration cap,
    2 = numerical breakdown (the strategies are then meaningless).
    """
    w = np.ascontiguousarray(w, np.float64)
    c = np.ascontiguousarray(c, np.float64)
    belief = np.empty(c.size)
    mix = np.empty(w.shape[0])
    cap = iteration_cap(c.size) if max_iter is None else int(max_iter)
    status = _game_simplex(w, w.shape[0], c, belief, mix, cap)
    return int(status), belief, mix


def game_simplex_reference(
    w: np.ndarray, c: np.ndarray, max_iter: int | None = None
) -> tuple[int, np.ndarray, np.ndarray]:
    """NumPy reference for :func:`game_simplex`: the same pivots, vectorised."""
    w = np.asarray(w, np.float64)
    c = np.asarray(c, np.float64)
    n, n_s = w.shape
    cap = iteration_cap(n_s) if max_iter is None else int(max_iter)
    top = c + (max(0.0, float(np.max(w - c))) + 1.0)
    a = np.hstack([(top[None, :] - w).T, np.eye(n_s)])  # (S, K + S): structurals, slacks
    cost = np.r_[np.ones(n), np.zeros(n_s)]
    basic = np.arange(n, n + n_s)
    binv = np.eye(n_s)
    xb = np.ones(n_s)
    refactors = 0
    it = 0
    while it < cap:
        bland = it >= cap // 2
        pi = cost[basic] @ binv
        reduced = cost - pi @ a
        reduced[basic] = -np.inf
        entering = np.flatnonzero(reduced > _PRICE_TOL)
        if entering.size == 0:
            if refactors < _REFACTORS:
                basis = a[:, basic]
                if abs(np.linalg.det(basis)) > 0.0:
                    refactors += 1
                    binv = np.linalg.inv(basis)
                    xb = np.clip(binv.sum(axis=1), 0.0, None)
                    fresh = cost[basic] @ binv
                    if np.max(np.abs(fresh - pi)) > _PRICE_TOL:
                        it += 1
                        continue
                    pi = fresh
            y = np.zeros(n)
            structural = (basic < n) & (xb > 0.0)
            y[basic[structural]] = xb[structural]
            u = np.clip(pi, 0.0, None)
            if y.sum() <= 0.0 or u.sum() <= 0.0:
                return BREAKDOWN, np.empty(n_s), np.empty(n)
            return OK, u / u.sum(), y / y.sum()
        # Bland's rule, or Dantzig's: the kernel scans structurals then slacks and keeps the
        # first strict maximum, which is argmax's first index.
        q = int(entering[0]) if bland else int(np.argmax(reduced))
        col = binv @ a[:, q]
        rows = np.flatnonzero(col > _PIVOT_TOL)
        if rows.size == 0:
            return BREAKDOWN, np.empty(n_s), np.empty(n)
        ratios = xb[rows] / col[rows]
        ties = rows[ratios == ratios.min()]
        p = int(ties[np.argmin(basic[ties])]) if bland else int(ties[0])
        binv[p] /= col[p]
        xb[p] /= col[p]
        others = np.arange(n_s) != p
        binv[others] -= np.outer(col[others], binv[p])
        xb[others] -= col[others] * xb[p]
        basic[p] = q
        it += 1
    return ITERATION_CAP, np.empty(n_s), np.empty(n)


@njit(cache=True)
def _certify(
    w: np.ndarray, n: int, c: np.ndarray, belief: np.ndarray, mix: np.ndarray
) -> tuple[float, float]:
    n_s = c.shape[0]
    lower = -np.max(np.dot(w[:n], belief))
    for s in range(n_s):
        lower += c[s] * belief[s]
    gap = c.copy()
    for j in range(n):
        if mix[j] != 0.0:  # at most S rows carry weight
            for s in range(n_s):
                gap[s] -= mix[j] * w[j, s]
    return lower, float(np.max(gap))


@njit(cache=True)
def accepted(lower: float, upper: float, threshold: float) -> bool:
    """Whether certified bounds settle an advantage: ``lower`` (a belief where the candidate
    wins by that much) already beats ``threshold``, ``upper`` cannot, or they are within
    :data:`CERTIFY_GAP` of each other."""
    return lower > threshold or upper <= threshold or upper - lower <= CERTIFY_GAP


def certify(
    w: np.ndarray, c: np.ndarray, belief: np.ndarray, mix: np.ndarray
) -> tuple[float, float]:
    """``(lower, upper)`` bounds on the advantage of ``c`` over ``w`` from a feasible belief
    and a feasible mixture of the rows of ``w`` (weak duality), in plain arithmetic."""
    w = np.ascontiguousarray(w, np.float64)
    return _certify(
        w,
        w.shape[0],
        np.ascontiguousarray(c, np.float64),
        np.ascontiguousarray(belief, np.float64),
        np.ascontiguousarray(mix, np.float64),
    )


# ---- Lark's filter -----------------------------------------------------------------------
_DONE, _PAUSE, _FALLBACK = 0, 1, 2
"""Why :func:`_lark_loop` returned: queue empty, LP budget spent, an LP for HiGHS."""

_LP_BATCH = 64
"""LPs between two deadline checks of :func:`lark_filter`."""


@njit(cache=True)
def _best_open(v: np.ndarray, open_: np.ndarray, belief: np.ndarray, tol: float) -> int:
    """Index of the best open vector at ``belief`` (the tie-break of :func:`best_at`)."""
    n, n_s = v.shape
    values = np.dot(v, belief)
    top = -np.inf
    for k in range(n):
        if open_[k] and values[k] > top:
            top = values[k]
    best = -1
    for k in range(n):
        if not open_[k] or values[k] < top - tol:
            continue
        if best < 0:
            best = k
            continue
        for s in range(n_s):
            if v[k, s] > v[best, s]:
                best = k
                break
            if v[k, s] < v[best, s]:
                break
    return best


@njit(cache=True)
def _covered(rows: np.ndarray, n_rows: int, c: np.ndarray, tol: float) -> bool:
    """Whether a row of ``rows[:n_rows]`` is at least ``c - tol`` in every state."""
    n_s = c.shape[0]
    for j in range(n_rows):
        ok = True
        for s in range(n_s):
            if rows[j, s] < c[s] - tol:
                ok = False
                break
        if ok:
            return True
    return False


@njit(cache=True)
def _decide(
    sub: np.ndarray,
    kept: np.ndarray,
    open_: np.ndarray,
    rows: np.ndarray,
    n_rows: int,
    witness: np.ndarray,
    found: np.ndarray,
    n_found: int,
    i: int,
    gain: float,
    belief: np.ndarray,
    threshold: float,
    tol: float,
) -> tuple[int, int]:
    """Lark's step for candidate ``i`` whose LP gave ``gain`` at ``belief``: drop ``i``, or
    keep the open vector that is best at ``belief`` (``i`` then stays open unless it is that
    vector). Returns the new ``(n_rows, n_found)``."""
    if gain <= threshold:
        open_[i] = False
        return n_rows, n_found
    winner = _best_open(sub, open_, belief, tol)
    # Confirm the claim in plain arithmetic at the witness belief.
    real = np.dot(sub[winner], belief) - np.max(np.dot(rows[:n_rows], belief))
    if real <= threshold:
        open_[i] = False
        return n_rows, n_found
    kept[winner] = True
    open_[winner] = False
    rows[n_rows] = sub[winner]
    witness[winner] = belief
    found[n_found] = winner
    return n_rows + 1, n_found + 1


@njit(cache=True)
def _lark_loop(
    sub: np.ndarray,
    kept: np.ndarray,
    open_: np.ndarray,
    rows: np.ndarray,
    n_rows: int,
    witness: np.ndarray,
    found: np.ndarray,
    n_found: int,
    threshold: float,
    tol: float,
    start: int,
    budget: int,
    max_iter: int,
) -> tuple[int, int, int, int, int]:
    """Lark's filter over the open candidates from index ``start`` on, in index order.

    Returns ``(why, index, n_rows, n_found, lps)``: ``why`` is ``_DONE``, ``_PAUSE`` (after
    ``budget`` LPs; resume from ``index``) or ``_FALLBACK`` (the LP of candidate ``index``
    was not settled by :func:`~twolayer.pomdp.solvers.lp.game_simplex`).
    """
    n, n_s = sub.shape
    belief = np.empty(n_s)
    mix = np.empty(rows.shape[0])
    lps = 0
    i = start
    while True:
        while i < n and not open_[i]:
            i += 1
        if i == n:
            return _DONE, i, n_rows, n_found, lps
        if lps >= budget:
            return _PAUSE, i, n_rows, n_found, lps
        c = sub[i]
        if _covered(rows, n_rows, c, tol):  # advantage <= tol: no LP needed
            open_[i] = False
            continue
        status = _game_simplex(rows, n_rows, c, belief, mix, max_iter)
        lps += 1
        if status != 0:
            return _FALLBACK, i, n_rows, n_found, lps
        lower, upper = _certify(rows, n_rows, c, belief, mix)
        if not accepted(lower, upper, threshold):
            return _FALLBACK, i, n_rows, n_found, lps
        n_rows, n_found = _decide(
            sub,
            kept,
            open_,
            rows,
            n_rows,
            witness,
            found,
            n_found,
            i,
            lower,
            belief,
            threshold,
            tol,
        )


@njit(cache=True)
def _probe_winners(
    v: np.ndarray,
    index: np.ndarray,
    probe: np.ndarray,
    threshold: float,
    tol: float,
    won: np.ndarray,
    belief: np.ndarray,
) -> None:
    """Mark in ``won`` (and note the first such probe in ``belief``) each vector of
    ``v[index]`` that wins a probe belief by more than ``threshold`` over the others of
    ``v[index]``.

    A clear winner is unique, so no tie-break is needed: one streaming pass per probe keeps
    the best and second-best values.
    """
    n_s = v.shape[1]
    for p in range(probe.shape[0]):
        top = -np.inf
        second = -np.inf
        w = -1
        for k in index:
            acc = 0.0
            for s in range(n_s):
                acc += probe[p, s] * v[k, s]
            if acc > top:
                second = top
                top = acc
                w = k
            elif acc > second:
                second = acc
        # A probe keeps its winner only if it wins by more than the threshold; near-ties are
        # left to the LP, so that what is kept does not depend on where the probes are.
        if top - second > threshold and not won[w]:
            won[w] = True
            belief[w] = probe[p]


@njit(cache=True)
def _prune_setup(
    v: np.ndarray, probe: np.ndarray, threshold: float, tol: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Passes 1 and 2 of :func:`lark_filter`: ``(alive, kept, belief)``.

    ``alive`` (M,) the indices of the vectors that survive the probe and dominance passes,
    ``kept`` (M,) those of them that win a probe belief by more than ``threshold`` (the
    first probe's winner when none does), ``belief`` (M, S) the first such probe of each
    kept vector.

    A first probe pass runs over all vectors; a vector that one of its winners covers (is at
    least it minus ``tol`` everywhere) goes, :func:`dominated` runs on what is left, and a
    second probe pass over the survivors keeps the winners that the dropped vectors had
    shadowed. A probe winner beats every other vector at its probe by more than ``tol``, so
    no vector covers it and the vectors it covers are exactly those that :func:`dominated`
    would drop for it; on large cross-sums this leaves a small remainder for the quadratic
    test (tiger.95: about 1 400 of 8 500 vectors).
    """
    n, n_s = v.shape
    won = np.zeros(n, dtype=np.bool_)
    first_belief = np.empty((n, n_s))
    everything = np.arange(n)
    _probe_winners(v, everything, probe, threshold, tol, won, first_belief)
    champions = v[np.flatnonzero(won)]
    rest = np.zeros(n, dtype=np.bool_)
    for k in range(n):
        if not won[k] and not _covered(champions, champions.shape[0], v[k], tol):
            rest[k] = True
    rest_index = np.flatnonzero(rest)
    gone = _dominated(v[rest_index], tol)
    for r in range(rest_index.size):
        if gone[r]:
            rest[rest_index[r]] = False
    alive = np.flatnonzero(won | rest)
    if alive.size == 0:
        return alive, np.zeros(0, dtype=np.bool_), np.empty((0, n_s))
    if alive.size < n:  # the second pass can only find more when vectors went
        _probe_winners(v, alive, probe, threshold, tol, won, first_belief)
    if not np.any(won):
        top = alive[_best_at(v[alive], probe[:1], tol)[0]]
        won[top] = True
        first_belief[top] = probe[0]
    kept = won[alive]
    return alive, kept, first_belief[alive]


_NO_BELIEFS = np.empty((0, 1 << 16))
_NO_BELIEFS.flags.writeable = False


class Pruned(NamedTuple):
    """What :func:`lark_filter` returns."""

    kept: np.ndarray
    """(K',) the sorted indices of the parsimonious subset."""
    beliefs: np.ndarray
    """(K', S) a belief at which each kept vector is best (a probe or an LP witness)."""
    found: np.ndarray
    """(L, S) the LP witness beliefs, in the order found (for later probes)."""


def lark_filter(
    vectors: np.ndarray,
    lp: RegionLP,
    *,
    epsilon: float = 0.0,
    tol: float = DEFAULT_TOL,
    points: np.ndarray | None = None,
    tick: Callable[[], None] | None = None,
    corners: bool = True,
) -> Pruned:
    """The parsimonious subset of ``vectors`` (K, S), by the three passes above.

    ``points`` (M, S) are beliefs whose best vectors are kept without an LP; the simplex
    corners are added unless ``corners=False`` (the caller's ``points`` then hold them,
    or any non-empty probe set). The passes run in numba (:func:`_prune_setup`,
    :func:`_lark_loop` with :func:`game_simplex`); an LP that the fast simplex cannot settle
    goes to ``lp`` (HiGHS), and ``lp.solves`` / ``lp.fallbacks`` count them all. ``tick`` is
    called every :data:`_LP_BATCH` LPs (a deadline check). A vector is dropped when its
    advantage over the kept set is at most ``max(epsilon, tol)``.
    :func:`lark_filter_reference` is the same filter in Python with every LP by HiGHS.
    """
    v = np.ascontiguousarray(vectors, dtype=np.float64)
    n_s = v.shape[1]
    if points is None or len(points) == 0:
        probe = np.eye(n_s)
    elif corners:
        probe = np.vstack([np.eye(n_s), points])
    else:
        probe = np.ascontiguousarray(points, dtype=np.float64)
    threshold = max(float(epsilon), float(tol))
    alive, kept, witness = _prune_setup(v, probe, threshold, float(tol))
    if alive.size <= 1:
        witness[:] = 1.0 / n_s
        return Pruned(alive, witness, _NO_BELIEFS[:, :n_s])
    open_ = ~kept
    if not open_.any():
        return Pruned(alive, witness, _NO_BELIEFS[:, :n_s])
    sub = v[alive]
    rows = np.empty((alive.size, n_s))
    n_rows = int(kept.sum())
    rows[:n_rows] = sub[kept]
    found = np.empty(alive.size, dtype=np.int64)
    n_found = 0
    index = 0
    while True:
        why, index, n_rows, n_found, lps = _lark_loop(
            sub,
            kept,
            open_,
            rows,
            n_rows,
            witness,
            found,
            n_found,
            threshold,
            tol,
            index,
            _LP_BATCH,
            lp.max_iter,
        )
        lp.solves += lps
        if why == _FALLBACK:
            lp.solves -= 1  # counted again by the HiGHS solve
            lp.reset()
            lp.add_rows(rows[:n_rows])
            gain, belief = lp.highs_advantage(sub[index])
            lp.solves += 1
            n_rows, n_found = _decide(
                sub,
                kept,
                open_,
                rows,
                n_rows,
                witness,
                found,
                n_found,
                index,
                gain,
                belief,
                threshold,
                tol,
            )
        if why == _DONE:
            break
        if tick is not None:
            tick()
    return Pruned(alive[kept], witness[kept], witness[found[:n_found]])


def _probe_winners_reference(
    v: np.ndarray,
    index: np.ndarray,
    probe: np.ndarray,
    threshold: float,
    tol: float,
    won: np.ndarray,
    belief: np.ndarray,
) -> None:
    """NumPy reference for :func:`_probe_winners`."""
    sub = v[index]
    winners = best_at_reference(sub, probe, tol)
    values = probe @ sub.T
    rows = np.arange(probe.shape[0])
    top = values[rows, winners]
    values[rows, winners] = -np.inf
    clear = top - values.max(axis=1, initial=-np.inf) > threshold
    for p in np.flatnonzero(clear):
        k = index[winners[p]]
        if not won[k]:
            won[k] = True
            belief[k] = probe[p]


def lark_filter_reference(
    vectors: np.ndarray,
    lp: RegionLP,
    *,
    epsilon: float = 0.0,
    tol: float = DEFAULT_TOL,
    points: np.ndarray | None = None,
) -> Pruned:
    """Reference for :func:`lark_filter`: the same passes in Python, every LP by HiGHS."""
    v = np.ascontiguousarray(vectors, dtype=np.float64)
    n, n_s = v.shape
    corners = np.eye(n_s)
    probe = corners if points is None or len(points) == 0 else np.vstack([corners, points])
    threshold = max(float(epsilon), float(tol))
    won = np.zeros(n, dtype=bool)
    first_belief = np.empty((n, n_s))
    _probe_winners_reference(v, np.arange(n), probe, threshold, tol, won, first_belief)
    covered = np.any(np.all(v[won][None, :, :] >= v[:, None, :] - tol, axis=2), axis=1)
    rest = np.flatnonzero(~won & ~covered)
    survivors = np.zeros(n, dtype=bool)
    survivors[rest[~dominated_reference(v[rest], tol)]] = True
    alive = np.flatnonzero(won | survivors)
    if alive.size == 0:
        return Pruned(alive, np.empty((0, n_s)), np.empty((0, n_s)))
    if alive.size < n:
        _probe_winners_reference(v, alive, probe, threshold, tol, won, first_belief)
    if not won.any():
        top = alive[best_at_reference(v[alive], probe[:1], tol)[0]]
        won[top] = True
        first_belief[top] = probe[0]
    if alive.size <= 1:
        return Pruned(alive, np.full((alive.size, n_s), 1.0 / n_s), np.empty((0, n_s)))
    sub = v[alive]
    kept = won[alive]
    witness = first_belief[alive]
    found: list[np.ndarray] = []
    open_ = ~kept
    for i in range(alive.size):
        while open_[i]:
            lp.reset()
            lp.add_rows(sub[kept])
            gain, belief = lp.highs_advantage(sub[i])
            if gain <= threshold:
                open_[i] = False
                break
            candidates = np.flatnonzero(open_)
            winner = int(candidates[best_at_reference(sub[candidates], belief[None, :], tol)[0]])
            real = float(sub[winner] @ belief - np.max(sub[kept] @ belief))
            if real <= threshold:
                open_[i] = False
                break
            kept[winner] = True
            open_[winner] = False
            witness[winner] = belief
            found.append(belief)
    return Pruned(alive[kept], witness[kept], np.array(found).reshape(-1, n_s))
