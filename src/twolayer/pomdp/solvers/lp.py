"""The LP backend of the exact solvers: a certified dense simplex, HiGHS behind it.

Every LP that the exact methods need has the same shape. Given a set ``W`` of alpha vectors
(the rows) and a candidate vector ``c`` (the objective), find the belief where ``c`` beats the
upper surface of ``W`` by the most::

    maximise    c . b - v
    subject to  w . b - v <= 0      for every w in W
                sum_s b(s) = 1,     b >= 0,     v free

The optimum ``c . b* - max_w w . b*`` is the candidate's *advantage* over ``W``; ``b*`` is its
witness belief. Lark's filter (White 1991), the witness algorithm's neighbour test (Kaelbling,
Littman & Cassandra 1998) and the exact Bellman residual all reduce to this LP with different
``c`` and ``W``.

**The fast path** (:func:`game_simplex`, numba). The advantage is the value of the matrix
game with payoff ``G[w, s] = c(s) - w(s)`` in which the belief player mixes over states and
the other over vectors: ``max_b min_w G b = min_lambda max_s (lambda G)_s`` (von Neumann).
Shifted by ``k = 1 + max(w(s) - c(s), 0)`` so that every entry is at least 1, the game's
value ``v + k`` is ``1 / max { sum y : sum_w y_w (G[w, s] + k) <= 1 for all s, y >= 0 }``,
an LP with ``S`` rows whose slack basis is feasible: a revised primal simplex (Dantzig's
rule, Bland's after half the iteration cap, explicit ``S x S`` basis inverse) solves it with
no phase one and no set-up, in ``O(|W| S)`` per pivot. Its duals are ``b / (v + k)``.

**The certificate.** Each fast solve is checked in plain arithmetic: the belief ``b`` gives
``lower = c.b - max_w w.b`` and the mixture ``lambda = y / sum y`` gives
``upper = max_s (c - lambda W)_s``; weak duality puts the true advantage between them. The
answer stands when ``upper - lower <= CERTIFY_GAP``, or when ``lower`` already exceeds the
caller's threshold (``c`` beats ``W`` at ``b`` by that much, whatever the optimum is).
Otherwise the LP is solved again by HiGHS.

**HiGHS** (``highspy``) solves the same LP in its dual form, ``S + 1`` rows and one column per
vector, with one model per ``W`` grown column by column: no presolve, no scaling, one thread,
the dual simplex, feasibility tolerances 1e-10; the callback-free core class
``highspy._core._Highs`` when present. Every status is checked; a non-optimal solve is retried
once with presolve, scaling and the primal simplex, then :class:`LPError` is raised.
"""

from __future__ import annotations

from typing import Any

import highspy
import numpy as np
from numba import njit

__all__ = [
    "CERTIFY_GAP",
    "LPError",
    "RegionLP",
    "accepted",
    "certify",
    "game_simplex",
    "game_simplex_reference",
]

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
        if bland:
            q = int(entering[0])
        else:
            # Dantzig's rule; the kernel scans structurals then slacks and keeps the first
            # strict maximum, which is argmax's first index.
            q = int(np.argmax(reduced))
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


# ---- HiGHS -------------------------------------------------------------------------------
_HIGHS_CLASS = getattr(getattr(highspy, "_core", None), "_Highs", highspy.Highs)
"""The LP class used: the callback-free core when available, else the public one."""

_STATUS = highspy.HighsModelStatus
_INF = highspy.kHighsInf

_FAST_OPTIONS: dict[str, bool | int | float | str] = {
    "output_flag": False,
    "presolve": "off",
    "solver": "simplex",
    "simplex_strategy": 1,  # dual simplex
    "simplex_scale_strategy": 0,
    "threads": 1,
    "primal_feasibility_tolerance": 1e-10,
    "dual_feasibility_tolerance": 1e-10,
}
"""Options for the first HiGHS attempt at each LP."""

_SAFE_OPTIONS: dict[str, bool | int | float | str] = {
    "presolve": "on",
    "simplex_strategy": 4,  # primal simplex
    "simplex_scale_strategy": 1,
}
"""Options for the one retry after a HiGHS solve that did not end optimal."""


class LPError(RuntimeError):
    """HiGHS did not solve an LP to optimality, even on the retry with safe options."""


