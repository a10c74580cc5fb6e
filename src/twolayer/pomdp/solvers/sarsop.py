"""A SARSOP-style solver: bound-guided sampling of the reachable belief space.

After Kurniawati, Hsu & Lee (2008), "SARSOP: Efficient point-based POMDP planning by
approximating optimally reachable belief spaces" (RSS), and its predecessor HSVI2 (Smith &
Simmons 2005, "Point-based POMDP algorithms: improved analysis and implementation", UAI).

Two bounds on ``V*`` are kept:

* the lower bound ``V(b) = max_k α_k . b``, a set of alpha vectors, initialised with the blind
  policy of every action (:func:`~._pointbased.blind_lower_bound`) and grown by point-based
  backups;
* the upper bound ``V̄(b) = min(sawtooth(b), max_a φ_a . b)``: the sawtooth interpolation of a
  belief→value point set whose corners are the fast informed bound ``φ`` (Hauskrecht 2000),
  grown by backups ``V̄(b) ← max_a R[a].b + γ Σ_o V̄(τ(b, a, o))``.

Each *trial* descends from ``b0``: at depth ``t`` it takes the action with the highest upper
``Q`` and the observation with the largest weighted excess gap
``P(o|b,a) (V̄(b_ao) − V(b_ao)) − P(o|b,a) ε γ^-(t+1)`` (HSVI2), and stops where the node's
upper bound meets SARSOP's target ``max(Û_t, V(b) + ε γ^-t)``. The target starts at
``Û_0 = V(b0) + ε`` and passes down as the value the child must reach for the parent to reach
its own target::

    Û_{t+1} = (max(Û_t, V(b) + ε γ^-t) − R[a].b − γ Σ_{o' ≠ o} P(o'|b,a) V̄(b_ao')) / (γ P(o|b,a))

(the "selective deep sampling" of SARSOP §4.2, without its learned value predictor). The
path is then backed up from the leaf to the root, both bounds. The lower bound is pruned to
the vectors that are maximal at some sampled belief whenever it has doubled.

The upper-bound-guided trials leave the lower bound's vectors at beliefs off the latest path
to age, so after each trial the lower bound alone is also backed up by a *sweep*: by default
along simulations of the lower bound's own policy from ``b0`` (act by the maximal vector,
draw the observation from ``P(o|b,a)``, then back up the visited beliefs from the last to the
first: the beliefs that policy really reaches, as in the forward simulations of RTDP-Bel,
Geffner & Bonet 1998, "Solving large POMDPs using real time dynamic programming"), or at tree
nodes drawn uniformly (a Perseus-like sweep, Spaan & Vlassis 2005, "Perseus: randomized
point-based value iteration for POMDPs", JAIR 24). Its size follows the bound that closes the
gap faster per look-ahead. Every ``corner_ratio · S`` look-aheads the upper bound is also
backed up at every corner ``e_s``, in place. The solver stops when ``V̄(b0) − V(b0) ≤ ε`` or
at ``time_limit``; both bounds are valid at every moment.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass

import numba
import numpy as np
import scipy.sparse as sp

from twolayer.errors import InputError
from twolayer.pomdp.model import POMDP
from twolayer.pomdp.policy import AlphaVectorPolicy
from twolayer.pomdp.solvers._lookahead import Lookahead
from twolayer.pomdp.solvers._pointbased import (
    AlphaSet,
    BeliefRows,
    PointModel,
    backed_vector,
    belief_matrix,
    blind_lower_bound,
    check_options,
    fib_upper_bound,
    prepare_discounted,
    sparse_belief,
)
from twolayer.pomdp.solvers.base import Solution, SolveStats, register

__all__ = ["SARSOP", "SweepMode"]


class SweepMode(enum.StrEnum):
    """Where a lower-bound sweep backs up."""

    POLICY = "policy"
    """Along simulations of the lower bound's policy from ``b0``."""
    TREE = "tree"
    """At belief-tree nodes drawn uniformly."""
    MIXED = "mixed"
    """Half of each."""


