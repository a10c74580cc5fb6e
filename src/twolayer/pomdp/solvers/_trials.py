"""SARSOP's trials and lower-bound sweeps, each one numba call over the search's arrays.

A small solve makes thousands of look-aheads (tiger.95: about 5000) of a few microseconds
each; made one by one from Python, each costs as much again in dispatch and in the Python
around it. Here a whole trial (the descent from ``b0`` and the backups of its path, see
:mod:`.sarsop`) and a whole sweep are each one kernel call, over the search's state kept in
arrays:

* the belief tree (:class:`Tree`): the node beliefs as growing CSR rows; an open-addressing
  table from a belief's key (its states and its values rounded to 11 digits) to its node, so
  that equal beliefs reached along different paths share one node; and one from an edge
  ``node · A·Z + a·Z + o`` to the child node;
* the lower bound (:class:`~._pointbased.AlphaSet`) and the sawtooth points
  (:class:`~._pointbased.PointSet`), grown in place;
* the beliefs of the sweeps' simulations (:class:`Visited`), kept for pruning.

The kernels never allocate storage that outlives them: :class:`SearchState` reserves room
for the most that one call can add before making it, and reads the new sizes back after.
Python calls two entries, :func:`_trial_entry` and :func:`_sweep_entry`, with the search's
arrays one by one; they make of them the structure the kernels pass around
(:class:`~._search.Search`, numba's only), so that the same entries can also be compiled
ahead of time (:mod:`._compiled`).
:func:`twolayer.pomdp.reference.sarsop_trial` and
:func:`~twolayer.pomdp.reference.sarsop_sweep` are the same trial and sweep written with the
NumPy building blocks (:class:`~._lookahead.Lookahead`, :func:`~._pointbased.backed_vector`,
:meth:`~._pointbased.PointSet.set`), and :meth:`~._pointbased.AlphaSet.prune` is the
reference of :func:`_maximal_vectors`.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from twolayer.pomdp.solvers._compiled import kernel, numba_only
from twolayer.pomdp.solvers._lookahead import (
    Lookahead,
    _finish,
    _layout,
    _lookahead_kernel,
    _nonzero_lists,
    _predict_into,
    _saw_points,
)
from twolayer.pomdp.solvers._pointbased import AlphaSet, PointModel, grown

if TYPE_CHECKING:
    from twolayer.pomdp.solvers._search import Search

__all__ = ["NO_LIMIT", "SearchState", "Tree", "Visited"]

NO_LIMIT = 1 << 62
"""A look-ahead limit that is never reached."""

# Entries of the ``sizes`` array the kernels read and update.
_NODES = 0
_NODE_NNZ = 1
_EDGES = 2
_VECTORS = 3
_POINTS = 4
_POINT_NNZ = 5
_VISITED = 6
_VISITED_NNZ = 7
_BACKUPS = 8
_LOOKS = 9
_SLOTS = 10
_SLOT_INTS = 11
_SLOT_FLOATS = 12
_LOG = 13
_REFRESHES = 14
_N_SIZES = 15

_SLOT_INTS_CAP = 1 << 20
"""Most ints of a trial's look-ahead snapshots (8 MB)."""
_SLOT_FLOATS_CAP = 1 << 21
"""Most floats of a trial's look-ahead snapshots (16 MB)."""

_ROUND = 1e11
"""Belief values are compared rounded to 11 digits: ``rint(x · 1e11)``, as ``np.round``."""

_new_search: Any = numba_only("twolayer.pomdp.solvers._search", "new_search")
"""The constructor of the kernels' :class:`~._search.Search` (numba only)."""


# ---- small helpers ------------------------------------------------------------------------
@kernel
def _block_sum(x: np.ndarray, lo: int, n: int) -> float:
    """NumPy's sum of at most 128 contiguous floats: in order below 8, else in 8 lanes."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += x[i]
        return res
    r0, r1, r2, r3 = x[lo], x[lo + 1], x[lo + 2], x[lo + 3]
    r4, r5, r6, r7 = x[lo + 4], x[lo + 5], x[lo + 6], x[lo + 7]
    i = 8
    end = n - n % 8
    while i < end:
        j = lo + i
        r0 += x[j]
        r1 += x[j + 1]
        r2 += x[j + 2]
        r3 += x[j + 3]
        r4 += x[j + 4]
        r5 += x[j + 5]
        r6 += x[j + 6]
        r7 += x[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += x[lo + i]
        i += 1
    return res


@kernel
def _pairwise_sum(x: np.ndarray, lo: int, n: int) -> float:
    """``x[lo : lo + n].sum()`` summed as NumPy sums a contiguous float array: halves (cut at
    a multiple of 8) summed apart down to blocks of at most 128 (:func:`_block_sum`), so
    that normalised beliefs equal NumPy's to the bit. The halving is run on an explicit
    stack (numba cannot cache a recursive function)."""
    if n <= 128:
        return _block_sum(x, lo, n)
    f_lo = np.empty(64, dtype=np.int64)
    f_n = np.empty(64, dtype=np.int64)
    f_state = np.zeros(64, dtype=np.int64)
    f_left = np.empty(64)
    top = 0
    f_lo[0], f_n[0] = lo, n
    ret = 0.0
    while True:
        m = f_n[top]
        if m <= 128:
            ret = _block_sum(x, f_lo[top], m)
            top -= 1
        else:
            half = m // 2
            half -= half % 8
            if f_state[top] == 0:
                f_state[top] = 1
                top += 1
                f_lo[top], f_n[top], f_state[top] = f_lo[top - 1], half, 0
            elif f_state[top] == 1:
                f_left[top] = ret
                f_state[top] = 2
                top += 1
                f_lo[top], f_n[top], f_state[top] = f_lo[top - 1] + half, m - half, 0
            else:
                ret = f_left[top] + ret
                top -= 1
        if top < 0:
            return ret


@kernel
def _belief_key(idx: np.ndarray, val: np.ndarray) -> int:
    """A non-negative hash of a sparse belief's states and rounded values (FNV-1a)."""
    h = np.uint64(14695981039346656037)
    prime = np.uint64(1099511628211)
    for e in range(idx.shape[0]):
        h = (h ^ np.uint64(idx[e])) * prime
        h = (h ^ np.uint64(np.int64(np.rint(val[e] * _ROUND)))) * prime
    return int(np.int64(h >> np.uint64(1)))


@kernel
def _mix(x: int) -> int:
    """A non-negative hash of an edge number (splitmix64's finaliser)."""
    z = np.uint64(x)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return int(np.int64(z >> np.uint64(1)))


@kernel
def _node_slot(
    slots: np.ndarray,
    keys: np.ndarray,
    ptr: np.ndarray,
    t_idx: np.ndarray,
    t_val: np.ndarray,
    idx: np.ndarray,
    val: np.ndarray,
    key: int,
) -> int:
    """The slot of the node whose belief has the states ``idx`` and the values ``val``
    rounded (:data:`_ROUND`), or the empty slot where it would go, in the table ``slots``
    of nodes by key over the tree's beliefs ``ptr``/``t_idx``/``t_val``."""
    mask = slots.shape[0] - 1
    i = key & mask
    while True:
        m = slots[i]
        if m < 0:
            return i
        if keys[m] == key and ptr[m + 1] - ptr[m] == idx.shape[0]:
            lo = ptr[m]
            same = True
            for e in range(idx.shape[0]):
                if t_idx[lo + e] != idx[e] or np.rint(t_val[lo + e] * _ROUND) != np.rint(
                    val[e] * _ROUND
                ):
                    same = False
                    break
            if same:
                return i
        i = (i + 1) & mask


