"""Shared kernels of the point-based solvers and the baselines.

The operations are named after the papers that use them:

* :func:`blind_lower_bound` — the value of repeating one action forever, one vector per action
  (Hauskrecht 2000, "Value-function approximations for partially observable Markov decision
  processes", JAIR 13: the *blind policy* bound).
* :func:`mdp_upper_bound` (QMDP) and :func:`fib_upper_bound` (the *fast informed bound*,
  Hauskrecht 2000, eq. 14): one vector per action, both upper bounds of ``V*``.
* :func:`expand` and :func:`lower_children` / :func:`backed_vector` — the point-based backup
  at one belief (Pineau, Gordon & Thrun 2003, eq. 7-9)::

      backup(b) = argmax_a  R[a].b + γ Σ_o max_k α_k . τ(b, a, o)
      τ(b, a, o)(s') = O[a][s', o] Σ_s T[a][s, s'] b(s)        (unnormalised successor)

  Every successor is left unnormalised: ``P(o | b, a) V(b_ao) = V(τ)`` for any positively
  homogeneous ``V`` (max of linear functions, the sawtooth), so no division is needed.
* :func:`sawtooth` — the upper bound of a belief→value point set by the sawtooth
  interpolation (Hauskrecht 2000, §5.3; Smith & Simmons 2005, HSVI2)::

      V̄(b) = c.b + min(0, min_i  min_{s: b_i(s)>0} b(s) / b_i(s) · (v_i − c.b_i))

  with ``c`` the corner values (S,).

Every numba kernel here has a plain-NumPy reference in :mod:`twolayer.pomdp.reference` that
the tests hold it equal to; SARSOP's fused look-ahead is in :mod:`._lookahead`. A model is
prepared once (:class:`PointModel`): transitions as one CSR matrix
``[T[0] | T[1] | ... ]`` of shape (S, A·S) so that all the predictions ``b T[a]`` at a sparse
belief are one sparse row product; observations as a dense (A, S, Z) array. Beliefs are sparse
pairs ``(idx (n,), val (n,))`` of states with positive probability. No (S, S) array is ever
made dense.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from twolayer.errors import InputError
from twolayer.pomdp.model import POMDP
from twolayer.pomdp.solvers._compiled import kernel

if TYPE_CHECKING:
    import scipy.sparse as sp

__all__ = [
    "AlphaSet",
    "Children",
    "KernelModel",
    "PointModel",
    "PointSet",
    "Scratch",
    "backed_vector",
    "backup_lower",
    "belief_matrix",
    "blind_lower_bound",
    "check_options",
    "child_belief",
    "expand",
    "fib_upper_bound",
    "grown",
    "l1_distances",
    "lower_children",
    "mdp_upper_bound",
    "prepare",
    "prepare_discounted",
    "sample_successor",
    "sawtooth",
    "sparse_belief",
]

_MAX_DENSE_OBSERVATIONS = 50_000_000
"""Largest A·S·Z for which the observation array is kept dense (400 MB of float64)."""


class KernelModel(NamedTuple):
    """The prepared model's arrays as one record, the form the numba kernels take."""

    t_indptr: np.ndarray
    """(S+1,) CSR row pointers of the stacked transitions ``[T[0] | ... | T[A-1]]``."""
    t_indices: np.ndarray
    """CSR columns ``a·S + s'`` of the stacked transitions, ascending in each row."""
    t_data: np.ndarray
    """CSR values ``T[a][s, s']`` of the stacked transitions."""
    obs: np.ndarray
    """(A, S, Z) observation probabilities ``O[a, s', o]``."""
    o_indptr: np.ndarray
    """(A·S+1,) CSR row pointers of ``O`` as an (A·S, Z) matrix (row ``a·S + s'``)."""
    o_indices: np.ndarray
    """CSR observation indices of those rows."""
    o_data: np.ndarray
    """CSR values ``O[a, s', o]`` of those rows."""
    rew: np.ndarray
    """(A, S) expected rewards."""


@dataclass(frozen=True, eq=False)
class PointModel:
    """A POMDP laid out for point-based backups (built by :func:`prepare`)."""

    n_states: int
    n_actions: int
    n_observations: int
    discount: float
    R: np.ndarray
    """(A, S) expected rewards."""
    t_indptr: np.ndarray
    """CSR row pointers of ``[T[0] | ... | T[A-1]]``, (S+1,)."""
    t_indices: np.ndarray
    """CSR columns ``a·S + s'`` of the stacked transitions."""
    t_data: np.ndarray
    """CSR values of the stacked transitions."""
    O: np.ndarray
    """(A, S, Z) observation probabilities ``O[a, s', o]``."""
    o_indptr: np.ndarray
    """CSR row pointers of ``O`` as an (A·S, Z) matrix: row ``a·S + s'`` (the column numbering
    of the stacked transitions) lists the observations possible after ``a`` in ``s'``."""
    o_indices: np.ndarray
    """CSR observation indices of those rows."""
    o_data: np.ndarray
    """CSR values ``O[a, s', o]`` of those rows."""
    start: np.ndarray
    """(S,) start belief."""
    sparse_T: tuple[sp.csr_array, ...] | None = None
    """A sparse model's per-action CSR transitions as :func:`prepare` made them (None for a
    dense model: :attr:`T` makes them from the stacked arrays on first use)."""

    @functools.cached_property
    def T(self) -> tuple[sp.csr_array, ...]:
        """Per-action (S, S) CSR transitions ``T[a][s, s']``.

        Of a dense model they are made on first use (the SARSOP solve never needs them, and
        so never imports scipy), from the stacked arrays: the entries of ``T[a]`` in the
        order of ``scipy.sparse.csr_array(model.T[a])``, with its index type.
        """
        if self.sparse_T is not None:
            return self.sparse_T
        import scipy.sparse as sp

        n_s = self.n_states
        rows = np.repeat(np.arange(n_s), np.diff(self.t_indptr))
        act = self.t_indices // n_s
        out = []
        for a in range(self.n_actions):
            keep = act == a
            # scipy's index type for these sizes: int32 when it holds them.
            big = max(int(keep.sum()), n_s) > np.iinfo(np.int32).max
            kind = np.int64 if big else np.int32
            indptr = np.zeros(n_s + 1, dtype=kind)
            np.cumsum(np.bincount(rows[keep], minlength=n_s), out=indptr[1:])
            indices = (self.t_indices[keep] - a * n_s).astype(kind)
            out.append(sp.csr_array((self.t_data[keep], indices, indptr), shape=(n_s, n_s)))
        return tuple(out)

    @property
    def kernel(self) -> KernelModel:
        """The arrays above as the kernels' record (the same arrays, not copies)."""
        return KernelModel(
            self.t_indptr,
            self.t_indices,
            self.t_data,
            self.O,
            self.o_indptr,
            self.o_indices,
            self.o_data,
            self.R,
        )


