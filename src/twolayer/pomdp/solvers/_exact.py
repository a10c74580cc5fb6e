"""The value-iteration loop shared by the exact solvers (enumeration, witness, incprune).

Value iteration over piecewise-linear convex value functions (Sondik 1971; Smallwood & Sondik
1973) starts from ``V_0 = {0}`` (or, with ``initial="blind"``, from the blind policies'
values) and applies an exact backup ``V_n = H V_{n-1}`` per epoch; the
solvers differ only in how they compute ``H`` (see each module). This module owns the epoch
loop, the stopping rule, the error bound, the time limit and the policy graph.

Stopping rule (infinite horizon, ``horizon=None``): stop after the first epoch whose Bellman
residual ``r_n = max_b |V_n(b) - V_{n-1}(b)|`` is below ``stop_delta``. It is decided without
LPs where possible: ``max_min_distance`` between the two vector sets bounds ``r_n`` from
above (stop if below ``stop_delta``), the largest difference at the pooled witness beliefs
bounds it from below (continue if not below ``stop_delta``); only in between are
``|V_n| + |V_{n-1}|`` LPs solved for the exact residual.

Error bound: if each backup is exact up to ``e`` (``0 <= (HV)(b) - (H_e V)(b) <= e``, with
``e = stages * epsilon`` for epsilon-pruning, ``stages`` the number of epsilon-pruned
operations on a vector's path through one backup), then
``max_b |V*(b) - V_n(b)| <= (gamma r_n + e) / (1 - gamma)``. For a finite horizon ``h`` the
bound on ``V*_h - V_h`` is ``e (1 + gamma + ... + gamma^(h-1))`` (0 when exact). With
``epsilon > 0`` the residual settles near a multiple of ``e`` rather than 0, so such solves
need a ``stop_delta`` of that order (or a time limit) to stop.

Acceleration (``evaluate=True``, infinite horizon, ``gamma < 1``): after each epoch the
policy graph of ``V_n`` is evaluated exactly (one sparse linear system) and the next backup
takes ``U_n = prune(V_n U X_n)`` as its input instead of ``V_n``. The stopping rule and the
bound above hold unchanged with ``U_{n-1}`` in place of ``V_{n-1}`` (they only use
``V_n = H U_{n-1}`` and the contraction of ``H``); the fixed point is the same, reached in
far fewer epochs because the graph's values already sit near it (Hansen 1998).

Policy graph: node ``k`` of the returned graph is vector ``k``; ``successors[k, o]`` is the
vector of the returned set nearest (max-norm) to the input vector that the backup chose
after observation ``o`` (-1: ``o`` cannot follow the node's action, or horizon 1). For a
converged solve the input and output sets agree within the residual, so the graph is a
stationary controller whose value is the policy's. For a finite horizon it is an
approximation; the exact one-step successors, into ``stats.extra["previous_vectors"]``,
are ``stats.extra["previous_successors"]``.
"""

from __future__ import annotations

import enum
import os
import time
import warnings
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from twolayer.errors import InputError
from twolayer.pomdp.model import POMDP
from twolayer.pomdp.policy import AlphaVectorPolicy, PolicyGraph
from twolayer.pomdp.solvers._pointbased import blind_lower_bound, prepare
from twolayer.pomdp.solvers.base import Solution, SolveStats
from twolayer.pomdp.solvers.kernels import (
    DEFAULT_TOL,
    Pruned,
    lark_filter,
    max_min_distance,
    projection,
    projection_operators,
)
from twolayer.pomdp.solvers.lp import RegionLP

_POOL_SIZE = 256
"""Witness beliefs remembered between pruning calls (most recent first)."""


class OutOfTime(Exception):
    """Raised inside a backup when the solve's time limit has passed."""