@kernel
def _edge_slot(edge_key: np.ndarray, edge: int) -> int:
    """The slot of ``edge`` in the edge table, or the empty slot where it would go."""
    mask = edge_key.shape[0] - 1
    i = _mix(edge) & mask
    while edge_key[i] >= 0 and edge_key[i] != edge:
        i = (i + 1) & mask
    return i


@kernel
def _rehash_nodes(key: np.ndarray, n: int, slots: np.ndarray) -> None:
    """Fill the empty table ``slots`` with the nodes ``0..n-1`` (keys all distinct beliefs)."""
    mask = slots.shape[0] - 1
    for node in range(n):
        i = key[node] & mask
        while slots[i] >= 0:
            i = (i + 1) & mask
        slots[i] = node


@kernel
def _rehash_edges(
    old_key: np.ndarray, old_child: np.ndarray, new_key: np.ndarray, new_child: np.ndarray
) -> None:
    """Move every edge of the old table into the empty new one."""
    mask = new_key.shape[0] - 1
    for j in range(old_key.shape[0]):
        e = old_key[j]
        if e >= 0:
            i = _mix(e) & mask
            while new_key[i] >= 0:
                i = (i + 1) & mask
            new_key[i] = e
            new_child[i] = old_child[j]


@kernel
def _action_segments(indptr: np.ndarray, indices: np.ndarray, n_s: int, n_a: int) -> np.ndarray:
    """(S, A+1): where each action's entries start in each row of the stacked transitions."""
    seg = np.empty((n_s, n_a + 1), dtype=np.int64)
    for s in range(n_s):
        j = indptr[s]
        for a in range(n_a):
            while j < indptr[s + 1] and indices[j] < a * n_s:
                j += 1
            seg[s, a] = j
        seg[s, n_a] = indptr[s + 1]
    return seg


# ---- the search's operations --------------------------------------------------------------
@kernel
def _offsets(st: Search) -> tuple[int, int, int, int, int, int, int]:
    """``(m, lo, up, probs, rewards, q_lo, q_up)``: the number of columns A·Z+1 and where
    each of the look-ahead's results starts in ``st.fw`` (see
    :func:`~._lookahead.results`)."""
    n_a, _, n_z = st.obs.shape
    m = n_a * n_z + 1
    return m, 0, m, 2 * m, 3 * m, 3 * m + n_a, 3 * m + 2 * n_a


@kernel
def _look(
    st: Search, b_idx: np.ndarray, b_val: np.ndarray, lower_only: bool, discount: float
) -> None:
    """:func:`_lookahead_kernel` on the current bounds (results in ``st.iw``/``st.fw``, see
    :func:`~._lookahead.results`); counts a look-ahead."""
    sizes = st.sizes
    n_points = 0 if lower_only else sizes[_POINTS]
    sizes[_LOOKS] += 1
    _lookahead_kernel(
        b_idx,
        b_val,
        st.t_indptr,
        st.t_indices,
        st.t_data,
        st.o_indptr,
        st.o_indices,
        st.o_data,
        st.rew,
        st.vt,
        sizes[_VECTORS],
        st.fib_t,
        st.corner,
        st.p_indptr,
        st.p_indices,
        st.p_inv,
        st.p_delta,
        n_points,
        st.iw,
        st.fw,
        st.obs.shape[2],
        discount,
    )


@kernel
def _set_point(st: Search, node: int, b_idx: np.ndarray, b_val: np.ndarray, value: float) -> None:
    """:meth:`PointSet.set`: record ``V̄(b) ≤ value`` for ``node`` (room reserved), and log
    the point as changed."""
    sizes, corner, delta, log = st.sizes, st.corner, st.p_delta, st.log
    cb = 0.0
    for e in range(b_idx.shape[0]):
        cb += corner[b_idx[e]] * b_val[e]
    d = value - cb
    i = st.p_of_node[node]
    if sizes[_LOG] < log.shape[0]:
        log[sizes[_LOG]] = i if i >= 0 else sizes[_POINTS]
    sizes[_LOG] += 1
    if i >= 0:
        delta[i] = min(delta[i], d)
        return
    indices, data, inv = st.p_indices, st.p_data, st.p_inv
    n, start = sizes[_POINTS], sizes[_POINT_NNZ]
    order = np.argsort(-b_val, kind="mergesort")
    for e in range(b_idx.shape[0]):
        indices[start + e] = b_idx[order[e]]
        data[start + e] = b_val[order[e]]
        inv[start + e] = 1.0 / b_val[order[e]]
    end = start + b_idx.shape[0]
    delta[n] = d
    st.p_of_node[node] = n
    st.p_indptr[n + 1] = end
    sizes[_POINTS] = n + 1
    sizes[_POINT_NNZ] = end


@kernel
def _add_vector(st: Search, a: int, discount: float) -> None:
    """Append ``R[a] + γ Σ_o T[a] (O[a][:, o] ∘ α_{best[a·Z + o]})`` (as
    :func:`~._pointbased.backed_vector`), ``best`` the last look-ahead's maximal vectors, to
    the lower bound (room reserved)."""
    vt, seg, chosen = st.vt, st.t_seg, st.iw
    obs, rew = st.obs, st.rew
    t_data, t_indices = st.t_data, st.t_indices
    n_s, n_z = obs.shape[1], obs.shape[2]
    first = a * n_z
    k = st.sizes[_VECTORS]
    w = np.empty(n_s)
    for s in range(n_s):
        acc = 0.0
        for o in range(n_z):
            x = obs[a, s, o]
            if x != 0.0:
                acc += x * vt[s, chosen[first + o]]
        w[s] = acc
    base = a * n_s
    for s in range(n_s):
        acc = 0.0
        for j in range(seg[s, a], seg[s, a + 1]):
            acc += t_data[j] * w[t_indices[j] - base]
        vt[s, k] = rew[a, s] + discount * acc
    st.actions[k] = a
    st.sizes[_VECTORS] = k + 1


@kernel
def _slot_offsets(
    st: Search, slot: int
) -> tuple[int, int, int, int, int, int, int, int, int, int, int]:
    """``(n_c, n_u, states, used, best, w, lo, up_c, dip, dip0, mass)``: the sizes of a
    snapshot and where its parts start (ints: states, used, best; floats: the rest, then
    the probabilities ``P(o|b,a)`` (A·Z, and one unused) and rewards (A) after ``mass``)."""
    n_a, _, n_z = st.obs.shape
    m = n_a * n_z + 1
    meta = st.slot_meta
    i0, f0, n_c, n_u = meta[slot, 0], meta[slot, 1], meta[slot, 2], meta[slot, 3]
    o_lo = f0 + n_u * n_c
    o_upc = o_lo + m
    return (
        n_c,
        n_u,
        i0,
        i0 + n_u,
        i0 + n_u + n_c,
        f0,
        o_lo,
        o_upc,
        o_upc + n_c,
        o_upc + 2 * n_c,
        o_upc + 3 * n_c,
    )


