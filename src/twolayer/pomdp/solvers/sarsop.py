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

A trial (descent and path backups) and a sweep are each one numba call
(:mod:`._trials`); a time limit reaches them as a number of look-aheads, from the speed of
the last call.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass

import numpy as np

from twolayer.errors import InputError
from twolayer.pomdp.model import POMDP
from twolayer.pomdp.policy import AlphaVectorPolicy
from twolayer.pomdp.solvers._pointbased import (
    AlphaSet,
    blind_lower_bound,
    check_options,
    fib_upper_bound,
    prepare_discounted,
)
from twolayer.pomdp.solvers._trials import NO_LIMIT, SearchState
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


class _Pace:
    """How many look-aheads fit before the deadline, at the speed of the last kernel call.

    A trial or sweep is one numba call that cannot read the clock, so it is given a number
    of look-aheads instead of a deadline; the speed is measured on each call.
    """

    def __init__(self, deadline: float) -> None:
        self.deadline = deadline
        self.per_look = 0.0
        """Seconds per look-ahead of the last call that made any."""

    def limit(self) -> int:
        """Look-aheads the next call may make (:data:`NO_LIMIT` without a time limit)."""
        if math.isinf(self.deadline):
            return NO_LIMIT
        if self.per_look <= 0.0:
            return 1
        left = self.deadline - time.perf_counter()
        return int(min(max(left / self.per_look, 1.0), NO_LIMIT))

    def record(self, seconds: float, looks: int) -> None:
        if looks > 0:
            self.per_look = seconds / looks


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
        search = SearchState(pm, fib, AlphaSet(blind, np.arange(pm.n_actions)))
        g, eps = pm.discount, self.epsilon
        # Separate paces: a sweep's lower-only look-aheads cost a fraction of a trial's.
        pace, sweep_pace = _Pace(deadline), _Pace(deadline)
        start = time.perf_counter()
        lo0, up0 = search.backup_root(eps)
        pace.record(time.perf_counter() - start, 1)
        sweep_pace.record(time.perf_counter() - start, 1)
        depth_cap = self.max_depth
        if depth_cap is None:
            span = max(up0 - lo0, eps)
            depth_cap = max(1, math.ceil(math.log(span / eps) / math.log(1.0 / g)) + 1)
        trials, pruned_at, points_at = 0, search.alphas.k, 0
        corners = np.arange(pm.n_states if pm.n_states <= self.max_corners else 0)
        rng = np.random.default_rng(self.seed)
        share = _POLICY_SHARE[SweepMode(self.sweep_mode)]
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
            looks, start = search.work_done, time.perf_counter()
            length, lo, up = search.trial(lo0 + eps, depth_cap, eps, pace.limit())
            pace.record(time.perf_counter() - start, search.work_done - looks)
            trial_gain = 0.7 * trial_gain + 0.3 * max(up0 - up, 0.0) / (2 * length)
            lo0, up0 = max(lo0, lo), up
            trials += 1
            credit += rate * length
            if credit >= 1.0 and self.lower_sweep > 0.0:
                before = lo0
                looks, start = search.work_done, time.perf_counter()
                done = search.sweep(credit, share, depth_cap, rng, sweep_pace.limit())
                sweep_pace.record(time.perf_counter() - start, search.work_done - looks)
                credit -= done
                lo0 = max(lo0, search.alphas.value(*search.tree[0]))
                better = (lo0 - before) / (0.5 * max(done, 1)) > trial_gain
                rate = 2 * rate if better else rate / 2
                rate = min(max(rate, self.lower_sweep / 32), self.lower_sweep)
            if search.alphas.k > max(self.prune_growth * pruned_at, pruned_at + 64):
                search.prune_lower(deadline)
                pruned_at = search.alphas.k
            due = search.points.n > max(self.prune_growth * points_at, points_at + 256)
            if due and search.prune_points(deadline):
                points_at = search.points.n
            corner_due -= 2 * length
            if corners.size and self.corner_ratio > 0.0 and corner_due <= 0:
                search.look.corner_round(corners, deadline)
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
                "belief_points": len(search.tree),
                "upper_points": search.points.n,
                "backups": search.backups,
                "lookaheads": search.looks,
                "refreshed": search.refreshes,
                "max_depth": depth_cap,
            },
        )
        return Solution(policy=policy, stats=stats, lower=policy.value(pm.start), upper=up0)