@dataclass(frozen=True)
class VectorSet:
    """Alpha vectors with their provenance.

    ``vectors`` (K, S); ``actions`` (K,) the action of each vector's one-step plan;
    ``choices`` (K, Z) the index, in the previous epoch's set, of the vector followed after
    each observation (-1: the observation cannot occur after that action).
    """

    vectors: np.ndarray
    actions: np.ndarray
    choices: np.ndarray

    def __len__(self) -> int:
        return int(self.vectors.shape[0])

    def take(self, index: np.ndarray) -> VectorSet:
        return VectorSet(self.vectors[index], self.actions[index], self.choices[index])

    @staticmethod
    def concat(parts: list[VectorSet]) -> VectorSet:
        return VectorSet(
            np.vstack([p.vectors for p in parts]),
            np.concatenate([p.actions for p in parts]),
            np.vstack([p.choices for p in parts]),
        )


@dataclass
class Context:
    """What a backup may use: the dense model, the projections, the LP and the belief pool."""

    T: np.ndarray
    """(A, S, S)."""
    O: np.ndarray
    """(A, S, Z)."""
    R: np.ndarray
    """(A, S)."""
    discount: float
    operators: np.ndarray
    """(A, Z, S, S), see :func:`~twolayer.pomdp.solvers.kernels.projection_operators`."""
    lp: RegionLP
    deadline: float | None
    tol: float = DEFAULT_TOL
    pool: deque[np.ndarray] = field(default_factory=lambda: deque(maxlen=_POOL_SIZE))
    """The last :data:`_POOL_SIZE` LP witness beliefs, oldest first (add with :meth:`remember`)."""
    anchors: np.ndarray | None = None
    """(K, S): a belief where each vector of the last epoch's set is best."""
    _inverses: np.ndarray | None = None
    """(A, Z, S, S): the pseudo-inverses of ``M[a, o]^T`` (built on first use)."""
    _points: np.ndarray | None = None
    """:meth:`points` until the pool or the anchors change."""
    _preimages: list[list[np.ndarray]] | None = None
    """:meth:`preimages` of every ``(a, o)`` until the anchors change."""
    _probes: dict[tuple[int, int] | None, np.ndarray] = field(default_factory=dict)
    """:meth:`probes` until the pool or the anchors change."""

    @property
    def n_states(self) -> int:
        return int(self.R.shape[1])

    @property
    def n_actions(self) -> int:
        return int(self.R.shape[0])

    @property
    def n_observations(self) -> int:
        return int(self.O.shape[2])

    def tick(self) -> None:
        if self.deadline is not None and time.perf_counter() > self.deadline:
            raise OutOfTime

    def points(self) -> np.ndarray:
        """The pooled witness beliefs and the anchors, (M, S) (M may be 0)."""
        if self._points is None:
            parts = [np.array(self.pool)] if self.pool else []
            if self.anchors is not None:
                parts.append(self.anchors)
            self._points = np.vstack(parts) if parts else np.empty((0, self.n_states))
            self._probes.clear()
        return self._points

    def probes(self, key: tuple[int, int] | None = None) -> np.ndarray:
        """The probe beliefs of a prune, (M, S): the simplex corners, :meth:`points` and, for
        the projection set ``key = (a, o)``, its :meth:`preimages`."""
        points = self.points()
        found = self._probes.get(key)
        if found is None:
            parts = [np.eye(self.n_states), points]
            if key is not None:
                parts.append(self.preimages(*key))
            found = self._probes[key] = np.vstack(parts)
        return found

    def remember(self, beliefs: np.ndarray | list[np.ndarray]) -> None:
        """Add LP witness beliefs (L, S) to the pool."""
        if len(beliefs):
            self.pool.extend(beliefs)
            self._points = None
            self._probes.clear()

    def set_anchors(self, anchors: np.ndarray) -> None:
        """Replace the anchors (one belief per vector of the new epoch's set)."""
        self.anchors = anchors
        self._points = None
        self._preimages = None
        self._probes.clear()

    def preimages(self, a: int, o: int) -> np.ndarray:
        """Beliefs ``b`` with ``M[a, o]^T b`` proportional to an anchor, (M, S), clipped to
        the simplex: where the projected copy of a previous vector is likely to be best.

        ``Gamma^{a,o}_k . b = R[a].b / Z + alpha_k . (M[a, o]^T b)``, so projection ``k`` is
        best at ``b`` exactly when ``alpha_k`` is best at ``M[a, o]^T b``; inverting that map
        (least squares) turns the previous epoch's witness beliefs into probes for the
        projection sets. Any belief is a valid probe, so an inexact inverse is harmless.
        """
        if self.anchors is None:
            return np.empty((0, self.n_states))
        if self._preimages is None:
            if self._inverses is None:
                self._inverses = np.linalg.pinv(np.swapaxes(self.operators, 2, 3))
            # The least-squares (min-norm) inverse, for every (a, o) at once: (A, Z, K, S).
            raw = np.einsum("azst,kt->azks", self._inverses, self.anchors)
            np.clip(raw, 0.0, None, out=raw)
            total = raw.sum(axis=3)
            ok = total > 0
            raw[ok] /= total[ok][:, None]
            self._preimages = [
                [raw[i, j][ok[i, j]] for j in range(ok.shape[1])] for i in range(ok.shape[0])
            ]
        return self._preimages[a][o]

    def project(self, previous: np.ndarray) -> np.ndarray:
        """Projection sets of the previous vectors, (A, Z, K, S)."""
        return projection(self.operators, self.R, previous)

    def prune(
        self,
        vectors: np.ndarray,
        epsilon: float = 0.0,
        *,
        projection: tuple[int, int] | None = None,
    ) -> Pruned:
        """The parsimonious subset (Lark's filter with :meth:`probes` as probe beliefs; give
        ``projection = (a, o)`` when pruning that projection set); its LP witness beliefs
        join the pool."""
        self.tick()
        pruned = lark_filter(
            vectors,
            self.lp,
            epsilon=epsilon,
            tol=self.tol,
            points=self.probes(projection),
            tick=self.tick,
            corners=False,
        )
        self.remember(pruned.found)
        return pruned