@kernel
def _save_slot(st: Search, node: int) -> None:
    """Keep the last look-ahead (at ``node``) as the node's snapshot for this trial, when
    its tables are in the work space and the snapshot store has room."""
    iw, fw, sizes, meta = st.iw, st.fw, st.sizes, st.slot_meta
    n_a, n_s, n_z = st.obs.shape
    m = n_a * n_z + 1
    lay = _layout(n_a, n_s, n_z)
    n_c, n_u = iw[lay.meta], iw[lay.meta + 1]
    slot = sizes[_SLOTS]
    i0, f0 = sizes[_SLOT_INTS], sizes[_SLOT_FLOATS]
    need_i = n_u + n_c + m
    need_f = n_u * n_c + 2 * m + 4 * n_c + n_a
    if (
        iw[lay.meta + 2] == 0
        or slot == meta.shape[0]
        or i0 + need_i > st.slot_ints.shape[0]
        or f0 + need_f > st.slot_floats.shape[0]
    ):
        return
    meta[slot, 0], meta[slot, 1], meta[slot, 2], meta[slot, 3] = i0, f0, n_c, n_u
    meta[slot, 4], meta[slot, 5], meta[slot, 6] = sizes[_VECTORS], sizes[_LOG], node
    _, _, o_states, o_used, o_best, o_w, o_lo, o_upc, o_dip, o_dip0, o_mass = _slot_offsets(
        st, slot
    )
    si, sf = st.slot_ints, st.slot_floats
    for u in range(n_u):
        si[o_states + u] = iw[lay.states + u]
    for c in range(n_c):
        si[o_used + c] = iw[lay.used + c]
        sf[o_upc + c] = fw[lay.up_c + c]
        sf[o_dip + c] = fw[lay.dip + c]
        sf[o_dip0 + c] = fw[lay.dip0 + c]
        sf[o_mass + c] = fw[lay.mass + c]
    for j in range(m):
        si[o_best + j] = iw[j]
        sf[o_lo + j] = fw[j]
    w0 = lay.tables + n_c * n_u
    for j in range(n_u * n_c):
        sf[o_w + j] = fw[w0 + j]
    for j in range(m + n_a):
        sf[o_mass + n_c + j] = fw[2 * m + j]
    st.slot_of[node] = slot
    sizes[_SLOTS] = slot + 1
    sizes[_SLOT_INTS] = i0 + need_i
    sizes[_SLOT_FLOATS] = f0 + need_f


@kernel
def _refresh(st: Search, slot: int, discount: float) -> None:
    """The look-ahead of a snapshot's node on the current bounds, into the work space's
    results, from the snapshot and what was added since: within a trial vectors are only
    appended and points only added or lowered, so each child's lower bound is the max of its
    snapshot value and the new vectors' (the first maximal index, as a full look-ahead
    picks it), and its dip the min of its snapshot dip and the sawtooth of the points logged
    since (or of all points, when the log since is longer than the point set). The result
    is the full look-ahead's, summed in the same order (the full one's BLAS product on
    large dense children aside); the snapshot is brought up to date."""
    iw, fw, sizes, vt = st.iw, st.fw, st.sizes, st.vt
    si, sf, meta = st.slot_ints, st.slot_floats, st.slot_meta
    n_a, n_s, n_z = st.obs.shape
    m = n_a * n_z + 1
    lay = _layout(n_a, n_s, n_z)
    n_c, n_u, o_states, o_used, o_best, o_w, o_lo, o_upc, o_dip, o_dip0, o_mass = _slot_offsets(
        st, slot
    )
    k_seen, l_seen = meta[slot, 4], meta[slot, 5]
    k_now, l_now = sizes[_VECTORS], sizes[_LOG]
    if k_now > k_seen:
        scores = np.empty(k_now - k_seen)
        for c in range(n_c):
            scores[:] = 0.0
            for u in range(n_u):
                x = sf[o_w + u * n_c + c]
                if x != 0.0:
                    s = si[o_states + u]
                    for k in range(k_seen, k_now):
                        scores[k - k_seen] += x * vt[s, k]
            j = si[o_used + c]
            vb = sf[o_lo + j]
            kb = si[o_best + j]
            for k in range(k_seen, k_now):
                if scores[k - k_seen] > vb:
                    vb = scores[k - k_seen]
                    kb = k
            sf[o_lo + j] = vb
            si[o_best + j] = kb
    for j in range(3 * m + 3 * n_a):
        fw[j] = 0.0
    for c in range(n_c):
        iw[lay.used + c] = si[o_used + c]
        fw[lay.up_c + c] = sf[o_upc + c]
        fw[lay.mass + c] = sf[o_mass + c]
    if l_now > l_seen:
        n_points = sizes[_POINTS]
        every = l_now - l_seen >= n_points or l_now > st.log.shape[0]
        for c in range(n_c):
            fw[lay.dip + c] = sf[o_dip0 + c] if every else sf[o_dip + c]
        for u in range(n_u):
            iw[lay.pos + si[o_states + u]] = u
        _nonzero_lists(iw, sf, o_w, iw, lay.nz, n_u, n_c, lay)
        first, last = (0, n_points) if every else (l_seen, l_now)
        _saw_points(
            st.log,
            first,
            last,
            not every,
            st.p_indptr,
            st.p_indices,
            st.p_inv,
            st.p_delta,
            iw,
            fw,
            sf,
            o_w,
            iw,
            lay.nz,
            n_c,
            lay,
        )
        for u in range(n_u):
            iw[lay.pos + si[o_states + u]] = -1
        for c in range(n_c):
            sf[o_dip + c] = fw[lay.dip + c]
    else:
        for c in range(n_c):
            fw[lay.dip + c] = sf[o_dip + c]
    for j in range(m):
        fw[j] = sf[o_lo + j]
        iw[j] = si[o_best + j]
    for j in range(m + n_a):
        fw[2 * m + j] = sf[o_mass + n_c + j]
    _finish(iw, fw, n_a, n_z, n_c, discount)
    meta[slot, 4] = k_now
    meta[slot, 5] = l_now
    sizes[_REFRESHES] += 1