_POLICY_SHARE = {SweepMode.TREE: 0.0, SweepMode.MIXED: 0.5, SweepMode.POLICY: 1.0}
"""The share of a sweep's backups spent on simulations of the policy, by mode."""

_Bounds = tuple[
    np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, float
]
"""What :meth:`_Search.evaluate` returns."""


@numba.njit(cache=True)
def _choose(
    q_up: np.ndarray,
    up: np.ndarray,
    lo: np.ndarray,
    probs: np.ndarray,
    rewards: np.ndarray,
    level: float,
    goal: float,
    discount: float,
) -> tuple[int, int, float]:
    """The trial's next step: action, observation and the child's upper target.

    Action: argmax of the upper ``Q``. Observation: the largest weighted excess gap
    ``(V̄ − V)(τ) − P(o) ε γ^-(t+1)``. Target: what the child's upper bound must reach for the
    parent's upper ``Q`` to reach ``goal``.
    """
    n_a = q_up.shape[0]
    n_z = probs.shape[0] // n_a
    a = int(np.argmax(q_up))
    o_best = -1
    e_best = -np.inf
    total = 0.0
    for o in range(n_z):
        j = a * n_z + o
        total += up[j]
        p = probs[j]
        if p > 0.0:
            excess = up[j] - lo[j] - p * level / discount
            if excess > e_best:
                e_best = excess
                o_best = o
    j = a * n_z + o_best
    target = (goal - rewards[a] - discount * (total - up[j])) / (discount * probs[j])
    return a, o_best, target