def check_options(epsilon: float, horizon: int | None, time_limit: float | None) -> None:
    """The checks every point-based solver and baseline makes on its shared options."""
    if not epsilon > 0.0:
        raise InputError(f"epsilon must be positive, got {epsilon}")
    if horizon is not None and horizon < 1:
        raise InputError(f"horizon must be at least 1, got {horizon}")
    if time_limit is not None and not time_limit > 0.0:
        raise InputError(f"time_limit must be positive, got {time_limit}")


def prepare_discounted(model: POMDP, name: str) -> PointModel:
    """:func:`prepare` for an infinite-horizon solve, which needs a discount below 1."""
    pm = prepare(model)
    if not pm.discount < 1.0:
        raise InputError(f"{name} needs a discount below 1 (the model has {pm.discount})")
    return pm


def prepare(model: POMDP) -> PointModel:
    """Lay out ``model`` for the kernels of this module (no dense (S, S) array is made)."""
    n_a, n_s, n_z = model.n_actions, model.n_states, model.n_observations
    if n_a * n_s * n_z > _MAX_DENSE_OBSERVATIONS:
        raise InputError(
            f"model too large for the point-based solvers: A·S·Z = {n_a * n_s * n_z} "
            f"observation entries (limit {_MAX_DENSE_OBSERVATIONS})"
        )
    sparse_T = None
    if model.is_sparse:
        import scipy.sparse as sp

        sparse_T = tuple(sp.csr_array(model.T[a]) for a in range(n_a))
        stacked = sp.csr_array(sp.hstack(sparse_T, format="csr"))
        stacked.sort_indices()
        t_indptr, t_indices, t_data = stacked.indptr, stacked.indices, stacked.data
        O = np.empty((n_a, n_s, n_z))
        for a in range(n_a):
            O[a] = model.O[a].toarray()
    else:
        # [T[0] | ... | T[A-1]] as rows s of (a, s'): the entries in scipy's order.
        dense_t = np.asarray(model.T).transpose(1, 0, 2).reshape(n_s, n_a * n_s)
        t_indptr, t_indices, t_data = _dense_csr(dense_t)
        O = np.array(model.O, dtype=np.float64)
    o_indptr, o_indices, o_data = _dense_csr(O.reshape(n_a * n_s, n_z))
    return PointModel(
        n_states=n_s,
        n_actions=n_a,
        n_observations=n_z,
        discount=model.discount,
        R=np.asarray(model.R, dtype=np.float64),
        t_indptr=t_indptr.astype(np.int64),
        t_indices=t_indices.astype(np.int64),
        t_data=t_data.astype(np.float64),
        O=O,
        o_indptr=o_indptr,
        o_indices=o_indices,
        o_data=o_data,
        start=np.asarray(model.start, dtype=np.float64),
        sparse_T=sparse_T,
    )


