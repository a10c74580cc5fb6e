"""Incremental pruning (Cassandra, Littman & Zhang 1997), registered as ``incprune``.

The backup of :mod:`~twolayer.pomdp.solvers.kernels` with the cross-sum over observations
pruned as it is built, which keeps every intermediate set small::

    W_1     = prune(Gamma^{a,1})
    W_o     = prune( W_{o-1} (+) prune(Gamma^{a,o}) )        o = 2, ..., Z
    Gamma^a = W_Z
    V'      = prune( U_a Gamma^a )

``prune(A (+) B) = prune(prune(A) (+) prune(B))`` makes this exact. Each pruning call is
Lark's filter behind the pointwise-dominance and corner/witness-point passes. With
epsilon-pruning the ``Z - 1`` cross-sum prunes and the final union prune use ``epsilon``
(the projection prunes stay exact), so one backup loses at most ``Z * epsilon``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twolayer.pomdp.model import POMDP
from twolayer.pomdp.solvers._exact import (
    Context,
    Options,
    VectorSet,
    solve_exact,
    vectors_per_action,
)
from twolayer.pomdp.solvers.base import Solution, register
from twolayer.pomdp.solvers.kernels import cross_sum

__all__ = ["IncrementalPruning"]


def _backup(ctx: Context, previous: np.ndarray, epsilon: float) -> VectorSet:
    gamma = ctx.project(previous)
    n_z = ctx.n_observations

    def build(a: int) -> VectorSet:
        keep = ctx.prune(gamma[a, 0], projection=(a, 0)).kept
        vectors = gamma[a, 0][keep]
        choices = keep[:, None]
        for o in range(1, n_z):
            ko = ctx.prune(gamma[a, o], projection=(a, o)).kept
            summed = cross_sum(vectors, gamma[a, o][ko])
            pick = ctx.prune(summed, epsilon).kept
            left, right = np.divmod(pick, ko.size)
            vectors = summed[pick]
            choices = np.hstack([choices[left], ko[right][:, None]])
        return VectorSet(vectors, np.full(len(vectors), a, dtype=np.int64), choices)

    return vectors_per_action(ctx, build, epsilon)


@register("incprune")
@dataclass(frozen=True)
class IncrementalPruning(Options):
    """Exact value iteration by incremental pruning.

    The options are those of :class:`~twolayer.pomdp.solvers._exact.Options`; the stopping
    rule and the error bound are described in :mod:`twolayer.pomdp.solvers._exact` and
    docs/solvers-exact.md.
    """

    def solve(self, model: POMDP) -> Solution:
        return solve_exact(model, self, _backup, stages=model.n_observations, name="incprune")