class _Search:
    """The state of one solve: model, bounds, belief tree and counters."""

    def __init__(self, pm: PointModel, fib: np.ndarray, alphas: AlphaSet) -> None:
        self.pm = pm
        self.alphas = alphas
        self.look = Lookahead(pm, alphas, fib)
        self.points = self.look.points
        self.beliefs = BeliefRows(pm.n_states, sparse_belief(pm.start))
        self.children: dict[tuple[int, int, int], int] = {}
        self.known: dict[tuple[bytes, bytes], int] = {self._key(*self.beliefs[0]): 0}
        self.backups = 0
        self.visited: list[tuple[np.ndarray, np.ndarray]] = []
        self.max_visited = 1_000
        self.prune_speed = 0.0
        """Seconds per (belief entry × vector) of the last pruning of the lower bound."""

    @staticmethod
    def _key(b_idx: np.ndarray, b_val: np.ndarray) -> tuple[bytes, bytes]:
        return b_idx.tobytes(), np.round(b_val, 11).tobytes()

    def evaluate(self, node: int) -> _Bounds:
        """One look-ahead at ``node``; lowers its upper point when the backup is tighter.

        Returns ``(lo, up, best, probs, rewards, q_lo, q_up, v_lo, v_up)``: the arrays of
        :class:`Lookahead` and the bounds at the node (``v_up`` after the upper backup).
        """
        b_idx, b_val = self.beliefs[node]
        lo, up, best, probs, rewards, q_lo, q_up = self.look(b_idx, b_val)
        v_up = up[-1]
        backed = q_up.max()
        if backed < v_up - 1e-12 * (1.0 + abs(v_up)):
            self.points.set(node, b_idx, b_val, backed)
            v_up = backed
        return lo, up, best, probs, rewards, q_lo, q_up, float(lo[-1]), float(v_up)

    def backup(self, node: int) -> tuple[float, float]:
        """Back up both bounds at ``node``; returns its (lower, upper) bounds afterwards."""
        _, _, best, _, _, q_lo, _, v_lo, v_up = self.evaluate(node)
        self.backups += 1
        a = int(np.argmax(q_lo))
        if q_lo[a] > v_lo + 1e-10 * (1.0 + abs(v_lo)):
            n_z = self.pm.n_observations
            vec = backed_vector(self.pm, a, best[a * n_z : (a + 1) * n_z], self.alphas.vt)
            self.alphas.add(vec, a)
            v_lo = q_lo[a]
        return float(v_lo), float(v_up)

    def backup_lower(self, node: int) -> None:
        """A lower-bound backup at ``node`` alone (no sawtooth: about a third of the cost)."""
        self.backup_lower_at(*self.beliefs[node])

    def backup_lower_at(self, b_idx: np.ndarray, b_val: np.ndarray) -> None:
        """A lower-bound backup at the sparse belief ``(b_idx, b_val)``."""
        lo, _, best, _, _, q_lo, _ = self.look(b_idx, b_val, lower_only=True)
        self.backups += 1
        a = int(np.argmax(q_lo))
        v_lo = lo[-1]
        if q_lo[a] > v_lo + 1e-10 * (1.0 + abs(v_lo)):
            n_z = self.pm.n_observations
            vec = backed_vector(self.pm, a, best[a * n_z : (a + 1) * n_z], self.alphas.vt)
            self.alphas.add(vec, a)

    def rollout(self, depth: int, rng: np.random.Generator, deadline: float) -> int:
        """Simulate the lower bound's own policy from ``b0`` and back it up on the way back.

        At each step the action of the maximal vector is taken and the observation drawn from
        ``P(o | b, a)``; the visited beliefs are then backed up (lower bound only) from the
        last to the first and kept for pruning. Returns the number of backups.
        """
        al = self.alphas
        b_idx, b_val = self.beliefs[0]
        path = [(b_idx, b_val)]
        for _ in range(depth):
            if time.perf_counter() > deadline:
                break
            k = int(np.argmax(b_val @ al.vt[b_idx, : al.k]))
            _, n_idx, n_val = self.look.sample_child(b_idx, b_val, int(al.actions[k]), rng)
            if (
                n_idx.shape == b_idx.shape
                and bool(np.all(n_idx == b_idx))
                and float(np.max(np.abs(n_val - b_val))) <= 1e-12
            ):
                break
            b_idx, b_val = n_idx, n_val
            path.append((b_idx, b_val))
        for b in reversed(path):
            self.backup_lower_at(*b)
        self.visited.extend(path)
        return len(path)

    def prune_lower(self, deadline: float = math.inf) -> None:
        """Keep the vectors maximal at some tree node or recently simulated belief.

        The cost grows as (belief entries × vectors); a pruning that the last one's speed
        says would end past ``deadline`` is skipped (fewer vectors never change a bound).
        """
        mat = self.beliefs.matrix()
        if self.visited:
            recent = belief_matrix(self.visited[-self.max_visited :], self.pm.n_states)
            mat = sp.csr_array(sp.vstack([mat, recent], format="csr"))
            del self.visited[: -self.max_visited]
        work = float(mat.nnz) * self.alphas.k
        start = time.perf_counter()
        if start + work * self.prune_speed > deadline:
            return
        self.alphas.prune(mat)
        self.prune_speed = (time.perf_counter() - start) / max(work, 1.0)

    def backup_corners(self, states: np.ndarray, deadline: float) -> int:
        """Upper backups at the corner beliefs ``e_s``; returns how many corners dropped."""
        return self.look.corner_round(states, deadline)

    def child(self, node: int, a: int, o: int) -> int:
        key = (node, a, o)
        found = self.children.get(key)
        if found is None:
            belief = self.look.child(*self.beliefs[node], a, o)
            # Equal beliefs reached along different paths share one node (and one point).
            found = self.known.setdefault(self._key(*belief), len(self.beliefs))
            if found == len(self.beliefs):
                self.beliefs.append(belief)
            self.children[key] = found
        return found


