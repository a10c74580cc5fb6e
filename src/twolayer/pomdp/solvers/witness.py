"""The witness algorithm (Kaelbling, Littman & Cassandra 1998), registered as ``witness``.

For each action ``a`` the set ``Q^a = prune((+)_o Gamma^{a,o})`` is built without forming the
cross-sum. A vector of the cross-sum is a choice ``c = (c_1, ..., c_Z)`` of one projected
vector per observation; its *neighbours* differ in exactly one observation. Starting from the
vectors that are best at the simplex corners and the pooled witness beliefs, the algorithm
takes an untested neighbour ``nu`` of a vector in the current set ``U`` and solves the witness
LP (:meth:`~twolayer.pomdp.solvers.lp.RegionLP.advantage`): if ``nu`` beats ``U`` somewhere,
the vector that is best at that witness belief (per observation, the best projected vector,
lexicographic tie-break) joins ``U`` with its neighbours; otherwise ``nu`` is dropped for good
(``U`` only grows). The witness theorem guarantees ``U = Q^a`` when no neighbour has a
witness. Then ``V' = prune(U_a Q^a)`` by Lark's filter.

Only the final union prune uses ``epsilon``, so one backup loses at most ``epsilon``.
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
from twolayer.pomdp.solvers.kernels import best_at

__all__ = ["Witness"]


def _q_set(ctx: Context, sets: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """``prune((+)_o sets[o])`` as (vectors (K, S), choices (K, Z) into ``sets[o]``)."""
    n_s = ctx.n_states
    n_z = len(sets)

    def best_choice(beliefs: np.ndarray) -> np.ndarray:
        return np.stack([best_at(sets[o], beliefs, ctx.tol) for o in range(n_z)], axis=1)

    def vector(choice: tuple[int, ...]) -> np.ndarray:
        return np.sum([sets[o][k] for o, k in enumerate(choice)], axis=0)

    beliefs = np.vstack([np.eye(n_s), ctx.points()])
    members: dict[tuple[int, ...], np.ndarray] = {}
    for row in best_choice(beliefs):
        members.setdefault(tuple(int(k) for k in row), np.empty(0))
    for choice in members:
        members[choice] = vector(choice)
    lp = ctx.lp
    lp.reset()
    stack = np.array(list(members.values()))
    lp.add_rows(stack)
    seen: set[tuple[int, ...]] = set(members)
    agenda: list[tuple[int, ...]] = []

    def push_neighbours(choice: tuple[int, ...]) -> None:
        for o in range(n_z):
            for k in range(sets[o].shape[0]):
                if k != choice[o]:
                    nb = (*choice[:o], k, *choice[o + 1 :])
                    if nb not in seen:
                        seen.add(nb)
                        agenda.append(nb)

    for choice in list(members):
        push_neighbours(choice)
    while agenda:
        nb = agenda[-1]
        nu = vector(nb)
        # Cheap test first: a member that is at least as good everywhere.
        if np.any(np.all(stack >= nu - ctx.tol, axis=1)):
            agenda.pop()
            continue
        ctx.tick()
        gain, belief = lp.advantage(nu, ctx.tol)
        if gain <= ctx.tol:
            agenda.pop()
            continue
        best = tuple(int(k) for k in best_choice(belief[None, :])[0])
        new = vector(best)
        if best in members or float(new @ belief - np.max(stack @ belief)) <= ctx.tol:
            agenda.pop()
            continue
        members[best] = new
        stack = np.vstack([stack, new])
        lp.add_row(new)
        ctx.remember([belief])
        if best == nb:
            agenda.pop()
        seen.add(best)
        push_neighbours(best)
    choices = np.array(list(members.keys()), dtype=np.int64).reshape(-1, n_z)
    return stack, choices


def _backup(ctx: Context, previous: np.ndarray, epsilon: float) -> VectorSet:
    gamma = ctx.project(previous)
    n_z = ctx.n_observations

    def build(a: int) -> VectorSet:
        keeps = [ctx.prune(gamma[a, o], projection=(a, o)).kept for o in range(n_z)]
        vectors, local = _q_set(ctx, [gamma[a, o][k] for o, k in enumerate(keeps)])
        choices = np.stack([keeps[o][local[:, o]] for o in range(n_z)], axis=1)
        return VectorSet(vectors, np.full(len(vectors), a, dtype=np.int64), choices)

    return vectors_per_action(ctx, build, epsilon)


@register("witness")
@dataclass(frozen=True)
class Witness(Options):
    """Exact value iteration by the witness algorithm.

    Options as :class:`~twolayer.pomdp.solvers._exact.Options`.
    """

    def solve(self, model: POMDP) -> Solution:
        return solve_exact(model, self, _backup, stages=1, name="witness")