@kernel
def _evaluate(st: Search, node: int, discount: float, use_slots: bool) -> tuple[float, float]:
    """One look-ahead at ``node``; lowers its upper point when the backup is tighter.

    With ``use_slots`` (within a trial) a node already looked at in this trial is brought up
    to date from its snapshot (:func:`_refresh`) instead of looked at afresh, and a fresh
    look-ahead is kept as the node's snapshot. Returns the bounds ``(v_lo, v_up)`` at the
    node (``v_up`` after the upper backup); the look-ahead's results stay in the work space.
    """
    lo, hi = st.b_ptr[node], st.b_ptr[node + 1]
    b_idx, b_val = st.b_idx[lo:hi], st.b_val[lo:hi]
    slot = st.slot_of[node] if use_slots else -1
    if slot >= 0:
        _refresh(st, slot, discount)
    else:
        _look(st, b_idx, b_val, False, discount)
        if use_slots:
            _save_slot(st, node)
    f = st.fw
    m, _, o_up, _, _, _, o_qup = _offsets(st)
    n_a = st.obs.shape[0]
    v_up = f[o_up + m - 1]
    backed = f[o_qup]
    for a in range(1, n_a):
        backed = max(backed, f[o_qup + a])
    if backed < v_up - 1e-12 * (1.0 + abs(v_up)):
        _set_point(st, node, b_idx, b_val, backed)
        v_up = backed
    return f[m - 1], v_up


@kernel
def _best_lower(st: Search) -> int:
    """The action of the largest lower ``Q`` of the last look-ahead (the first among ties)."""
    f = st.fw
    o_qlo = _offsets(st)[5]
    best = 0
    for a in range(1, st.obs.shape[0]):
        if f[o_qlo + a] > f[o_qlo + best]:
            best = a
    return best


@kernel
def _backup(st: Search, node: int, discount: float, use_slots: bool) -> tuple[float, float]:
    """Back up both bounds at ``node`` (:func:`_evaluate`); returns its (lower, upper) bounds
    afterwards."""
    v_lo, v_up = _evaluate(st, node, discount, use_slots)
    st.sizes[_BACKUPS] += 1
    a = _best_lower(st)
    q = st.fw[_offsets(st)[5] + a]
    if q > v_lo + 1e-10 * (1.0 + abs(v_lo)):
        _add_vector(st, a, discount)
        v_lo = q
    return v_lo, v_up


@kernel
def _backup_lower(st: Search, b_idx: np.ndarray, b_val: np.ndarray, discount: float) -> None:
    """A lower-bound backup at a belief (no sawtooth: about a third of the cost)."""
    _look(st, b_idx, b_val, True, discount)
    st.sizes[_BACKUPS] += 1
    a = _best_lower(st)
    f = st.fw
    m, _, _, _, _, o_qlo, _ = _offsets(st)
    v_lo = f[m - 1]
    if f[o_qlo + a] > v_lo + 1e-10 * (1.0 + abs(v_lo)):
        _add_vector(st, a, discount)


@kernel
def _successor_into(
    st: Search,
    b_idx: np.ndarray,
    b_val: np.ndarray,
    a: int,
    o: int,
    u: float,
    into_tree: bool,
    start: int,
) -> tuple[int, int]:
    """The normalised successor ``b_ao`` written from ``start`` on into the tree's belief
    storage (``into_tree``) or the simulated beliefs'; returns ``(o, n)``.

    With ``o < 0`` the observation is drawn from ``P(o | b, a)`` by the uniform ``u``, as
    :meth:`Lookahead.sample_child` draws it; else ``o`` is given (:meth:`Lookahead.child`).
    """
    iw, fw, obs = st.iw, st.fw, st.obs
    out_idx = st.b_idx if into_tree else st.v_idx
    out_val = st.b_val if into_tree else st.v_val
    n_a, n_s, n_z = obs.shape
    lay = _layout(n_a, n_s, n_z)
    o_cols, o_vals = lay.cols, lay.vals
    n_e = _predict_into(b_idx, b_val, st.t_indptr, st.t_indices, st.t_data, iw, fw, n_a, n_s, n_z)
    lo, hi = a * n_s, (a + 1) * n_s
    e0 = 0
    while e0 < n_e and iw[o_cols + e0] < lo:
        e0 += 1
    e1 = e0
    while e1 < n_e and iw[o_cols + e1] < hi:
        e1 += 1
    if o < 0:
        probs = np.zeros(n_z)
        for e in range(e0, e1):
            p = fw[o_vals + e]
            s = iw[o_cols + e] - lo
            for z in range(n_z):
                probs[z] += p * obs[a, s, z]
        total = _pairwise_sum(probs, 0, n_z)
        cdf = np.empty(n_z)
        run = 0.0
        for z in range(n_z):
            run += probs[z] / total
            cdf[z] = run
        last = cdf[n_z - 1]
        o = 0
        for z in range(n_z):
            if cdf[z] / last <= u:
                o = z + 1
    n = 0
    for e in range(e0, e1):
        s = iw[o_cols + e] - lo
        mass = fw[o_vals + e] * obs[a, s, o]
        if mass > 0.0:
            out_idx[start + n] = s
            out_val[start + n] = mass
            n += 1
    total = _pairwise_sum(out_val, start, n)
    for e in range(start, start + n):
        out_val[e] = out_val[e] / total
    return o, n


@kernel
def _child(st: Search, node: int, a: int, o: int) -> int:
    """The node of ``τ(b_node, a, o)``, made (or found among the equal beliefs) on first use."""
    sizes, edge_key, b_idx, b_val, b_ptr = st.sizes, st.edge_key, st.b_idx, st.b_val, st.b_ptr
    n_z = st.obs.shape[2]
    n_j = st.obs.shape[0] * n_z
    edge = node * n_j + a * n_z + o
    e_slot = _edge_slot(edge_key, edge)
    if edge_key[e_slot] >= 0:
        return st.edge_child[e_slot]
    lo, hi = b_ptr[node], b_ptr[node + 1]
    start = sizes[_NODE_NNZ]
    _, n = _successor_into(st, b_idx[lo:hi], b_val[lo:hi], a, o, 0.0, True, start)
    c_idx = b_idx[start : start + n]
    c_val = b_val[start : start + n]
    key = _belief_key(c_idx, c_val)
    slot = _node_slot(st.slots, st.b_key, b_ptr, b_idx, b_val, c_idx, c_val, key)
    found = st.slots[slot]
    if found < 0:
        found = sizes[_NODES]
        end = start + n
        b_ptr[found + 1] = end
        st.b_key[found] = key
        st.slots[slot] = found
        sizes[_NODES] = found + 1
        sizes[_NODE_NNZ] = end
    edge_key[e_slot] = edge
    st.edge_child[e_slot] = found
    sizes[_EDGES] += 1
    return found


@kernel
def _choose(st: Search, level: float, goal: float, discount: float) -> tuple[int, int, float]:
    """The trial's next step from the last look-ahead: action, observation and the child's
    upper target.

    Action: argmax of the upper ``Q``. Observation: the largest weighted excess gap
    ``(V̄ − V)(τ) − P(o) ε γ^-(t+1)``. Target: what the child's upper bound must reach for the
    parent's upper ``Q`` to reach ``goal``.
    """
    f = st.fw
    _, o_lo, o_up, o_probs, o_rew, _, o_qup = _offsets(st)
    n_a, _, n_z = st.obs.shape
    a = 0
    for b in range(1, n_a):
        if f[o_qup + b] > f[o_qup + a]:
            a = b
    o_best = -1
    e_best = -np.inf
    total = 0.0
    for o in range(n_z):
        j = a * n_z + o
        total += f[o_up + j]
        p = f[o_probs + j]
        if p > 0.0:
            excess = f[o_up + j] - f[o_lo + j] - p * level / discount
            if excess > e_best:
                e_best = excess
                o_best = o
    j = a * n_z + o_best
    up_j = f[o_up + j]
    target = (goal - f[o_rew + a] - discount * (total - up_j)) / (discount * f[o_probs + j])
    return a, o_best, target


