"""Kernels of the exact dynamic-programming backup, named after the operations of the papers.

One exact backup of a value function ``V = {alpha_k}`` (Smallwood & Sondik 1973; notation of
Cassandra, Littman & Zhang 1997, "Incremental pruning")::

    projection   Gamma^{a,o} = { R[a]/Z + gamma * T[a] diag(O[a][:, o]) alpha  :  alpha in V }
    cross-sum    A (+) B     = { x + y  :  x in A, y in B }
    Gamma^a      = (+)_o Gamma^{a,o}
    V'           = prune( U_a Gamma^a )

``prune`` keeps the *parsimonious* subset: the vectors that are strictly best somewhere on the
belief simplex. It runs in three passes, cheapest first:

1. :func:`dominated` — pointwise dominance (a vector no better than another anywhere);
2. :func:`best_at` — the best vector at each corner of the simplex (pure beliefs) and at each
   probe belief given by the caller (earlier witness points) is kept without an LP, when it
   wins there by more than ``max(epsilon, tol)`` (near-ties are left to the LP);
3. :func:`lark_filter` — Lark's filter (White 1991): for each remaining candidate one LP
   (:class:`~twolayer.pomdp.solvers.lp.RegionLP`) finds the belief where it beats the kept set
   by the most; if that advantage exceeds ``max(epsilon, tol)``, the vector that is best
   there among the candidates (lexicographic tie-break, so that it is a true member of the
   parsimonious set) joins the kept set, otherwise the candidate is dropped.

With ``epsilon > 0`` (epsilon-pruning) every dropped vector ``x`` satisfies
``max_b x.b - K(b) <= epsilon`` for the kept set ``K``, so ``0 <= F(b) - K(b) <= epsilon``
where ``F`` is the unpruned set: the pruned value function is at most ``epsilon`` below.

Array conventions: a vector set is ``(K, S)`` float64 (row ``k`` = alpha_k over states), a
belief set ``(M, S)``. The numba kernels have plain-NumPy references (``*_reference``) that the
tests check them against.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numba import njit

from twolayer.pomdp.solvers.lp import RegionLP, _certify, _game_simplex, accepted

__all__ = [
    "DEFAULT_TOL",
    "best_at",
    "best_at_reference",
    "cross_sum",
    "cross_sum_reference",
    "dominated",
    "dominated_reference",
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
            sub, kept, open_, rows, n_rows, witness, found, n_found, i, lower, belief,
            threshold, tol,
        )


def _probe_pass(
    sub: np.ndarray, probe: np.ndarray, threshold: float, tol: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(kept (K,) bool, winners (P,), clear)``: the best vector at each probe belief and the
    probes (indices) where it wins by more than ``threshold``; their winners are kept (and
    the first probe's winner when no probe is clear)."""
    kept = np.zeros(sub.shape[0], dtype=bool)
    winners = best_at(sub, probe, tol)
    # A probe keeps its winner only if it wins by more than the threshold; near-ties are
    # left to the LP, so that what is kept does not depend on where the probes happen to be.
    values = probe @ sub.T
    index = np.arange(probe.shape[0])
    top = values[index, winners]
    values[index, winners] = -np.inf
    clear = np.flatnonzero(top - values.max(axis=1) > threshold)
    kept[winners[clear]] = True
    if not kept.any():
        kept[winners[0]] = True
    return kept, winners, clear


def _record_probes(
    witness_of: dict[int, np.ndarray] | None,
    alive: np.ndarray,
    probe: np.ndarray,
    winners: np.ndarray,
    clear: np.ndarray,
) -> None:
    if witness_of is None:
        return
    for p in clear[::-1]:
        witness_of[int(alive[winners[p]])] = probe[p]
    if not clear.size:
        witness_of[int(alive[winners[0]])] = probe[0]