class RegionLP:
    """``max c.b - v  s.t.  w.b <= v (w in W), b in the simplex`` over a growing set ``W``.

    ``W`` is kept as a (K, S) array; :meth:`advantage` tries :func:`game_simplex` first and
    falls back to HiGHS when the fast answer is not certified. HiGHS solves the LP dual,
    which is smaller (``S + 1`` rows, one column per vector)::

        minimise    t
        subject to  sum_w lambda_w w(s) + t >= c(s)     for every state s   (dual: b(s))
                    sum_w lambda_w = 1,   lambda >= 0,   t free

    Its optimum equals the primal one (LP duality); the witness belief is the dual of the
    ``S`` state rows. The HiGHS model is built only when a fallback first needs it and then
    follows ``W`` column by column. :attr:`solves` counts the LPs solved (fast or not, HiGHS
    retries not counted), :attr:`fallbacks` those that HiGHS solved.
    """

    def __init__(self, n_states: int) -> None:
        self.n_states = int(n_states)
        self.solves = 0
        self.fallbacks = 0
        self.max_iter = iteration_cap(self.n_states)
        self._w = np.empty((16, self.n_states))
        self._n = 0
        self._highs: Any = None
        self._highs_cols = 0
        self._belief = np.empty(self.n_states)
        self._mix = np.empty(16)

    @property
    def n_rows(self) -> int:
        """Vectors in ``W`` (rows of the primal LP)."""
        return self._n

    @property
    def rows(self) -> np.ndarray:
        """``W`` as a (K, S) view."""
        return self._w[: self._n]

    def reset(self) -> None:
        """Empty ``W``."""
        self._n = 0

    def reserve(self, n_rows: int) -> None:
        """Make room for ``n_rows`` vectors in ``W`` without reallocating."""
        if n_rows > self._w.shape[0]:
            grown = np.empty((max(n_rows, 2 * self._w.shape[0]), self.n_states))
            grown[: self._n] = self._w[: self._n]
            self._w = grown
            self._mix = np.empty(grown.shape[0])

    def add_row(self, vector: np.ndarray) -> None:
        """Add ``vector`` (S,) to ``W``."""
        self.reserve(self._n + 1)
        self._w[self._n] = vector
        self._n += 1

    def add_rows(self, vectors: np.ndarray) -> None:
        """Add every row of ``vectors`` (K, S) to ``W``."""
        k = vectors.shape[0]
        self.reserve(self._n + k)
        self._w[self._n : self._n + k] = vectors
        self._n += k

    def advantage(
        self, candidate: np.ndarray, threshold: float = np.inf
    ) -> tuple[float, np.ndarray]:
        """``(max_b c.b - max_w w.b, b*)`` for ``c = candidate`` (S,); needs ``W`` non-empty.

        ``b*`` (S,) is a probability vector. The advantage is exact to :data:`CERTIFY_GAP`,
        except on the side of ``threshold`` where it is certified not to lie: a caller that
        only asks whether ``c`` beats ``W`` by more than ``threshold`` gets a value above it
        exactly when that is so. Raises :class:`LPError` when HiGHS, called as the fallback,
        fails twice.
        """
        if self._n == 0:
            raise LPError("advantage over an empty set of vectors is unbounded")
        c = np.ascontiguousarray(candidate, np.float64)
        self.solves += 1
        belief, mix = self._belief, self._mix
        status = _game_simplex(self._w, self._n, c, belief, mix, self.max_iter)
        if status == OK:
            lower, upper = _certify(self._w, self._n, c, belief, mix)
            if accepted(lower, upper, threshold):
                return float(lower), belief.copy()
        return self.highs_advantage(c)

    def highs_advantage(self, candidate: np.ndarray) -> tuple[float, np.ndarray]:
        """The advantage and witness belief of :meth:`advantage`, solved by HiGHS."""
        if self._n == 0:
            raise LPError("advantage over an empty set of vectors is unbounded")
        self.fallbacks += 1
        h = self._sync()
        s = self.n_states
        rows = np.arange(s, dtype=np.int32)
        h.changeRowsBounds(s, rows, np.asarray(candidate, np.float64), np.full(s, _INF))
        h.run()
        if h.getModelStatus() != _STATUS.kOptimal:
            self._retry()
        y = np.array(h.getSolution().row_dual[:s])
        np.clip(y, 0.0, None, out=y)
        total = y.sum()
        belief = y / total if total > 0 else np.full(s, 1.0 / s)
        return float(h.getObjectiveValue()), belief

    def _sync(self) -> Any:
        """The HiGHS model of the current ``W`` (built on first use, then kept in step)."""
        s = self.n_states
        if self._highs is None:
            h = _HIGHS_CLASS()
            for key, value in _FAST_OPTIONS.items():
                h.setOptionValue(key, value)
            lower = np.zeros(s + 1)
            lower[-1] = 1.0
            upper = np.full(s + 1, _INF)
            upper[-1] = 1.0
            h.addRows(
                s + 1, lower, upper, 0, np.zeros(1, np.int32), np.zeros(0, np.int32), np.zeros(0)
            )
            h.changeObjectiveSense(highspy.ObjSense.kMinimize)
            h.addCol(1.0, -_INF, _INF, s, np.arange(s, dtype=np.int32), np.ones(s))
            self._highs = h
            self._highs_cols = 0
        h = self._highs
        if self._highs_cols:
            # Columns 1.. hold the vectors of the last synchronised W: rebuild them all, as W
            # may have been reset and refilled since.
            h.deleteCols(self._highs_cols, np.arange(1, self._highs_cols + 1, dtype=np.int32))
        rows = np.arange(s + 1, dtype=np.int32)
        column = np.ones(s + 1)
        for v in self._w[: self._n]:
            column[:-1] = v
            h.addCol(0.0, 0.0, _INF, s + 1, rows, column)
        self._highs_cols = self._n
        return h

    def _retry(self) -> None:
        h = self._highs
        first = h.getModelStatus()
        h.clearSolver()
        for key, value in _SAFE_OPTIONS.items():
            h.setOptionValue(key, value)
        h.run()
        status = h.getModelStatus()
        for key in _SAFE_OPTIONS:
            h.setOptionValue(key, _FAST_OPTIONS[key])
        if status != _STATUS.kOptimal:
            raise LPError(
                f"HiGHS ended with {h.modelStatusToString(first)} and, on retry, "
                f"{h.modelStatusToString(status)} ({self.n_states} states, {self._n} rows)"
            )