def _dense_csr(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSR ``(indptr, indices, data)`` (int64, int64, float64) of a dense 2-D array: the
    entries of ``scipy.sparse.csr_array(matrix)``, in its order, without scipy."""
    rows, cols = np.nonzero(matrix)
    indptr = np.zeros(matrix.shape[0] + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=matrix.shape[0]), out=indptr[1:])
    return indptr, cols.astype(np.int64), matrix[rows, cols].astype(np.float64)


def sparse_belief(belief: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A dense (S,) belief as ``(idx, val)`` over its positive entries."""
    b = np.asarray(belief, dtype=np.float64)
    idx = np.flatnonzero(b > 0.0).astype(np.int64)
    return idx, b[idx]


def _require_discounted(pm: PointModel, solver: str) -> None:
    if not pm.discount < 1.0:
        raise InputError(f"{solver} needs a discount below 1 (the model has {pm.discount})")


# ---- value-function bounds with one vector per action ----------------------------------
def blind_lower_bound(
    pm: PointModel, *, tol: float = 1e-6, max_sweeps: int = 5000, deadline: float | None = None
) -> np.ndarray:
    """(A, S) vectors ``α_a = R[a] + γ T[a] α_a`` (repeat ``a`` forever): a lower bound.

    Iterated from ``min_s R[a, s] / (1 − γ)``, which is below the blind value, so every sweep
    is itself a valid lower bound and stopping early is safe. The sweeps run in a numba
    kernel over the stacked transitions, 64 at a time between looks at ``deadline``
    (:func:`twolayer.pomdp.reference.blind_sweeps` is its plain-NumPy reference).
    """
    _require_discounted(pm, "the blind-policy bound")
    g = pm.discount
    alpha = np.repeat((pm.R.min(axis=1) / (1.0 - g))[:, None], pm.n_states, axis=1)
    done = 0
    while done < max_sweeps:
        chunk = min(64, max_sweeps - done)
        alpha, sweeps, converged = _blind_kernel(pm.kernel, alpha, g, tol, chunk)
        done += sweeps
        if converged:
            break
        if deadline is not None and time.perf_counter() > deadline:
            break
    return alpha


@kernel
def _blind_kernel(
    model: KernelModel,
    alpha: np.ndarray,
    discount: float,
    tol: float,
    max_sweeps: int,
) -> tuple[np.ndarray, int, bool]:
    """Up to ``max_sweeps`` sweeps ``α_a ← R[a] + γ T[a] α_a`` (``reference.blind_sweeps``),
    stopping after the first whose largest change ``δ`` has ``δ γ / (1 − γ) < tol``; returns
    ``(α, sweeps, stopped so)``.

    Row ``s`` of the stacked CSR ``[T[0] | ... ]`` holds ``T[a][s, s']`` at column
    ``a·S + s'`` in ascending order, so each ``T[a][s] . α_a`` is summed in the order of the
    per-action CSR product.
    """
    indptr, indices, data, rew = model.t_indptr, model.t_indices, model.t_data, model.rew
    n_a, n_s = rew.shape
    acc = np.zeros(n_a)
    sweeps = 0
    while sweeps < max_sweeps:
        new = np.empty((n_a, n_s))
        delta = 0.0
        for s in range(n_s):
            acc[:] = 0.0
            for j in range(indptr[s], indptr[s + 1]):
                a = indices[j] // n_s
                acc[a] += data[j] * alpha[a, indices[j] - a * n_s]
            for a in range(n_a):
                v = rew[a, s] + discount * acc[a]
                new[a, s] = v
                d = abs(v - alpha[a, s])
                if d > delta:
                    delta = d
        alpha = new
        sweeps += 1
        if delta * discount / (1.0 - discount) < tol:
            return alpha, sweeps, True
    return alpha, sweeps, False


def _start_values(pm: PointModel, horizon: int | None) -> np.ndarray:
    """(S,) value to start value iteration from: 0 for a finite horizon, else an upper bound."""
    if horizon is not None:
        return np.zeros(pm.n_states)
    _require_discounted(pm, "an infinite-horizon bound")
    return np.full(pm.n_states, max(float(pm.R.max()), 0.0) / (1.0 - pm.discount))


def mdp_upper_bound(
    pm: PointModel,
    *,
    epsilon: float,
    horizon: int | None = None,
    deadline: float | None = None,
) -> tuple[np.ndarray, int, float]:
    """QMDP: ``Q[a] = R[a] + γ T[a] max_a' Q[a']`` by value iteration.

    Returns ``(Q (A, S), sweeps, residual)``. With ``horizon`` the values are the
    ``horizon``-step ones (from 0); without, iteration starts above ``V*`` and stops when the
    residual ``max |V_n − V_{n−1}|`` is below ``epsilon`` (each iterate is an upper bound).
    """
    v = _start_values(pm, horizon)
    g = pm.discount
    q = np.repeat(v[None, :], pm.n_actions, axis=0)
    sweeps, residual = 0, float("inf")
    while True:
        if horizon is not None and sweeps >= horizon:
            break
        q = np.stack([pm.R[a] + g * (pm.T[a] @ v) for a in range(pm.n_actions)])
        new = q.max(axis=0)
        residual = float(np.max(np.abs(new - v)))
        v = new
        sweeps += 1
        if horizon is None and residual < epsilon:
            break
        if deadline is not None and time.perf_counter() > deadline:
            break
    return q, sweeps, residual


@kernel
def _fib_kernel(model: KernelModel, alpha_t: np.ndarray, discount: float) -> np.ndarray:
    """One sweep of the fast informed bound (``reference.fib_backup``) over the stacked CSR
    transitions; ``alpha_t`` is (S, A).

    Row ``s`` of ``[T[0] | ... ]`` holds every ``T[a][s, s']`` at column ``a·S + s'``, so one
    pass over it fills ``y[a, o, a'] = Σ_s' T[a][s, s'] O[a][s', o] α_a'(s')`` for all ``a``.
    """
    indptr, indices, data = model.t_indptr, model.t_indices, model.t_data
    obs, rew = model.obs, model.rew
    n_a, n_s, n_z = obs.shape
    out = np.empty((n_a, n_s))
    y = np.zeros((n_a, n_z, n_a))
    for s in range(n_s):
        for j in range(indptr[s], indptr[s + 1]):
            a = indices[j] // n_s
            t = indices[j] - a * n_s
            p = data[j]
            for o in range(n_z):
                x = p * obs[a, t, o]
                if x != 0.0:
                    for b in range(n_a):
                        y[a, o, b] += x * alpha_t[t, b]
        for a in range(n_a):
            total = 0.0
            for o in range(n_z):
                best = y[a, o, 0]
                for b in range(1, n_a):
                    if y[a, o, b] > best:
                        best = y[a, o, b]
                total += best
                y[a, o, :] = 0.0
            out[a, s] = rew[a, s] + discount * total
    return out


def fib_upper_bound(
    pm: PointModel,
    *,
    epsilon: float,
    horizon: int | None = None,
    deadline: float | None = None,
) -> tuple[np.ndarray, int, float]:
    """The fast informed bound by iteration; returns ``(α (A, S), sweeps, residual)``.

    Same start and stopping rule as :func:`mdp_upper_bound`. The sweeps run in a numba
    kernel (:func:`twolayer.pomdp.reference.fib_backup` is its plain-NumPy reference),
    several per call between looks at ``deadline``: as many as take about 10 ms at the
    speed of the last call (a small model makes hundreds of sweeps of microseconds each).
    """
    v = _start_values(pm, horizon)
    alpha = np.repeat(v[None, :], pm.n_actions, axis=0)
    sweeps, residual, chunk = 0, float("inf"), 1
    while horizon is None or sweeps < horizon:
        most = chunk if horizon is None else min(chunk, horizon - sweeps)
        start = time.perf_counter()
        alpha, done, residual, converged = _fib_sweeps(
            pm.kernel, alpha, pm.discount, epsilon, most, horizon is None
        )
        sweeps += done
        if converged:
            break
        if deadline is not None and time.perf_counter() > deadline:
            break
        per_sweep = (time.perf_counter() - start) / max(done, 1)
        chunk = int(min(max(0.01 / max(per_sweep, 1e-9), 1.0), 256.0))
    return alpha, sweeps, residual


@kernel
def _fib_sweeps(
    model: KernelModel,
    alpha: np.ndarray,
    discount: float,
    epsilon: float,
    most: int,
    stop: bool,
) -> tuple[np.ndarray, int, float, bool]:
    """Up to ``most`` sweeps of :func:`_fib_kernel` from ``alpha`` (A, S); with ``stop``,
    the first whose residual ``max |new − old|`` is below ``epsilon`` is the last. Returns
    ``(α, sweeps, residual, stopped so)``."""
    residual = np.inf
    for done in range(1, most + 1):
        new = _fib_kernel(model, np.ascontiguousarray(alpha.T), discount)
        residual = np.max(np.abs(new - alpha))
        alpha = new
        if stop and residual < epsilon:
            return alpha, done, residual, True
    return alpha, most, residual, False


# ---- successors of one belief ----------------------------------------------------------
@kernel
def _predict_stacked(
    b_idx: np.ndarray,
    b_val: np.ndarray,
    indptr: np.ndarray,
    indices: np.ndarray,
    data: np.ndarray,
    acc: np.ndarray,
    mark: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Sparse row product ``b [T[0] | ... ]``: the (column, value) pairs that are non-zero.

    ``acc`` (A·S,) float and ``mark`` (A·S,) bool are zeroed scratch arrays, left zeroed.
    """
    n_out = 0
    touched = np.empty(64, dtype=np.int64)
    for k in range(b_idx.shape[0]):
        s = b_idx[k]
        p = b_val[k]
        for j in range(indptr[s], indptr[s + 1]):
            c = indices[j]
            if not mark[c]:
                mark[c] = True
                if n_out == touched.shape[0]:
                    bigger = np.empty(2 * n_out, dtype=np.int64)
                    bigger[:n_out] = touched
                    touched = bigger
                touched[n_out] = c
                n_out += 1
            acc[c] += p * data[j]
    cols = np.sort(touched[:n_out])
    vals = np.empty(n_out)
    for k in range(n_out):
        c = cols[k]
        vals[k] = acc[c]
        acc[c] = 0.0
        mark[c] = False
    return cols, vals


@dataclass(frozen=True, eq=False)
class Children:
    """All unnormalised successors ``τ(b, a, o)`` of one belief, column ``j = a·Z + o``.

    ``weights[e, j] = τ(b, a, o)(states[e])``: the mass of successor state ``states[e]`` in
    child ``j``.
    """

    states: np.ndarray
    """(n,) distinct successor states, ascending."""
    weights: np.ndarray
    """(n, A·Z) successor masses."""
    probs: np.ndarray
    """(A, Z) ``P(o | b, a)``."""
    rewards: np.ndarray
    """(A,) ``R[a] . b``."""


class Scratch:
    """Zeroed work arrays reused across calls (one per solve, not shared between threads)."""

    def __init__(self, pm: PointModel) -> None:
        width = pm.n_actions * pm.n_states
        self.acc = np.zeros(width)
        self.mark = np.zeros(width, dtype=np.bool_)
        # One column per child (a, o) and one more for the belief itself.
        self.table = np.zeros((pm.n_states, pm.n_actions * pm.n_observations + 1))
        self.ratios = np.zeros(pm.n_actions * pm.n_observations + 1)


def expand(pm: PointModel, b_idx: np.ndarray, b_val: np.ndarray, scratch: Scratch) -> Children:
    """Every successor ``τ(b, a, o)`` of the sparse belief ``(b_idx, b_val)``."""
    cols, vals = _predict_stacked(
        b_idx, b_val, pm.t_indptr, pm.t_indices, pm.t_data, scratch.acc, scratch.mark
    )
    n_s, n_a, n_z = pm.n_states, pm.n_actions, pm.n_observations
    acts = cols // n_s
    states, where = np.unique(cols - acts * n_s, return_inverse=True)
    masses = vals[:, None] * pm.O[acts, cols - acts * n_s, :]
    weights = np.zeros((states.shape[0], n_a * n_z))
    weights[where[:, None], (acts * n_z)[:, None] + np.arange(n_z)] = masses
    probs = weights.sum(axis=0).reshape(n_a, n_z)
    rewards = pm.R[:, b_idx] @ b_val
    return Children(states=states.astype(np.int64), weights=weights, probs=probs, rewards=rewards)


def lower_children(alphas_t: np.ndarray, ch: Children) -> tuple[np.ndarray, np.ndarray]:
    """``max_k α_k . τ_j`` and its argmax for every child ``j``; ``alphas_t`` is (S, K)."""
    scores = ch.weights.T @ alphas_t[ch.states]
    best = np.argmax(scores, axis=1)
    return scores[np.arange(scores.shape[0]), best], best


def backed_vector(
    pm: PointModel, action: int, chosen: np.ndarray, alphas_t: np.ndarray
) -> np.ndarray:
    """``R[a] + γ Σ_o T[a] (O[a][:, o] ∘ α_{chosen[o]})``: the backed-up vector, (S,).

    ``chosen`` (Z,) holds the vector picked for each observation; ``alphas_t`` is (S, K).
    """
    t = pm.T[action]
    return _backed_kernel(
        t.indptr,
        t.indices,
        t.data,
        pm.O[action],
        pm.R[action],
        alphas_t,
        np.asarray(chosen, dtype=np.int64),
        pm.discount,
    )


@kernel
def _backed_kernel(
    indptr: np.ndarray,
    indices: np.ndarray,
    data: np.ndarray,
    obs: np.ndarray,
    rew: np.ndarray,
    alphas_t: np.ndarray,
    chosen: np.ndarray,
    discount: float,
) -> np.ndarray:
    n_s, n_z = obs.shape
    w = np.zeros(n_s)
    for s in range(n_s):
        acc = 0.0
        for o in range(n_z):
            x = obs[s, o]
            if x != 0.0:
                acc += x * alphas_t[s, chosen[o]]
        w[s] = acc
    out = np.empty(n_s)
    for s in range(n_s):
        acc = 0.0
        for j in range(indptr[s], indptr[s + 1]):
            acc += data[j] * w[indices[j]]
        out[s] = rew[s] + discount * acc
    return out


# ---- the sawtooth upper bound ------------------------------------------------------------
@kernel
def _sawtooth_kernel(
    states: np.ndarray,
    weights: np.ndarray,
    corner: np.ndarray,
    p_indptr: np.ndarray,
    p_indices: np.ndarray,
    p_data: np.ndarray,
    p_delta: np.ndarray,
    n_points: int,
    table: np.ndarray,
    ratios: np.ndarray,
) -> np.ndarray:
    m = weights.shape[1]
    ratios = ratios[:m]
    out = np.zeros(m)
    dip = np.zeros(m)
    for e in range(states.shape[0]):
        s = states[e]
        c = corner[s]
        for j in range(m):
            w = weights[e, j]
            table[s, j] += w
            out[j] += c * w
    for i in range(n_points):
        d = p_delta[i]
        if d >= 0.0:
            continue
        for j in range(m):
            ratios[j] = np.inf
        for k in range(p_indptr[i], p_indptr[i + 1]):
            s = p_indices[k]
            inv = 1.0 / p_data[k]
            alive = False
            for j in range(m):
                r = table[s, j] * inv
                if r < ratios[j]:
                    ratios[j] = r
                if ratios[j] > 0.0:
                    alive = True
            if not alive:
                break
        for j in range(m):
            v = ratios[j] * d
            if v < dip[j]:
                dip[j] = v
    for e in range(states.shape[0]):
        s = states[e]
        for j in range(m):
            table[s, j] = 0.0
    return out + dip


@kernel
def _undominated_points(
    indptr: np.ndarray,
    indices: np.ndarray,
    data: np.ndarray,
    inv: np.ndarray,
    delta: np.ndarray,
    n: int,
    n_states: int,
) -> np.ndarray:
    """(n,) bool: points whose value no other single point's sawtooth reaches."""
    keep = np.ones(n, dtype=np.bool_)
    dense = np.zeros(n_states)
    for i in range(n):
        if delta[i] >= 0.0:
            keep[i] = False
            continue
        for q in range(indptr[i], indptr[i + 1]):
            dense[indices[q]] = data[q]
        limit = delta[i] - 1e-12 * (1.0 + abs(delta[i]))
        for j in range(n):
            if j == i or delta[j] >= limit:
                continue
            ratio = np.inf
            for q in range(indptr[j], indptr[j + 1]):
                r = dense[indices[q]] * inv[q]
                if r < ratio:
                    ratio = r
                    if ratio == 0.0:
                        break
            if ratio * delta[j] < limit:
                keep[i] = False
                break
        for q in range(indptr[i], indptr[i + 1]):
            dense[indices[q]] = 0.0
    return keep


def grown(arr: np.ndarray, size: int, used: int) -> np.ndarray:
    """A new array of ``size`` rows of ``arr``'s dtype and row shape holding ``arr[:used]``
    (the rest unset)."""
    out = np.empty((size, *arr.shape[1:]), dtype=arr.dtype)
    out[:used] = arr[:used]
    return out


class PointSet:
    """The upper bound's belief→value points, stored as growing CSR rows.

    Each point keeps ``delta_i = v_i − c.b_i`` (only points below the corner interpolation
    matter). A point is keyed by its belief-tree node (``of_node[node]``, ``-1`` for none) so
    that a later, lower value replaces it. SARSOP's trial kernels add points in place after
    :meth:`reserve` has made room for them.
    """

    def __init__(self, corner: np.ndarray) -> None:
        self.corner = np.asarray(corner, dtype=np.float64)
        self.indptr = np.zeros(1, dtype=np.int64)
        self.indices = np.zeros(0, dtype=np.int64)
        self.data = np.zeros(0)
        self.inv = np.zeros(0)
        """``1 / data``, for the kernels."""
        self.delta = np.zeros(0)
        self.of_node = np.full(16, -1, dtype=np.int64)
        """The point of each node, ``-1`` for none (room for at least every node so far)."""
        self.n = 0
        self._cap = 0
        self._nnz = 0

    def reserve(self, points: int, nnz: int, nodes: int) -> None:
        """Make room for ``points`` more points of ``nnz`` more entries in all, and for nodes
        numbered below ``nodes``.

        Each array grows to at least half as large again, by a copy of the part in use (an
        untouched reserve costs no resident memory).
        """
        if self.n + points > self._cap:
            self._cap = max(16, self.n + points, self._cap + self._cap // 2)
            self.indptr = grown(self.indptr, self._cap + 1, self.n + 1)
            self.delta = grown(self.delta, self._cap, self.n)
        need = self._nnz + nnz
        if need > self.indices.shape[0]:
            size = max(need, self.indices.shape[0] + self.indices.shape[0] // 2, 256)
            self.indices = grown(self.indices, size, self._nnz)
            self.data = grown(self.data, size, self._nnz)
            self.inv = grown(self.inv, size, self._nnz)
        if nodes > self.of_node.shape[0]:
            size = max(nodes, self.of_node.shape[0] + self.of_node.shape[0] // 2)
            old = self.of_node
            self.of_node = np.full(size, -1, dtype=np.int64)
            self.of_node[: old.shape[0]] = old

    def set(self, node: int, b_idx: np.ndarray, b_val: np.ndarray, value: float) -> None:
        """Record ``V̄(b) ≤ value`` for the belief of ``node``."""
        delta = value - float(self.corner[b_idx] @ b_val)
        self.reserve(1, b_idx.shape[0], node + 1)
        i = int(self.of_node[node])
        if i >= 0:
            self.delta[i] = min(self.delta[i], delta)
            return
        need = self._nnz + b_idx.shape[0]
        # Largest masses first: the ratio min_s b(s)/b_i(s) of the sawtooth is usually set
        # (or driven below the useful level) at the point's heavy states, so the kernels can
        # stop scanning a point early.
        order = np.argsort(-b_val, kind="stable")
        self.indices[self._nnz : need] = b_idx[order]
        self.data[self._nnz : need] = b_val[order]
        self.inv[self._nnz : need] = 1.0 / b_val[order]
        self._nnz = need
        self.delta[self.n] = delta
        self.of_node[node] = self.n
        self.n += 1
        self.indptr[self.n] = need

    def prune(self, n_states: int) -> int:
        """Drop the points that another point's sawtooth already matches; returns how many.

        Point ``i`` is redundant when ``ratio(b_i, b_j) · delta_j < delta_i`` for some
        ``j``: the interpolation through ``j`` alone is already below ``v_i`` at ``b_i``, and
        the sawtooth is a minimum over points, so removing ``i`` changes the bound nowhere.
        Dominance is transitive, so all redundant points can go at once.
        """
        keep = _undominated_points(
            self.indptr, self.indices, self.data, self.inv, self.delta, self.n, n_states
        )
        dropped = self.n - int(keep.sum())
        if dropped == 0:
            return 0
        starts, ends = self.indptr[: self.n], self.indptr[1 : self.n + 1]
        rows = np.flatnonzero(keep)
        lengths = ends[rows] - starts[rows]
        take = np.concatenate([np.arange(starts[i], ends[i]) for i in rows])
        self.indices = self.indices[take].copy()
        self.data = self.data[take].copy()
        self.inv = self.inv[take].copy()
        self._nnz = int(take.shape[0])
        self.delta = self.delta[rows].copy()
        self.indptr = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        self.n = int(rows.shape[0])
        self._cap = self.n
        new_index = np.full(keep.shape[0] + 1, -1, dtype=np.int64)
        new_index[rows] = np.arange(self.n)
        # of_node holds -1 for the nodes without a point: new_index[-1] is -1.
        self.of_node = new_index[self.of_node]
        return dropped

    @property
    def nnz(self) -> int:
        """Stored entries of the point rows."""
        return self._nnz

    def lower_corners(self, corner: np.ndarray) -> None:
        """Replace the corner values by ``corner`` (S,), each no higher than before.

        The stored ``delta_i = v_i − c.b_i`` are recomputed for the new corners; the point
        values ``v_i`` stay.
        """
        rows = np.repeat(np.arange(self.n), np.diff(self.indptr[: self.n + 1]))
        nnz = self._nnz
        change = np.zeros(self.n)
        np.add.at(change, rows, (self.corner - corner)[self.indices[:nnz]] * self.data[:nnz])
        self.delta[: self.n] += change
        self.corner = np.minimum(self.corner, corner)

    def value(self, states: np.ndarray, weights: np.ndarray, scratch: Scratch) -> np.ndarray:
        """The sawtooth bound at each column of ``weights`` (see :func:`sawtooth`)."""
        return _sawtooth_kernel(
            states,
            weights,
            self.corner,
            self.indptr,
            self.indices,
            self.data,
            self.delta,
            self.n,
            scratch.table,
            scratch.ratios,
        )


def sawtooth(
    beliefs: np.ndarray, corner: np.ndarray, points: np.ndarray, values: np.ndarray
) -> np.ndarray:
    """The sawtooth upper bound at each row of ``beliefs`` (m, S), numba kernel.

    ``corner`` (S,) are the corner values, ``points`` (N, S) the point beliefs and ``values``
    (N,) their upper values. Beliefs may be unnormalised (the bound is homogeneous).
    """
    beliefs = np.atleast_2d(np.asarray(beliefs, dtype=np.float64))
    n_s = beliefs.shape[1]
    ps = PointSet(corner)
    for i, (p, v) in enumerate(zip(np.atleast_2d(points), values, strict=True)):
        idx, val = sparse_belief(p)
        ps.set(i, idx, val, float(v))
    rows, cols = np.nonzero(beliefs.T)
    weights = np.zeros((rows.shape[0], beliefs.shape[0]))
    weights[np.arange(rows.shape[0]), cols] = beliefs[cols, rows]
    table = np.zeros((n_s, beliefs.shape[0]))
    ratios = np.zeros(beliefs.shape[0])
    return _sawtooth_kernel(
        rows.astype(np.int64),
        weights,
        ps.corner,
        ps.indptr,
        ps.indices,
        ps.data,
        ps.delta,
        ps.n,
        table,
        ratios,
    )


class AlphaSet:
    """A growing set of alpha vectors stored transposed, ``vt[s, k]`` (S, capacity).

    Transposed storage makes the gather of the rows of a belief's successor states contiguous.
    """

    def __init__(self, vectors: np.ndarray, actions: np.ndarray) -> None:
        vectors = np.atleast_2d(np.asarray(vectors, dtype=np.float64))
        n_k, n_s = vectors.shape
        cap = max(16, 2 * n_k)
        self.vt = np.zeros((n_s, cap))
        self.vt[:, :n_k] = vectors.T
        self.actions = np.zeros(cap, dtype=np.int64)
        self.actions[:n_k] = actions
        self.k = n_k

    @property
    def active(self) -> np.ndarray:
        """(S, K) view of the vectors in use."""
        return self.vt[:, : self.k]

    def _reshape(self, cap: int) -> None:
        """Give ``vt`` room for ``cap`` vectors, keeping the first ``k``.

        On large models (RockSample_7_8: 12 545 states) ``vt`` is the solve's largest array,
        so it is resized in place (``realloc``, which moves the pages of a large block
        without copying them) and its rows re-spaced by :func:`_respace_rows`, rather than
        copied into a new array next to the old one. When a view of ``vt`` is alive, numpy
        refuses the in-place resize and the array is copied instead; a small array (at
        most 8e6 entries, 64 MB) is always copied.
        """
        n_s, old = self.vt.shape
        if n_s * max(cap, old) <= 8_000_000 or not self._reshape_in_place(cap):
            bigger = np.zeros((n_s, cap))
            keep = min(self.k, cap)
            bigger[:, :keep] = self.vt[:, :keep]
            self.vt = bigger
        self.actions = np.resize(self.actions, cap)

    def reserve(self, more: int) -> None:
        """Make room for ``more`` vectors beyond the ``k`` in use (growing by half at least,
        as :meth:`add` does); SARSOP's kernels then add them in place."""
        if self.k + more > self.vt.shape[1]:
            self._reshape(max(self.k + more, self.k + max(16, self.k // 2)))

    def add(self, vector: np.ndarray, action: int) -> None:
        if self.k == self.vt.shape[1]:
            self._reshape(self.k + max(16, self.k // 2))
        self.vt[:, self.k] = vector
        self.actions[self.k] = action
        self.k += 1

    def value(self, b_idx: np.ndarray, b_val: np.ndarray) -> float:
        return float(np.max(b_val @ self.vt[b_idx, : self.k]))

    def keep(self, which: np.ndarray) -> None:
        """Keep only the vectors ``which`` (sorted indices), in order."""
        which = np.asarray(which, dtype=np.int64)
        # In place, 256 columns at a time: every source column is at or after its target
        # (``which`` is sorted), so later chunks still read untouched columns, and no copy of
        # the whole set is made.
        for start in range(0, which.shape[0], 256):
            part = which[start : start + 256]
            self.vt[:, start : start + part.shape[0]] = self.vt[:, part]
        self.actions[: which.shape[0]] = self.actions[which]
        self.k = int(which.shape[0])

    def prune(
        self, beliefs: list[tuple[np.ndarray, np.ndarray]] | sp.csr_array, *, chunk: int = 1024
    ) -> None:
        """Drop the vectors that are not maximal at any of ``beliefs`` (sparse pairs or the
        rows of an (N, S) CSR matrix).

        This is the point-wise pruning of point-based methods: the bound at every listed
        belief is unchanged.
        """
        mat = belief_matrix(beliefs, self.vt.shape[0]) if isinstance(beliefs, list) else beliefs
        best: set[int] = set()
        # scipy multiplies by a contiguous array only: a small set is copied once; a large
        # one (above 8e6 entries, 64 MB) is taken 256 vectors at a time, so that no copy as
        # large as the set is ever made.
        if self.vt.shape[0] * self.k <= 8_000_000:
            dense = np.ascontiguousarray(self.active)
            for start in range(0, mat.shape[0], chunk):
                best.update(np.argmax(mat[start : start + chunk] @ dense, axis=1).tolist())
        else:
            best.update(_argmax_by_blocks(mat, self.vt, self.k).tolist())
        self.keep(np.array(sorted(best), dtype=np.int64))

    def _reshape_in_place(self, cap: int) -> bool:
        """:meth:`_reshape` without a copy; False (nothing changed) where numpy refuses."""
        n_s, old = self.vt.shape
        if cap > old:
            try:
                self.vt.resize((n_s * cap,), refcheck=True)
            except ValueError:
                return False
            _respace_rows(self.vt, n_s, old, cap, self.k)
            self.vt.shape = (n_s, cap)
            return True
        flat = self.vt.reshape(-1)
        _respace_rows(flat, n_s, old, cap, self.k)
        del flat
        try:
            self.vt.resize((n_s * cap,), refcheck=True)
            self.vt.shape = (n_s, cap)
        except ValueError:
            # Re-spaced but not shrunk: the first n_s * cap entries hold the rows.
            self.vt = self.vt.reshape(-1)[: n_s * cap].reshape(n_s, cap)
        return True

    def policy_arrays(self, *, release: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(K, S) vectors (read-only, so that :class:`AlphaVectorPolicy` keeps them without
        a copy) and (K,) actions.

        With ``release``, a large set (above 8e6 entries) hands over its own storage, trimmed
        to ``K`` vectors in place: the vectors are then the transpose of ``vt``, (K, S) in
        Fortran order, and the set is left empty, so no second copy of it is made.
        """
        actions = self.actions[: self.k].copy()
        if release and self.vt.shape[0] * self.k > 8_000_000:
            self._reshape(self.k)
            vectors = self.vt[:, : self.k].T
            self.vt = np.zeros((self.vt.shape[0], 0))
            self.actions = self.actions[:0].copy()
            self.k = 0
        else:
            vectors = np.ascontiguousarray(self.active.T)
        vectors.flags.writeable = False
        return vectors, actions


def _argmax_by_blocks(mat: sp.csr_array, vt: np.ndarray, k: int, block: int = 256) -> np.ndarray:
    """``argmax(mat @ vt[:, :k], axis=1)`` (the lowest index among ties), computed over
    blocks of ``block`` vectors so that only one block is copied at a time."""
    best_val = np.full(mat.shape[0], -np.inf)
    best_idx = np.zeros(mat.shape[0], dtype=np.int64)
    for start in range(0, k, block):
        scores = mat @ np.ascontiguousarray(vt[:, start : min(start + block, k)])
        arg = np.argmax(scores, axis=1)
        val = scores[np.arange(scores.shape[0]), arg]
        better = val > best_val
        best_val[better] = val[better]
        best_idx[better] = arg[better] + start
    return best_idx


@kernel
def _respace_rows(flat: np.ndarray, n_rows: int, old: int, new: int, k: int) -> None:
    """Move the first ``k`` entries of each row of a C-ordered (n_rows, old) array, stored
    flat in ``flat``, to where they lie with rows of ``new`` entries (in place).

    Growing, rows move up and are copied from the last one backwards; shrinking, they move
    down and are copied from the first one forwards, so that no entry is overwritten
    before it is moved (:func:`twolayer.pomdp.reference.respace_rows` is the reference).
    """
    if new > old:
        for r in range(n_rows - 1, 0, -1):
            for j in range(k - 1, -1, -1):
                flat[r * new + j] = flat[r * old + j]
    elif new < old:
        for r in range(1, n_rows):
            for j in range(k):
                flat[r * new + j] = flat[r * old + j]


def child_belief(
    ch: Children, action: int, observation: int, n_z: int
) -> tuple[np.ndarray, np.ndarray]:
    """The normalised successor ``b_ao`` as a sparse pair."""
    col = ch.weights[:, action * n_z + observation]
    keep = col > 0.0
    val = col[keep]
    return ch.states[keep], val / val.sum()


def backup_lower(
    pm: PointModel, alphas: AlphaSet, b_idx: np.ndarray, b_val: np.ndarray, scratch: Scratch
) -> tuple[float, np.ndarray, int]:
    """The point-based backup at one belief: ``(value at b, vector (S,), action)``."""
    ch = expand(pm, b_idx, b_val, scratch)
    vals, best = lower_children(alphas.active, ch)
    n_z = pm.n_observations
    q = ch.rewards + pm.discount * vals.reshape(pm.n_actions, n_z).sum(axis=1)
    a = int(np.argmax(q))
    vec = backed_vector(pm, a, best[a * n_z : (a + 1) * n_z], alphas.active)
    return float(q[a]), vec, a


def belief_matrix(beliefs: list[tuple[np.ndarray, np.ndarray]], n_states: int) -> sp.csr_array:
    """The sparse beliefs as the rows of an (N, S) CSR matrix."""
    import scipy.sparse as sp

    rows = np.repeat(np.arange(len(beliefs)), [idx.shape[0] for idx, _ in beliefs])
    cols = np.concatenate([idx for idx, _ in beliefs])
    vals = np.concatenate([val for _, val in beliefs])
    return sp.csr_array((vals, (rows, cols)), shape=(len(beliefs), n_states))


def l1_distances(matrix: sp.csr_array, b_idx: np.ndarray, b_val: np.ndarray) -> np.ndarray:
    """``|b_i − b|_1`` for every row ``b_i`` of ``matrix`` (N,), for normalised beliefs.

    Uses ``|x − y|_1 = 2 − 2 Σ_s min(x(s), y(s))``.
    """
    sub = matrix[:, b_idx].toarray()
    overlap = np.minimum(sub, b_val[None, :]).sum(axis=1)
    return np.maximum(2.0 - 2.0 * overlap, 0.0)


def sample_successor(
    pm: PointModel,
    b_idx: np.ndarray,
    b_val: np.ndarray,
    action: int,
    rng: np.random.Generator,
    scratch: Scratch,
) -> tuple[np.ndarray, np.ndarray]:
    """``b_ao`` for ``o ~ P(o | b, a)``: one step of a simulated belief trajectory."""
    ch = expand(pm, b_idx, b_val, scratch)
    probs = ch.probs[action]
    o = int(rng.choice(probs.shape[0], p=probs / probs.sum()))
    return child_belief(ch, action, o, pm.n_observations)