# ---- the kernels ----------------------------------------------------------------------------
@kernel
def _trial_kernel(
    st: Search,
    path: np.ndarray,
    target: float,
    depth_cap: int,
    epsilon: float,
    discount: float,
    limit: int,
) -> tuple[int, float, float]:
    """One trial from the root: the descent, then the backups of its path from the leaf up.

    At depth ``t`` the node is looked at (and its upper point lowered if the backup is
    tighter; a node met before in the trial is brought up to date from its snapshot); the
    descent stops where the node's upper bound meets ``max(target, V(b) + ε γ^-t)`` or
    after ``limit`` look-aheads less the backups still due, else it follows
    :func:`_choose`. Writes the path (root first) into ``path`` (room for ``depth_cap + 1``
    nodes) and returns ``(length, lower, upper)`` at the root after its backup.
    """
    sizes = st.sizes
    sizes[_SLOTS] = sizes[_SLOT_INTS] = sizes[_SLOT_FLOATS] = sizes[_LOG] = 0
    start = sizes[_LOOKS] + sizes[_REFRESHES]
    node = 0
    path[0] = 0
    n_path = 1
    f = st.fw
    o_qlo = _offsets(st)[5]
    for t in range(depth_cap):
        v_lo, v_up = _evaluate(st, node, discount, True)
        level = epsilon * discount ** float(-t)
        q_best = f[o_qlo + _best_lower(st)]
        goal = max(target, max(v_lo, q_best) + level)
        if v_up <= goal or sizes[_LOOKS] + sizes[_REFRESHES] - start + n_path >= limit:
            break
        a, o, target = _choose(st, level, goal, discount)
        node = _child(st, node, a, o)
        path[n_path] = node
        n_path += 1
    v_lo = v_up = 0.0
    for i in range(n_path - 1, -1, -1):
        v_lo, v_up = _backup(st, path[i], discount, True)
    for slot in range(sizes[_SLOTS]):
        st.slot_of[st.slot_meta[slot, 6]] = -1
    return n_path, v_lo, v_up


@kernel
def _rollout(
    st: Search,
    depth: int,
    rng: np.random.Generator,
    discount: float,
    limit: int,
    start: int,
    scores: np.ndarray,
) -> int:
    """Simulate the lower bound's policy from ``b0``, then back it up from the last belief.

    At each step the action of the maximal vector is taken and the observation drawn from
    ``P(o | b, a)``; the simulation stops at ``depth`` steps, at a belief its own successor
    (within 1e-12), or once ``limit`` look-aheads have been made since ``start``. The visited
    beliefs are appended to the simulated beliefs; returns how many (= the backups).
    """
    sizes, vt = st.sizes, st.vt
    v_ptr, v_idx, v_val = st.v_ptr, st.v_idx, st.v_val
    first = sizes[_VISITED]
    pos = sizes[_VISITED_NNZ]
    n0 = st.b_ptr[1]
    for e in range(n0):
        v_idx[pos + e] = st.b_idx[e]
        v_val[pos + e] = st.b_val[e]
    v_ptr[first + 1] = pos + n0
    count = 1
    for _ in range(depth):
        if sizes[_LOOKS] - start >= limit:
            break
        cur = first + count - 1
        b_idx = v_idx[v_ptr[cur] : v_ptr[cur + 1]]
        b_val = v_val[v_ptr[cur] : v_ptr[cur + 1]]
        n_vec = sizes[_VECTORS]
        for k in range(n_vec):
            scores[k] = 0.0
        for e in range(b_idx.shape[0]):
            x = b_val[e]
            s = b_idx[e]
            for k in range(n_vec):
                scores[k] += x * vt[s, k]
        kb = 0
        for k in range(1, n_vec):
            if scores[k] > scores[kb]:
                kb = k
        a = st.actions[kb]
        nxt = v_ptr[cur + 1]
        _, n = _successor_into(st, b_idx, b_val, a, -1, rng.random(), False, nxt)
        if n == b_idx.shape[0]:
            same = True
            for e in range(n):
                if v_idx[nxt + e] != b_idx[e] or abs(v_val[nxt + e] - b_val[e]) > 1e-12:
                    same = False
                    break
            if same:
                break
        v_ptr[cur + 2] = nxt + n
        count += 1
    for i in range(first + count - 1, first - 1, -1):
        lo, hi = v_ptr[i], v_ptr[i + 1]
        _backup_lower(st, v_idx[lo:hi], v_val[lo:hi], discount)
    sizes[_VISITED] = first + count
    sizes[_VISITED_NNZ] = v_ptr[first + count]
    return count


@kernel
def _sweep_kernel(
    st: Search,
    budget: float,
    share: float,
    depth_cap: int,
    rng: np.random.Generator,
    discount: float,
    limit: int,
) -> int:
    """About ``budget`` lower-bound-only backups; returns how many were made.

    Simulations of the policy (:func:`_rollout`) until ``share · budget`` backups, then
    backups at tree nodes drawn uniformly for the rest; at most ``limit`` look-aheads are
    started after the last simulation began.
    """
    sizes = st.sizes
    start = sizes[_LOOKS]
    scores = np.empty(st.vt.shape[1])
    done = 0
    while done < share * budget and sizes[_LOOKS] - start < limit:
        done += _rollout(st, depth_cap, rng, discount, limit, start, scores)
    rest = int(budget - done)
    if rest > 0 and sizes[_NODES] > 1:
        b_ptr, b_idx, b_val = st.b_ptr, st.b_idx, st.b_val
        for node in rng.integers(0, sizes[_NODES], size=rest):
            if sizes[_LOOKS] - start >= limit:
                break
            lo, hi = b_ptr[node], b_ptr[node + 1]
            _backup_lower(st, b_idx[lo:hi], b_val[lo:hi], discount)
            done += 1
    return done