@register("sarsop")
@dataclass(frozen=True)
class SARSOP:
    """Bound-guided point-based solver (SARSOP/HSVI2 style) with a target gap at ``b0``."""

    epsilon: float = 1e-3
    """Target gap ``V̄(b0) − V(b0)``; the trial targets scale as ``ε γ^-t``."""
    time_limit: float | None = None
    """Seconds after which the solve stops with the bounds reached so far."""
    max_trials: int | None = None
    """Stop after this many trials (``None``: no limit)."""
    max_depth: int | None = None
    """Deepest trial; ``None``: the depth at which ``ε γ^-t`` exceeds the initial gap."""
    prune_growth: float = 2.0
    """Prune the lower bound when it has grown by this factor since the last pruning."""
    corner_ratio: float = 1.0
    """Back up the upper bound at every corner belief whenever the trials have made this
    many look-aheads per state since the last such round (0: never)."""
    max_corners: int = 1000
    """Corner backups only on models with at most this many states."""
    lower_sweep: float = 0.5
    """Lower-bound-only backups per node of a trial's path, at most (the sweep's rate halves,
    down to a 32nd of this, after a sweep that closed the gap more slowly per look-ahead than
    the trials did, and doubles back otherwise; 0: no sweeps)."""
    sweep_mode: SweepMode = SweepMode.POLICY
    """Where a sweep backs up (:class:`SweepMode`; its value as a string is accepted)."""
    seed: int = 0
    """Seed of the sweeps' draws (observations of the simulations, tree nodes)."""
    fib_epsilon: float = 1e-4
    """Residual at which the fast informed bound that seeds the upper bound stops."""

    def _check(self) -> None:
        check_options(self.epsilon, None, self.time_limit)
        if self.max_trials is not None and self.max_trials < 0:
            raise InputError(f"max_trials must be non-negative, got {self.max_trials}")
        if self.max_depth is not None and self.max_depth < 1:
            raise InputError(f"max_depth must be at least 1, got {self.max_depth}")
        if not self.lower_sweep >= 0.0:
            raise InputError(f"lower_sweep must be non-negative, got {self.lower_sweep}")
        if self.sweep_mode not in _POLICY_SHARE:
            raise InputError(
                f"sweep_mode must be one of {', '.join(SweepMode)}, got {self.sweep_mode!r}"
            )
        if not self.corner_ratio >= 0.0:
            raise InputError(f"corner_ratio must be non-negative, got {self.corner_ratio}")
        if not self.prune_growth > 1.0:
            raise InputError(f"prune_growth must exceed 1, got {self.prune_growth}")

    def solve(self, model: POMDP) -> Solution:
        self._check()
        t0 = time.perf_counter()
        deadline = math.inf if self.time_limit is None else t0 + self.time_limit
        pm = prepare_discounted(model, "sarsop")
        fib, _, _ = fib_upper_bound(
            pm, epsilon=self.fib_epsilon, deadline=t0 + 0.25 * (deadline - t0)
        )
        blind = blind_lower_bound(pm, deadline=t0 + 0.35 * (deadline - t0))
        search = _Search(pm, fib, AlphaSet(blind, np.arange(pm.n_actions)))
        g, eps = pm.discount, self.epsilon
        lo0, up0 = search.backup(0)
        depth_cap = self.max_depth
        if depth_cap is None:
            span = max(up0 - lo0, eps)
            depth_cap = max(1, math.ceil(math.log(span / eps) / math.log(1.0 / g)) + 1)
        trials, pruned_at, points_at = 0, search.alphas.k, 0
        corners = np.arange(pm.n_states if pm.n_states <= self.max_corners else 0)
        rng = np.random.default_rng(self.seed)
        # Lower-bound sweeps: ``rate`` backups per trial node, earned as credit. The rate
        # follows where the gap closes faster per look-ahead: it doubles after a sweep whose
        # gain in V(b0) per backup beat the trials' recent gain in V̄(b0) per look-ahead (a
        # lower-only backup counted as half a look-ahead), and halves otherwise, within
        # [lower_sweep / 32, lower_sweep].
        credit, rate, trial_gain = 0.0, self.lower_sweep, 0.0
        corner_due = self.corner_ratio * pm.n_states
        while up0 - lo0 > eps and time.perf_counter() < deadline:
            if self.max_trials is not None and trials >= self.max_trials:
                break
            path = self._descend(search, lo0 + eps, depth_cap, deadline)
            for node in reversed(path):
                lo, up = search.backup(node)
            trial_gain = 0.7 * trial_gain + 0.3 * max(up0 - up, 0.0) / (2 * len(path))
            lo0, up0 = max(lo0, lo), up
            trials += 1
            credit += rate * len(path)
            if credit >= 1.0 and self.lower_sweep > 0.0:
                before = lo0
                done = self._sweep(search, credit, depth_cap, rng, deadline)
                credit -= done
                lo0 = max(lo0, search.alphas.value(*search.beliefs[0]))
                better = (lo0 - before) / (0.5 * max(done, 1)) > trial_gain
                rate = 2 * rate if better else rate / 2
                rate = min(max(rate, self.lower_sweep / 32), self.lower_sweep)
            if search.alphas.k > max(self.prune_growth * pruned_at, pruned_at + 64):
                search.prune_lower(deadline)
                pruned_at = search.alphas.k
            if search.points.n > max(self.prune_growth * points_at, points_at + 256):
                search.points.prune(pm.n_states)
                points_at = search.points.n
            corner_due -= 2 * len(path)
            if corners.size and self.corner_ratio > 0.0 and corner_due <= 0:
                search.backup_corners(corners, deadline)
                corner_due = self.corner_ratio * pm.n_states
        if time.perf_counter() < deadline:
            # Past the time limit the last pruning is skipped: on RockSample_7_8 it costs
            # seconds, and the bound at b0 is the same either way.
            search.prune_lower(deadline)
        vectors, actions = search.alphas.policy_arrays(release=True)
        policy = AlphaVectorPolicy(vectors, actions)
        gap = up0 - lo0
        stats = SolveStats(
            iterations=trials,
            vectors=len(policy),
            seconds=time.perf_counter() - t0,
            converged=gap <= eps,
            residual=gap,
            epsilon=eps,
            extra={
                "gap": gap,
                "belief_points": len(search.beliefs),
                "upper_points": search.points.n,
                "backups": search.backups,
                "max_depth": depth_cap,
            },
        )
        return Solution(policy=policy, stats=stats, lower=policy.value(pm.start), upper=up0)

    def _sweep(
        self,
        search: _Search,
        budget: float,
        depth_cap: int,
        rng: np.random.Generator,
        deadline: float,
    ) -> int:
        """About ``budget`` lower-bound-only backups; returns how many were made."""
        done = 0
        share = _POLICY_SHARE[SweepMode(self.sweep_mode)]
        while done < share * budget and time.perf_counter() < deadline:
            done += search.rollout(depth_cap, rng, deadline)
        rest = int(budget - done)
        if rest > 0 and len(search.beliefs) > 1:
            for node in rng.integers(0, len(search.beliefs), size=rest):
                search.backup_lower(int(node))
            done += rest
        return done

    def _descend(
        self, search: _Search, target: float, depth_cap: int, deadline: float
    ) -> list[int]:
        """One trial from the root; returns the visited nodes, root first."""
        pm = search.pm
        g, eps = pm.discount, self.epsilon
        node, path = 0, [0]
        for t in range(depth_cap):
            lo, up, _, probs, rewards, q_lo, q_up, v_lo, v_up = search.evaluate(node)
            level = eps * g ** (-t)
            goal = max(target, max(v_lo, q_lo.max()) + level)
            if v_up <= goal or time.perf_counter() > deadline:
                break
            a, o, target = _choose(q_up, up, lo, probs, rewards, level, goal, g)
            node = search.child(node, a, o)
            path.append(node)
        return path