class Backup(Protocol):
    """One exact DP backup: ``previous`` (K, S) -> the new set with provenance."""

    def __call__(self, ctx: Context, previous: np.ndarray, epsilon: float) -> VectorSet: ...


class Initial(enum.StrEnum):
    """The value function an infinite-horizon exact solve starts from (:attr:`Options.initial`)."""

    ZERO = "zero"
    """``V_0 = {0}``."""
    BLIND = "blind"
    """The blind policies' values: a lower bound on ``V*`` (needs a discount below 1)."""


@dataclass(frozen=True)
class Options:
    """The options every exact solver takes; the solver classes inherit them.

    ``horizon``: number of backups from ``V_0 = 0`` (None: until the residual falls below
    ``stop_delta``); ``epsilon``: epsilon-pruning tolerance; ``time_limit``: seconds, after
    which the last complete epoch is returned with ``converged=False``; ``max_iterations``
    caps the epochs of an infinite-horizon solve; ``evaluate`` (infinite horizon, discount
    below 1) mixes the exact values of each epoch's policy graph into the next backup's
    input, which reaches the fixed point in a few epochs instead of hundreds.

    ``initial`` (infinite horizon, discount below 1): ``"zero"`` starts from ``V_0 = {0}``,
    ``"blind"`` from the values of the blind policies "always take action a" (one vector per
    action, :func:`~twolayer.pomdp.solvers._pointbased.blind_lower_bound` iterated from
    below to 1e-12), a lower bound on ``V*``.
    ``monotone`` (needs ``initial="blind"``) keeps each backup's input in the next one:
    ``U_n = prune(V_n U X_n U U_{n-1})``. Every vector involved is then the value of a real
    policy, so ``U_n`` is a lower bound on ``V*`` that never decreases, however coarse the
    epsilon-pruning; a solve that does not converge returns the epoch whose ``V_n(b0)`` is
    highest (docs/solvers-exact.md, "Monotone iteration").
    """

    horizon: int | None = None
    epsilon: float = 0.0
    time_limit: float | None = None
    stop_delta: float = 1e-9
    max_iterations: int | None = 10_000
    evaluate: bool = True
    initial: Initial = Initial.ZERO
    monotone: bool = False

    def __post_init__(self) -> None:
        # The CLI and make_solver pass plain strings: store the member, or refuse the value.
        if not isinstance(self.initial, Initial):
            try:
                object.__setattr__(self, "initial", Initial(self.initial))
            except ValueError:
                names = ", ".join(m.value for m in Initial)
                solver = getattr(self, "name", type(self).__name__)
                raise InputError(
                    f"{solver}: initial must be one of {names}, not {self.initial!r}"
                ) from None