# ---- the entries called from Python ----------------------------------------------------------
@kernel
def _trial_entry(
    t_indptr: np.ndarray,
    t_indices: np.ndarray,
    t_data: np.ndarray,
    obs: np.ndarray,
    o_indptr: np.ndarray,
    o_indices: np.ndarray,
    o_data: np.ndarray,
    rew: np.ndarray,
    t_seg: np.ndarray,
    fib_t: np.ndarray,
    vt: np.ndarray,
    actions: np.ndarray,
    corner: np.ndarray,
    p_indptr: np.ndarray,
    p_indices: np.ndarray,
    p_data: np.ndarray,
    p_inv: np.ndarray,
    p_delta: np.ndarray,
    p_of_node: np.ndarray,
    b_ptr: np.ndarray,
    b_idx: np.ndarray,
    b_val: np.ndarray,
    b_key: np.ndarray,
    slots: np.ndarray,
    edge_key: np.ndarray,
    edge_child: np.ndarray,
    v_ptr: np.ndarray,
    v_idx: np.ndarray,
    v_val: np.ndarray,
    iw: np.ndarray,
    fw: np.ndarray,
    slot_of: np.ndarray,
    slot_meta: np.ndarray,
    slot_ints: np.ndarray,
    slot_floats: np.ndarray,
    log: np.ndarray,
    sizes: np.ndarray,
    path: np.ndarray,
    target: float,
    depth_cap: int,
    epsilon: float,
    discount: float,
    limit: int,
) -> tuple[int, float, float]:
    """:func:`_trial_kernel` on the :class:`~._search.Search` of the arrays given (in its
    fields' order): the search's arrays reach the kernels one by one, as the module compiled
    ahead of time takes them (it cannot take or make numba's structure)."""
    st = _new_search(
        t_indptr,
        t_indices,
        t_data,
        obs,
        o_indptr,
        o_indices,
        o_data,
        rew,
        t_seg,
        fib_t,
        vt,
        actions,
        corner,
        p_indptr,
        p_indices,
        p_data,
        p_inv,
        p_delta,
        p_of_node,
        b_ptr,
        b_idx,
        b_val,
        b_key,
        slots,
        edge_key,
        edge_child,
        v_ptr,
        v_idx,
        v_val,
        iw,
        fw,
        slot_of,
        slot_meta,
        slot_ints,
        slot_floats,
        log,
        sizes,
    )
    return _trial_kernel(st, path, target, depth_cap, epsilon, discount, limit)


@kernel
def _sweep_entry(
    t_indptr: np.ndarray,
    t_indices: np.ndarray,
    t_data: np.ndarray,
    obs: np.ndarray,
    o_indptr: np.ndarray,
    o_indices: np.ndarray,
    o_data: np.ndarray,
    rew: np.ndarray,
    t_seg: np.ndarray,
    fib_t: np.ndarray,
    vt: np.ndarray,
    actions: np.ndarray,
    corner: np.ndarray,
    p_indptr: np.ndarray,
    p_indices: np.ndarray,
    p_data: np.ndarray,
    p_inv: np.ndarray,
    p_delta: np.ndarray,
    p_of_node: np.ndarray,
    b_ptr: np.ndarray,
    b_idx: np.ndarray,
    b_val: np.ndarray,
    b_key: np.ndarray,
    slots: np.ndarray,
    edge_key: np.ndarray,
    edge_child: np.ndarray,
    v_ptr: np.ndarray,
    v_idx: np.ndarray,
    v_val: np.ndarray,
    iw: np.ndarray,
    fw: np.ndarray,
    slot_of: np.ndarray,
    slot_meta: np.ndarray,
    slot_ints: np.ndarray,
    slot_floats: np.ndarray,
    log: np.ndarray,
    sizes: np.ndarray,
    budget: float,
    share: float,
    depth_cap: int,
    rng: np.random.Generator,
    discount: float,
    limit: int,
) -> int:
    """:func:`_sweep_kernel` on the :class:`~._search.Search` of the arrays given (as
    :func:`_trial_entry`)."""
    st = _new_search(
        t_indptr,
        t_indices,
        t_data,
        obs,
        o_indptr,
        o_indices,
        o_data,
        rew,
        t_seg,
        fib_t,
        vt,
        actions,
        corner,
        p_indptr,
        p_indices,
        p_data,
        p_inv,
        p_delta,
        p_of_node,
        b_ptr,
        b_idx,
        b_val,
        b_key,
        slots,
        edge_key,
        edge_child,
        v_ptr,
        v_idx,
        v_val,
        iw,
        fw,
        slot_of,
        slot_meta,
        slot_ints,
        slot_floats,
        log,
        sizes,
    )
    return _sweep_kernel(st, budget, share, depth_cap, rng, discount, limit)


@kernel
def _maximal_vectors(
    ptr: np.ndarray,
    idx: np.ndarray,
    val: np.ndarray,
    rows: int,
    v_ptr: np.ndarray,
    v_idx: np.ndarray,
    v_val: np.ndarray,
    v_from: int,
    v_to: int,
    vt: np.ndarray,
    k: int,
) -> np.ndarray:
    """(k,) bool: the vectors maximal (lowest index among ties) at some belief among the
    first ``rows`` tree nodes and the simulated beliefs ``v_from..v_to-1``.

    Each value is summed over the belief's entries in order, as scipy's CSR product does, so
    the choice is that of :meth:`AlphaSet.prune`.
    """
    keep = np.zeros(k, dtype=np.bool_)
    scores = np.empty(k)
    for part in range(2):
        p, ix, vl = (ptr, idx, val) if part == 0 else (v_ptr, v_idx, v_val)
        r0, r1 = (0, rows) if part == 0 else (v_from, v_to)
        for r in range(r0, r1):
            scores[:] = 0.0
            for e in range(p[r], p[r + 1]):
                x = vl[e]
                row = vt[ix[e]]
                for j in range(k):
                    scores[j] += x * row[j]
            keep[np.argmax(scores)] = True
    return keep


# ---- the state ------------------------------------------------------------------------------
def _table_size(entries: int) -> int:
    """A power of two at least 4 times ``entries`` (load at most a quarter after growth)."""
    size = 64
    while size < 4 * entries:
        size *= 2
    return size


