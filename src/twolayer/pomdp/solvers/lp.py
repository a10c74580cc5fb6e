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

**The fast path** (:func:`~twolayer.pomdp.solvers.kernels.game_simplex`, numba; it lives
with the pruning kernels, which inline it, so that numba's per-file cache never pairs a new
filter with an old simplex). The advantage is the value of the matrix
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
answer stands when ``upper - lower <= CERTIFY_GAP``, or, for a caller that gives a
threshold, when ``lower`` already exceeds it (``c`` beats ``W`` at ``b`` by that much,
whatever the optimum is) or ``upper`` does not reach it. Otherwise, and when the simplex
reaches its pivot cap, the LP is solved again by HiGHS.

**HiGHS** (``highspy``) solves the same LP in its dual form, ``S + 1`` rows and one column per
vector, the model built at the first fallback and refilled from ``W`` at each later one: no
presolve, no scaling, one thread, the dual simplex, feasibility tolerances 1e-10; the
callback-free core class ``highspy._core._Highs`` when present. Every status is checked; a
non-optimal solve is retried once with presolve, scaling and the primal simplex, then
:class:`LPError` is raised.
"""

from __future__ import annotations

from typing import Any

import highspy
import numpy as np

from twolayer.pomdp.solvers.kernels import (
    CERTIFY_GAP,
    OK,
    _certify,
    _game_simplex,
    accepted,
    iteration_cap,
)

__all__ = ["LPError", "RegionLP"]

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
        self, candidate: np.ndarray, threshold: float | None = None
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
            settled = (
                upper - lower <= CERTIFY_GAP
                if threshold is None
                else accepted(lower, upper, float(threshold))
            )
            if settled:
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