def check_options(opts: Options, name: str) -> None:
    """Raise :class:`InputError` on an option that cannot work."""
    if opts.horizon is not None and opts.horizon < 1:
        raise InputError(f"{name}: horizon must be at least 1, not {opts.horizon}")
    if opts.epsilon < 0:
        raise InputError(f"{name}: epsilon must be >= 0, not {opts.epsilon}")
    if opts.time_limit is not None and opts.time_limit <= 0:
        raise InputError(f"{name}: time_limit must be positive, not {opts.time_limit}")
    if opts.stop_delta <= 0:
        raise InputError(f"{name}: stop_delta must be positive, not {opts.stop_delta}")
    if opts.max_iterations is not None and opts.max_iterations < 1:
        raise InputError(f"{name}: max_iterations must be at least 1")
    if opts.initial is not Initial.ZERO and opts.horizon is not None:
        raise InputError(f"{name}: initial='{opts.initial}' needs an infinite horizon")
    if not isinstance(opts.monotone, bool):
        raise InputError(f"{name}: monotone must be true or false, not {opts.monotone!r}")
    if opts.monotone and opts.initial is not Initial.BLIND:
        raise InputError(
            f"{name}: monotone=True needs initial='blind' (a lower bound to start from); "
            "from V_0 = 0 the kept inputs need not be achievable values"
        )


def _residual(ctx: Context, new: np.ndarray, old: np.ndarray, delta: float) -> float:
    """An upper bound on ``max_b |V_new(b) - V_old(b)|``, exact when it is near ``delta``."""
    upper = max(max_min_distance(new, old), max_min_distance(old, new))
    if upper < delta:
        return upper
    probe = np.vstack([np.eye(ctx.n_states), ctx.points()])
    lower = float(np.max(np.abs(np.max(probe @ new.T, axis=1) - np.max(probe @ old.T, axis=1))))
    if lower >= delta:
        return upper
    exact = 0.0
    for rows, candidates in ((old, new), (new, old)):
        ctx.lp.reset()
        ctx.lp.add_rows(rows)
        for c in candidates:
            ctx.tick()
            _, belief = ctx.lp.advantage(c)
            # The gap at the LP's optimal belief, in plain arithmetic: the LP's objective is
            # only accurate to its feasibility tolerance, far coarser than stop_delta.
            exact = max(exact, float(c @ belief - np.max(rows @ belief)))
    return min(upper, max(exact, lower))