class Tree:
    """The belief tree: node beliefs, the table of nodes by belief and that of the edges.

    Node 0 is ``b0``. Equal beliefs (same states, values equal rounded to 11 digits) reached
    along different paths share one node, and so one upper-bound point.
    """

    def __init__(self, n_children: int, first: tuple[np.ndarray, np.ndarray]) -> None:
        self.n_children = n_children
        """A·Z: edges of a node."""
        self.ptr = np.zeros(17, dtype=np.int64)
        self.idx = np.zeros(max(64, 4 * first[0].shape[0]), dtype=np.int64)
        self.val = np.zeros(self.idx.shape[0])
        self.key = np.zeros(16, dtype=np.int64)
        self.slots = np.full(64, -1, dtype=np.int64)
        self.edge_key = np.full(64, -1, dtype=np.int64)
        self.edge_child = np.zeros(64, dtype=np.int64)
        self.n = 0
        self.nnz = 0
        self.edges = 0
        self.add(*first)

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, node: int) -> tuple[np.ndarray, np.ndarray]:
        """Node ``node``'s belief ``(states, probabilities)`` (views)."""
        lo, hi = int(self.ptr[node]), int(self.ptr[node + 1])
        return self.idx[lo:hi], self.val[lo:hi]

    def reserve(self, nodes: int, nnz: int, edges: int) -> None:
        """Room for ``nodes`` more nodes of ``nnz`` more entries and ``edges`` more edges."""
        if self.n + nodes > self.key.shape[0]:
            cap = max(self.n + nodes, self.key.shape[0] + self.key.shape[0] // 2)
            self.ptr = grown(self.ptr, cap + 1, self.n + 1)
            self.key = grown(self.key, cap, self.n)
        if self.nnz + nnz > self.idx.shape[0]:
            size = max(self.nnz + nnz, self.idx.shape[0] + self.idx.shape[0] // 2)
            self.idx = grown(self.idx, size, self.nnz)
            self.val = grown(self.val, size, self.nnz)
        if 2 * (self.n + nodes) > self.slots.shape[0]:
            self.slots = np.full(_table_size(self.n + nodes), -1, dtype=np.int64)
            _rehash_nodes(self.key, self.n, self.slots)
        if 2 * (self.edges + edges) > self.edge_key.shape[0]:
            size = _table_size(self.edges + edges)
            new_key = np.full(size, -1, dtype=np.int64)
            new_child = np.zeros(size, dtype=np.int64)
            _rehash_edges(self.edge_key, self.edge_child, new_key, new_child)
            self.edge_key, self.edge_child = new_key, new_child

    def _slot(self, b_idx: np.ndarray, b_val: np.ndarray, key: int) -> int:
        return int(
            _node_slot(self.slots, self.key, self.ptr, self.idx, self.val, b_idx, b_val, key)
        )

    def find(self, b_idx: np.ndarray, b_val: np.ndarray) -> int:
        """The node of the belief ``(b_idx, b_val)``, or -1."""
        key = _belief_key(b_idx, b_val)
        node = self.slots[self._slot(b_idx, b_val, key)]
        return int(node)

    def add(self, b_idx: np.ndarray, b_val: np.ndarray) -> int:
        """The node of the belief ``(b_idx, b_val)``, made if it is new."""
        self.reserve(1, b_idx.shape[0], 0)
        key = _belief_key(b_idx, b_val)
        slot = self._slot(b_idx, b_val, key)
        if self.slots[slot] >= 0:
            return int(self.slots[slot])
        self.idx[self.nnz : self.nnz + b_idx.shape[0]] = b_idx
        self.val[self.nnz : self.nnz + b_idx.shape[0]] = b_val
        self.nnz += b_idx.shape[0]
        self.ptr[self.n + 1] = self.nnz
        self.key[self.n] = key
        self.slots[slot] = self.n
        self.n += 1
        return self.n - 1

    def child(self, node: int, j: int) -> int:
        """The child node of ``node`` by edge ``j = a·Z + o``, or -1 if not made yet."""
        slot = _edge_slot(self.edge_key, node * self.n_children + j)
        return int(self.edge_child[slot]) if self.edge_key[slot] >= 0 else -1

    def set_child(self, node: int, j: int, child: int) -> None:
        """Record ``child`` as the child of ``node`` by edge ``j``."""
        self.reserve(0, 0, 1)
        edge = node * self.n_children + j
        slot = _edge_slot(self.edge_key, edge)
        if self.edge_key[slot] < 0:
            self.edges += 1
        self.edge_key[slot] = edge
        self.edge_child[slot] = child


class Visited:
    """The beliefs of the sweeps' simulations, in order, as growing CSR rows."""

    def __init__(self) -> None:
        self.ptr = np.zeros(65, dtype=np.int64)
        self.idx = np.zeros(256, dtype=np.int64)
        self.val = np.zeros(256)
        self.n = 0
        self.nnz = 0

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = int(self.ptr[i]), int(self.ptr[i + 1])
        return self.idx[lo:hi], self.val[lo:hi]

    def reserve(self, rows: int, nnz: int) -> None:
        """Room for ``rows`` more beliefs of ``nnz`` more entries."""
        if self.n + rows + 1 > self.ptr.shape[0]:
            size = max(self.n + rows + 1, self.ptr.shape[0] + self.ptr.shape[0] // 2)
            self.ptr = grown(self.ptr, size, self.n + 1)
        if self.nnz + nnz > self.idx.shape[0]:
            size = max(self.nnz + nnz, self.idx.shape[0] + self.idx.shape[0] // 2)
            self.idx = grown(self.idx, size, self.nnz)
            self.val = grown(self.val, size, self.nnz)

    def append(self, b_idx: np.ndarray, b_val: np.ndarray) -> None:
        self.reserve(1, b_idx.shape[0])
        self.idx[self.nnz : self.nnz + b_idx.shape[0]] = b_idx
        self.val[self.nnz : self.nnz + b_idx.shape[0]] = b_val
        self.nnz += b_idx.shape[0]
        self.n += 1
        self.ptr[self.n] = self.nnz

    def keep_last(self, rows: int) -> None:
        """Drop all but the last ``rows`` beliefs."""
        if self.n <= rows:
            return
        first = self.n - rows
        lo = int(self.ptr[first])
        self.idx[: self.nnz - lo] = self.idx[lo : self.nnz]
        self.val[: self.nnz - lo] = self.val[lo : self.nnz]
        self.ptr[: rows + 1] = self.ptr[first : self.n + 1] - lo
        self.n = rows
        self.nnz -= lo


class SearchState:
    """The state of one SARSOP solve: model, bounds, belief tree, simulated beliefs, counts.

    :meth:`trial`, :meth:`sweep` and :meth:`prune_lower` are one kernel call each; before each
    call the state makes room for all that it can add.
    """

    def __init__(self, pm: PointModel, fib: np.ndarray, alphas: AlphaSet) -> None:
        self.pm = pm
        self.alphas = alphas
        self.look = Lookahead(pm, alphas, fib)
        """The look-ahead over the same bounds, for the corner rounds and the references."""
        self.points = self.look.points
        self.tree = Tree(pm.n_actions * pm.n_observations, _sparse_start(pm))
        self.visited = Visited()
        self.t_seg = _action_segments(pm.t_indptr, pm.t_indices, pm.n_states, pm.n_actions)
        self.backups = 0
        self.looks = 0
        """Look-aheads made (lower-only ones included)."""
        self.path = np.zeros(1, dtype=np.int64)
        self.refreshes = 0
        """Look-aheads brought up to date from a snapshot (:func:`_refresh`)."""
        self.slot_of = np.full(16, -1, dtype=np.int64)
        self.slot_meta = np.zeros((0, 7), dtype=np.int64)
        self.slot_ints = np.zeros(0, dtype=np.int64)
        self.slot_floats = np.zeros(0)
        self.log = np.zeros(0, dtype=np.int64)
        self.max_visited = 1_000
        """Simulated beliefs kept for pruning."""
        self.prune_speed = 0.0
        """Seconds per (belief entry × vector) of the last pruning of the lower bound."""
        self.points_speed = 0.0
        """Seconds per (point × point entry) of the last pruning of the sawtooth points."""

    @property
    def work_done(self) -> int:
        """Look-aheads made and brought up to date: the unit of the kernels' ``limit``."""
        return self.looks + self.refreshes

    def _reserve(self, nodes: int, points: int, vectors: int, visited: int) -> None:
        """Room for that many more tree nodes, points, vectors and simulated beliefs."""
        n_s = self.pm.n_states
        self.tree.reserve(nodes, nodes * n_s, nodes)
        self.points.reserve(points, points * n_s, self.tree.n + nodes)
        self.alphas.reserve(vectors)
        self.visited.reserve(visited, visited * n_s)
        if self.slot_of.shape[0] < self.tree.n + nodes:
            size = max(self.tree.n + nodes, self.slot_of.shape[0] + self.slot_of.shape[0] // 2)
            self.slot_of = np.full(size, -1, dtype=np.int64)
        if self.log.shape[0] < 2 * points + 2:
            self.log = np.zeros(2 * points + 2, dtype=np.int64)

    def _reserve_slots(self, depth_cap: int) -> None:
        """A snapshot store for a trial of at most ``depth_cap + 1`` nodes (capped in size:
        a look-ahead that finds no room is not kept, and done afresh when needed again)."""
        pm = self.pm
        m = pm.n_actions * pm.n_observations + 1
        if self.slot_meta.shape[0] < depth_cap + 1:
            self.slot_meta = np.zeros((depth_cap + 1, 7), dtype=np.int64)
            per_i = pm.n_states + 2 * m
            per_f = m * pm.n_states + 2 * m + 4 * m + pm.n_actions
            self.slot_ints = np.empty(min((depth_cap + 1) * per_i, _SLOT_INTS_CAP), np.int64)
            self.slot_floats = np.empty(min((depth_cap + 1) * per_f, _SLOT_FLOATS_CAP))

    def _arrays(self) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
        """The search's arrays in the order of :class:`~._search.Search`'s fields, and its
        ``sizes`` array (the last of them)."""
        tree, ps, al, vis, pm = self.tree, self.points, self.alphas, self.visited, self.pm
        sizes = np.array(
            [
                tree.n,
                tree.nnz,
                tree.edges,
                al.k,
                ps.n,
                ps.nnz,
                vis.n,
                vis.nnz,
                self.backups,
                self.looks,
                0,
                0,
                0,
                0,
                self.refreshes,
            ],
            dtype=np.int64,
        )
        return (
            pm.t_indptr,
            pm.t_indices,
            pm.t_data,
            pm.O,
            pm.o_indptr,
            pm.o_indices,
            pm.o_data,
            pm.R,
            self.t_seg,
            self.look.fib_t,
            al.vt,
            al.actions,
            ps.corner,
            ps.indptr,
            ps.indices,
            ps.data,
            ps.inv,
            ps.delta,
            ps.of_node,
            tree.ptr,
            tree.idx,
            tree.val,
            tree.key,
            tree.slots,
            tree.edge_key,
            tree.edge_child,
            vis.ptr,
            vis.idx,
            vis.val,
            self.look.work.ints,
            self.look.work.floats,
            self.slot_of,
            self.slot_meta,
            self.slot_ints,
            self.slot_floats,
            self.log,
            sizes,
        ), sizes

    def _pull(self, sizes: np.ndarray) -> None:
        """Take the sizes a kernel left."""
        self.tree.n, self.tree.nnz, self.tree.edges = (int(x) for x in sizes[:3])
        self.alphas.k = int(sizes[_VECTORS])
        self.points.n = int(sizes[_POINTS])
        self.points._nnz = int(sizes[_POINT_NNZ])
        self.visited.n, self.visited.nnz = int(sizes[_VISITED]), int(sizes[_VISITED_NNZ])
        self.backups, self.looks = int(sizes[_BACKUPS]), int(sizes[_LOOKS])
        self.refreshes = int(sizes[_REFRESHES])

    def backup_root(self, epsilon: float) -> tuple[float, float]:
        """Back up both bounds at the root (a trial that does not descend); returns its
        (lower, upper) bounds afterwards."""
        _, lo, up = self.trial(math.inf, 0, epsilon)
        return lo, up

    def trial(
        self, target: float, depth_cap: int, epsilon: float, limit: int = NO_LIMIT
    ) -> tuple[int, float, float]:
        """One trial (:func:`_trial_kernel`); returns ``(path length, lower, upper)`` at the
        root. The path is ``self.path[:length]``."""
        self._reserve(depth_cap, depth_cap + 1, depth_cap + 1, 0)
        self._reserve_slots(depth_cap)
        if self.path.shape[0] < depth_cap + 1:
            self.path = np.zeros(depth_cap + 1, dtype=np.int64)
        arrays, sizes = self._arrays()
        entry: Any = _trial_entry  # the 37 arrays, then the trial's own arguments
        n, lo, up = entry(*arrays, self.path, target, depth_cap, epsilon, self.pm.discount, limit)
        self._pull(sizes)
        return int(n), float(lo), float(up)

    def sweep(
        self,
        budget: float,
        share: float,
        depth_cap: int,
        rng: np.random.Generator,
        limit: int = NO_LIMIT,
    ) -> int:
        """About ``budget`` lower-bound-only backups (:func:`_sweep_kernel`); returns how
        many were made."""
        most = int(budget) + depth_cap + 2
        self._reserve(0, 0, 2 * most, most)
        arrays, sizes = self._arrays()
        entry: Any = _sweep_entry  # the 37 arrays, then the sweep's own arguments
        done = entry(*arrays, budget, share, depth_cap, rng, self.pm.discount, limit)
        self._pull(sizes)
        return int(done)

    def maximal_vectors(self) -> np.ndarray:
        """The indices of the vectors maximal at some tree node or simulated belief
        (:func:`_maximal_vectors`)."""
        tree, vis = self.tree, self.visited
        keep = _maximal_vectors(
            tree.ptr,
            tree.idx,
            tree.val,
            tree.n,
            vis.ptr,
            vis.idx,
            vis.val,
            0,
            vis.n,
            self.alphas.vt,
            self.alphas.k,
        )
        return np.flatnonzero(keep)

    def prune_lower(self, deadline: float = math.inf) -> None:
        """Keep the vectors maximal at some tree node or recently simulated belief (the last
        :attr:`max_visited`; older ones are dropped).

        The cost grows as (belief entries × vectors); a pruning that the last one's speed
        says would end past ``deadline`` is skipped (fewer vectors never change a bound).
        """
        self.visited.keep_last(self.max_visited)
        work = float(self.tree.nnz + self.visited.nnz) * self.alphas.k
        start = time.perf_counter()
        if start + work * self.prune_speed > deadline:
            return
        self.alphas.keep(self.maximal_vectors())
        self.prune_speed = (time.perf_counter() - start) / max(work, 1.0)

    def prune_points(self, deadline: float = math.inf) -> bool:
        """Drop the sawtooth points another point already matches (:meth:`PointSet.prune`);
        False when skipped.

        The cost grows as (points × point entries): in a 25-s TagAvoid solve the pruning
        begun at 19 s took 3.1 s, the one before it 0.52 s (and 1.5 times the time per unit
        of work). A pruning that twice the last one's speed says would end past ``deadline``
        is skipped; fewer points never change the bound.
        """
        ps = self.points
        work = float(ps.n) * float(ps.nnz)
        start = time.perf_counter()
        if start + 2.0 * work * self.points_speed > deadline:
            return False
        ps.prune(self.pm.n_states)
        self.points_speed = (time.perf_counter() - start) / max(work, 1.0)
        return True


def _sparse_start(pm: PointModel) -> tuple[np.ndarray, np.ndarray]:
    b = np.asarray(pm.start, dtype=np.float64)
    idx = np.flatnonzero(b > 0.0).astype(np.int64)
    return idx, b[idx]