def lark_filter(
    vectors: np.ndarray,
    lp: RegionLP,
    *,
    epsilon: float = 0.0,
    tol: float = DEFAULT_TOL,
    points: np.ndarray | None = None,
    witnesses: list[np.ndarray] | None = None,
    tick: Callable[[], None] | None = None,
    witness_of: dict[int, np.ndarray] | None = None,
) -> np.ndarray:
    """Indices (sorted) of the parsimonious subset of ``vectors`` (K, S).

    ``points`` (M, S) are beliefs whose best vectors are kept without an LP (the simplex
    corners are always added). The LP loop runs in numba (:func:`_lark_loop`, the fast
    simplex of :mod:`~twolayer.pomdp.solvers.lp`); an LP that it cannot settle goes to
    ``lp`` (HiGHS), and ``lp.solves`` / ``lp.fallbacks`` count them all. Each witness belief
    found by an LP is appended to ``witnesses`` when given (the caller's pool for later
    calls). ``tick`` is called every :data:`_LP_BATCH` LPs (a deadline check). A vector is
    dropped when its advantage over the kept set is at most ``max(epsilon, tol)``.
    ``witness_of``, when given, receives a belief for every kept index at which that vector
    is best (a probe point or an LP witness). :func:`lark_filter_reference` is the same
    filter with every LP solved by HiGHS, one Python step at a time.
    """
    v = np.ascontiguousarray(vectors, dtype=np.float64)
    n, n_s = v.shape
    alive = np.arange(n) if n <= 1 else np.flatnonzero(~dominated(v, tol))
    if alive.size <= 1:
        if witness_of is not None and alive.size:
            witness_of[int(alive[0])] = np.full(n_s, 1.0 / n_s)
        return alive
    sub = np.ascontiguousarray(v[alive])
    corners = np.eye(n_s)
    probe = corners if points is None or len(points) == 0 else np.vstack([corners, points])
    threshold = max(float(epsilon), float(tol))
    kept, winners, clear = _probe_pass(sub, probe, threshold, tol)
    _record_probes(witness_of, alive, probe, winners, clear)
    open_ = ~kept
    rows = np.empty((alive.size, n_s))
    n_rows = int(kept.sum())
    rows[:n_rows] = sub[kept]
    witness = np.empty((alive.size, n_s))
    found = np.empty(alive.size, dtype=np.int64)
    n_found = 0
    index = 0
    while True:
        why, index, n_rows, n_found, lps = _lark_loop(
            sub, kept, open_, rows, n_rows, witness, found, n_found, threshold, tol, index,
            _LP_BATCH, lp.max_iter,
        )
        lp.solves += lps
        if why == _FALLBACK:
            lp.solves -= 1  # counted again by the HiGHS solve
            lp.reset()
            lp.add_rows(rows[:n_rows])
            gain, belief = lp.highs_advantage(sub[index])
            lp.solves += 1
            n_rows, n_found = _decide(
                sub, kept, open_, rows, n_rows, witness, found, n_found, index, gain,
                belief, threshold, tol,
            )
        if why == _DONE:
            break
        if tick is not None:
            tick()
    order = found[:n_found]
    if witnesses is not None:
        witnesses.extend(witness[order])
    if witness_of is not None:
        for k in order:
            witness_of[int(alive[k])] = witness[k]
    return np.sort(alive[kept])


def lark_filter_reference(
    vectors: np.ndarray,
    lp: RegionLP,
    *,
    epsilon: float = 0.0,
    tol: float = DEFAULT_TOL,
    points: np.ndarray | None = None,
    witness_of: dict[int, np.ndarray] | None = None,
) -> np.ndarray:
    """Reference for :func:`lark_filter`: the same passes in Python, every LP by HiGHS."""
    v = np.ascontiguousarray(vectors, dtype=np.float64)
    n, n_s = v.shape
    alive = np.arange(n) if n <= 1 else np.flatnonzero(~dominated_reference(v, tol))
    if alive.size <= 1:
        if witness_of is not None and alive.size:
            witness_of[int(alive[0])] = np.full(n_s, 1.0 / n_s)
        return alive
    sub = v[alive]
    corners = np.eye(n_s)
    probe = corners if points is None or len(points) == 0 else np.vstack([corners, points])
    threshold = max(float(epsilon), float(tol))
    kept, winners, clear = _probe_pass(sub, probe, threshold, tol)
    _record_probes(witness_of, alive, probe, winners, clear)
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
            if witness_of is not None:
                witness_of[int(alive[winner])] = belief
    return np.sort(alive[kept])