def evaluate_controller(
    ctx: Context, actions: np.ndarray, successors: np.ndarray
) -> np.ndarray | None:
    """Exact values (K, S) of the finite-state controller (node k: ``actions[k]``, then
    ``successors[k, o]``; -1 = stop), or None when the linear system is singular.

    Solves ``x_k = R[a_k] + sum_o M[a_k, o] x_{succ(k, o)}`` (``M`` the projection operators)
    as one sparse system of ``K * S`` unknowns.
    """
    n_k, n_z = successors.shape
    n_s = ctx.n_states
    rows, cols, data = [], [], []
    block_r, block_c = np.meshgrid(np.arange(n_s), np.arange(n_s), indexing="ij")
    for k in range(n_k):
        a = actions[k]
        for o in range(n_z):
            j = successors[k, o]
            if j < 0:
                continue
            rows.append(k * n_s + block_r.ravel())
            cols.append(j * n_s + block_c.ravel())
            data.append(-ctx.operators[a, o].ravel())
    n = n_k * n_s
    if rows:
        coupling = sp.csr_array(
            (np.concatenate(data), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
        )
    else:
        coupling = sp.csr_array((n, n))
    system = sp.eye_array(n, format="csr") + coupling
    with warnings.catch_warnings():
        warnings.simplefilter("error", spla.MatrixRankWarning)
        try:
            x = spla.spsolve(system.tocsc(), ctx.R[actions].ravel())
        except (spla.MatrixRankWarning, RuntimeError):
            return None
    values = np.asarray(x).reshape(n_k, n_s)
    return values if np.all(np.isfinite(values)) else None


def _accelerate(
    ctx: Context, current: VectorSet, previous: np.ndarray, *, evaluate: bool, keep: bool
) -> np.ndarray:
    """The next backup's input: ``prune(V_n U X)``, ``X`` the values of ``V_n``'s controller
    (``evaluate``), with the last input ``previous`` added when ``keep`` (monotone mode).

    The controller follows each vector's one-step choices, with the previous-epoch vector
    replaced by the nearest vector of ``V_n`` (as in the returned policy graph). Its exact
    values are achievable, so mixing them in never lowers the input and typically jumps most
    of the way to the fixed point (the idea of policy iteration, Hansen 1998).
    """
    parts = [current.vectors]
    if evaluate:
        mapping = _nearest(current.vectors, previous)
        successors = np.where(current.choices >= 0, mapping[np.maximum(current.choices, 0)], -1)
        values = evaluate_controller(ctx, current.actions, successors)
        if values is not None:
            parts.append(values)
    if keep:
        parts.append(previous)
    if len(parts) == 1:
        return current.vectors
    both = np.vstack(parts)
    pruned = ctx.prune(both)
    ctx.set_anchors(pruned.beliefs)
    return both[pruned.kept]


def _nearest(targets: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Index of the target vector nearest (max-norm) to each query vector."""
    out = np.empty(queries.shape[0], dtype=np.int64)
    step = max(1, 2**22 // max(1, targets.size))  # bounds the temporary to ~32 MB
    for lo in range(0, queries.shape[0], step):
        chunk = queries[lo : lo + step]
        gaps = np.abs(chunk[:, None, :] - targets[None, :, :]).max(axis=2)
        out[lo : lo + step] = np.argmin(gaps, axis=1)
    return out


def dense_bytes(model: POMDP) -> int:
    """Bytes of the dense arrays an exact solve builds before its first epoch: ``T``
    (A, S, S), ``O`` (A, S, Z), the projection operators and their pseudo-inverses
    (A, Z, S, S) each, float64."""
    a, s, z = model.n_actions, model.n_states, model.n_observations
    return 8 * (a * s * s + a * s * z + 2 * a * z * s * s)


def physical_memory() -> int | None:
    """This machine's physical memory in bytes, where the system reports it."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, OSError, ValueError):
        return None


def check_memory(model: POMDP, name: str) -> None:
    """Refuse, with the estimate, a model whose dense arrays exceed the physical memory."""
    need = dense_bytes(model)
    have = physical_memory()
    if have is not None and need > have:
        raise InputError(
            f"{name}: an exact solve of this model ({model.n_states} states, "
            f"{model.n_actions} actions, {model.n_observations} observations) needs at least "
            f"{need / 2**30:.1f} GiB for its dense arrays, more than this machine's "
            f"{have / 2**30:.1f} GiB; use a point-based solver (sarsop, perseus or pbvi)"
        )


def solve_exact(model: POMDP, opts: Options, backup: Backup, *, stages: int, name: str) -> Solution:
    """Run exact value iteration with ``backup`` and package the result.

    ``stages`` is the number of epsilon-pruned operations per backup (for the error bound).
    Sparse models are converted to dense arrays: exact methods only finish on small models.
    """
    check_options(opts, name)
    check_memory(model, name)
    start_time = time.perf_counter()
    deadline = None if opts.time_limit is None else start_time + opts.time_limit
    dense = model.to_dense()
    T = np.asarray(dense.T, dtype=np.float64)
    O = np.asarray(dense.O, dtype=np.float64)
    gamma = dense.discount
    ctx = Context(
        T=T,
        O=O,
        R=np.asarray(dense.R, dtype=np.float64),
        discount=gamma,
        operators=projection_operators(T, O, gamma),
        lp=RegionLP(dense.n_states),
        deadline=deadline,
    )
    impossible = O.max(axis=1) <= 0.0  # (A, Z): observation o never follows action a
    if opts.initial is Initial.BLIND:
        if gamma >= 1.0:
            raise InputError(f"{name}: initial='blind' needs a discount below 1")
        start_set = blind_lower_bound(prepare(dense), tol=1e-12)
        previous = start_set[ctx.prune(start_set).kept]
    else:
        previous = np.zeros((1, dense.n_states))
    values_b0: list[float] = []
    epoch_seconds: list[float] = []
    best: tuple[float, VectorSet, np.ndarray, float] | None = None
    current: VectorSet | None = None
    last_previous = previous
    epoch_sizes: list[int] = []
    residual: float | None = None
    converged = False
    limit = opts.horizon if opts.horizon is not None else opts.max_iterations
    epoch = 0
    while limit is None or epoch < limit:
        try:
            new = backup(ctx, previous, opts.epsilon)
            new_residual = _residual(ctx, new.vectors, previous, opts.stop_delta)
        except OutOfTime:
            break
        choices = new.choices.copy()
        choices[impossible[new.actions]] = -1
        current = VectorSet(new.vectors, new.actions, choices)
        last_previous = previous
        previous = new.vectors
        residual = new_residual
        epoch += 1
        epoch_sizes.append(len(current))
        values_b0.append(float(np.max(current.vectors @ dense.start)))
        epoch_seconds.append(time.perf_counter() - start_time)
        if opts.monotone and (best is None or values_b0[-1] > best[0]):
            best = (values_b0[-1], current, last_previous, residual)
        if opts.horizon is None and residual < opts.stop_delta:
            converged = True
            break
        mix = opts.horizon is None and opts.evaluate and gamma < 1.0
        if mix or opts.monotone:
            try:
                previous = _accelerate(
                    ctx, current, last_previous, evaluate=mix, keep=opts.monotone
                )
            except OutOfTime:
                break
    if current is None:
        raise InputError(
            f"{name}: the time limit of {opts.time_limit} s passed before the first epoch ended"
        )
    if best is not None and not converged:
        # Monotone mode returns the epoch that is best at b0: V_n itself need not rise (the
        # epsilon-pruning of each backup loses up to e), only its input U_n does.
        _, current, last_previous, residual = best
    e = stages * opts.epsilon
    if opts.horizon is not None and epoch == opts.horizon:
        powers = epoch if gamma == 1.0 else (1.0 - gamma**epoch) / (1.0 - gamma)
        bound: float | None = e * powers
    elif opts.horizon is None and gamma < 1.0 and residual is not None:
        bound = (gamma * residual + e) / (1.0 - gamma)
    else:
        bound = None
    policy = AlphaVectorPolicy(current.vectors, current.actions)
    finite = opts.horizon is not None and epoch == opts.horizon
    if epoch == 1:
        successors = np.full_like(current.choices, -1)
    else:
        mapping = _nearest(current.vectors, last_previous)
        successors = np.where(current.choices >= 0, mapping[np.maximum(current.choices, 0)], -1)
    graph = PolicyGraph(policy, successors)
    value = policy.value(dense.start)
    lower: float | None
    upper: float | None
    if finite:
        lower, upper = value, value + (bound or 0.0)
    elif bound is not None:
        lower, upper = value - bound, value + bound
    else:
        lower = upper = None
    stats = SolveStats(
        iterations=epoch,
        vectors=len(current),
        seconds=time.perf_counter() - start_time,
        lps=ctx.lp.solves,
        converged=converged,
        residual=residual,
        epsilon=opts.epsilon,
        error_bound=bound,
        epoch_vectors=tuple(epoch_sizes),
        extra={
            "previous_vectors": last_previous,
            "previous_successors": current.choices,
            "stop_delta": opts.stop_delta,
            "epoch_values": tuple(values_b0),
            "epoch_seconds": tuple(epoch_seconds),
            "lp_fallbacks": ctx.lp.fallbacks,
        },
    )
    return Solution(policy=policy, stats=stats, lower=lower, upper=upper, graph=graph)


def vectors_per_action(
    ctx: Context, build: Callable[[int], VectorSet], epsilon: float
) -> VectorSet:
    """``prune(U_a build(a))``: the last step that every exact backup shares."""
    parts = [build(a) for a in range(ctx.n_actions)]
    union = VectorSet.concat(parts)
    pruned = ctx.prune(union.vectors, epsilon)
    ctx.set_anchors(pruned.beliefs)
    return union.take(pruned.kept)
