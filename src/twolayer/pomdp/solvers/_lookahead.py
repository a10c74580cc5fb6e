"""SARSOP's look-ahead: both bounds at a belief and at all its successors, in one numba pass.

:class:`Lookahead` holds the prepared model, the lower bound (an
:class:`~._pointbased.AlphaSet`), the fast informed bound and the sawtooth
:class:`~._pointbased.PointSet`; one call gives, for every child ``τ(b, a, o)``, the maximal
vector and the sawtooth value capped by the informed bound, and the backed-up ``Q`` bounds of
``b``. Its plain-NumPy equivalent is :func:`~._pointbased.expand` +
:func:`~._pointbased.lower_children` + :func:`~._pointbased.sawtooth` (see
:mod:`twolayer.pomdp.reference`). The kernels take the arrays one by one and their scratch
space as two flat arrays (:class:`Work`): numba counts a reference to every array of a
record handed from function to function, and on small models those counts cost as much as
the arithmetic.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from twolayer.pomdp.solvers._compiled import kernel
from twolayer.pomdp.solvers._pointbased import (
    AlphaSet,
    KernelModel,
    PointModel,
    PointSet,
    Scratch,
    _predict_stacked,
)

__all__ = ["Lookahead", "Work", "make_work", "results"]


class Work(NamedTuple):
    """Scratch arrays of one solve (:func:`make_work`), reused by every look-ahead.

    Two flat arrays, laid out by :func:`_layout`: the look-ahead's results first (read them
    with :func:`results`), then its work space. The accumulator and the marks of the sparse
    row product are left zeroed, and the state positions at ``-1``, between calls. The
    (A·Z+1)·S tables are capped in size; a look-ahead that needs more allocates its own.
    (One flat array of each type, indexed by offsets, rather than a record of many arrays:
    numba counts references to every array a kernel holds, and on small models those
    atomic counts cost as much as the look-ahead's arithmetic.)
    """

    ints: np.ndarray
    """int64: best vectors of the children (A·Z+1), then work space."""
    floats: np.ndarray
    """float64: lower and upper bounds of the children (A·Z+1 each), ``P(o|b,a)`` (A·Z+1),
    rewards (A), lower and upper ``Q`` (A each), then work space."""


_TABLE_CAP = 1 << 20
"""Largest (A·Z+1)·S for which the successor tables are kept in :class:`Work` (8 MB)."""


class _Layout(NamedTuple):
    """Offsets into :class:`Work` (see :func:`_layout`)."""

    meta: int
    """ints: the last look-ahead's children (columns) ``n_c``, states ``n_u``, and 1 if its
    tables are in :class:`Work` (else 0)."""
    col_of: int
    """ints: the column of each child ``a·Z + o`` (``-1``: zero probability; b: last)."""
    used: int
    """ints: the child of each column."""
    alive: int
    """ints: the columns a sawtooth point can still lower."""
    cols: int
    """ints: columns ``a·S + s'`` of the sparse row product."""
    states: int
    """ints: the distinct successor states (rows of the tables)."""
    pos: int
    """ints: each state's row, ``-1`` when absent (left at ``-1``)."""
    mark: int
    """ints: marks of the sparse row product (left at 0)."""
    nz_ptr: int
    """ints: row pointers of the positive entries of each table row."""
    nz: int
    """ints: their columns, to the end of the array."""
    mass: int
    """floats: each column's total mass ``P(o | b, a)`` (1 for b)."""
    up_c: int
    """floats: each column's corner interpolation ``c . τ``."""
    dip: int
    """floats: each column's sawtooth dip below it (the informed cap, then the points)."""
    ratio: int
    """floats: a point's running ratio ``min_s τ(s) / b_i(s)`` per column."""
    floor: int
    """floats: the ratio a point must stay above to lower a column's dip."""
    dip0: int
    """floats: each column's dip from the informed cap alone."""
    fib: int
    """floats: the informed bound of each column and action (columns × A)."""
    acc: int
    """floats: accumulator of the sparse row product (left at 0)."""
    vals: int
    """floats: values of the sparse row product."""
    tables: int
    """floats: the successor table (columns × states), then its transpose ``w``, to the
    end of the array."""


def _layout_of(n_a: int, n_s: int, n_z: int) -> _Layout:
    """The offsets of :class:`Work` for a model of these sizes: the results first (see
    :func:`results`), then the work space (:data:`_layout` in the kernels)."""
    m = n_a * n_z + 1
    cols = 4 * m + 4
    mark = cols + n_a * n_s + 2 * n_s
    nz_ptr = mark + n_a * n_s
    mass = 3 * m + 3 * n_a
    fib = mass + 6 * m
    acc = fib + m * n_a
    return _Layout(
        meta=m,
        col_of=m + 4,
        used=2 * m + 4,
        alive=3 * m + 4,
        cols=cols,
        states=cols + n_a * n_s,
        pos=cols + n_a * n_s + n_s,
        mark=mark,
        nz_ptr=nz_ptr,
        nz=nz_ptr + n_s + 1,
        mass=mass,
        up_c=mass + m,
        dip=mass + 2 * m,
        ratio=mass + 3 * m,
        floor=mass + 4 * m,
        dip0=mass + 5 * m,
        fib=fib,
        acc=acc,
        vals=acc + n_a * n_s,
        tables=acc + 2 * n_a * n_s,
    )


_layout = kernel(_layout_of)
""":func:`_layout_of` for the kernels."""


def make_work(pm: PointModel) -> Work:
    """The scratch arrays of :class:`Work` for ``pm``."""
    n_a, n_s, n_z = pm.n_actions, pm.n_states, pm.n_observations
    cap = min((n_a * n_z + 1) * n_s, _TABLE_CAP)
    lay = _layout_of(n_a, n_s, n_z)
    ints = np.zeros(lay.nz + cap, dtype=np.int64)
    ints[lay.pos : lay.pos + n_s] = -1
    return Work(ints=ints, floats=np.zeros(lay.tables + 2 * cap))


def results(
    work: Work, n_a: int, n_z: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The last look-ahead's ``(lo, up, best, probs, rewards, q_lo, q_up)`` (views into
    ``work``; see :meth:`Lookahead.__call__`)."""
    m = n_a * n_z + 1
    f = work.floats
    return (
        f[:m],
        f[m : 2 * m],
        work.ints[:m],
        f[2 * m : 3 * m - 1],
        f[3 * m : 3 * m + n_a],
        f[3 * m + n_a : 3 * m + 2 * n_a],
        f[3 * m + 2 * n_a : 3 * m + 3 * n_a],
    )


@kernel
def _predict_into(
    b_idx: np.ndarray,
    b_val: np.ndarray,
    indptr: np.ndarray,
    indices: np.ndarray,
    data: np.ndarray,
    ints: np.ndarray,
    floats: np.ndarray,
    n_a: int,
    n_s: int,
    n_z: int,
) -> int:
    """:func:`~._pointbased._predict_stacked` (stacked transitions ``indptr, indices,
    data``) into :class:`Work`: the columns, ascending, at its ``cols`` offset and their
    values at ``vals``; returns how many."""
    lay = _layout(n_a, n_s, n_z)
    o_cols, o_mark, o_acc, o_vals = lay.cols, lay.mark, lay.acc, lay.vals
    n_out = 0
    for k in range(b_idx.shape[0]):
        s = b_idx[k]
        p = b_val[k]
        for j in range(indptr[s], indptr[s + 1]):
            c = indices[j]
            if ints[o_mark + c] == 0:
                ints[o_mark + c] = 1
                ints[o_cols + n_out] = c
                n_out += 1
            floats[o_acc + c] += p * data[j]
    ints[o_cols : o_cols + n_out].sort()
    for k in range(n_out):
        c = ints[o_cols + k]
        floats[o_vals + k] = floats[o_acc + c]
        floats[o_acc + c] = 0.0
        ints[o_mark + c] = 0
    return n_out


_BLAS_MIN = 4096
"""Fewest multiply-adds (children × states × vectors) for which the lower bound of dense
children is one BLAS product."""


@kernel
def _saw_points(
    order: np.ndarray,
    first: int,
    last: int,
    listed: bool,
    p_indptr: np.ndarray,
    p_indices: np.ndarray,
    p_inv: np.ndarray,
    p_delta: np.ndarray,
    iw: np.ndarray,
    fw: np.ndarray,
    tab: np.ndarray,
    o_w: int,
    nz: np.ndarray,
    o_nz: int,
    n_c: int,
    lay: _Layout,
) -> None:
    """Lower each column's dip (in ``fw``) to the sawtooth of points ``first..last-1``
    (``listed``: of points ``order[first:last]``), where it is lower.

    Point ``i``'s candidate at column ``c`` is ``ratio · delta_i`` with ``ratio = min_s
    w[s, c] / b_i(s)`` over the point's states (``w`` at ``tab[o_w:]``, (states × columns),
    rows by the ``pos`` of each state; ``nz[o_nz:]`` its positive columns by row). The scan
    starts at the point's heaviest state and follows only the columns where the candidate
    can still go below the dip (``ratio ≤ mass``, and ``ratio · delta < dip`` needs
    ``ratio > dip / delta``).
    """
    o_pos, o_nzp, o_alive = lay.pos, lay.nz_ptr, lay.alive
    o_dip, o_mass, o_floor, o_ratio = lay.dip, lay.mass, lay.floor, lay.ratio
    for q_i in range(first, last):
        i = order[q_i] if listed else q_i
        d = p_delta[i]
        q0 = p_indptr[i]
        if d >= 0.0 or q0 == p_indptr[i + 1]:
            continue
        u = iw[o_pos + p_indices[q0]]
        if u < 0:
            continue
        inv = p_inv[q0]
        n_alive = 0
        for k in range(iw[o_nzp + u], iw[o_nzp + u + 1]):
            c = nz[o_nz + k]
            r = tab[o_w + u * n_c + c] * inv
            dip = fw[o_dip + c]
            if r * d < dip and fw[o_mass + c] * d < dip:
                iw[o_alive + n_alive] = c
                n_alive += 1
                fw[o_floor + c] = dip / d
                fw[o_ratio + c] = r
        for q in range(q0 + 1, p_indptr[i + 1]):
            if n_alive == 0:
                break
            u = iw[o_pos + p_indices[q]]
            if u < 0:
                n_alive = 0
                break
            inv = p_inv[q]
            kept = 0
            for t in range(n_alive):
                c = iw[o_alive + t]
                r = tab[o_w + u * n_c + c] * inv
                if r < fw[o_ratio + c]:
                    fw[o_ratio + c] = r
                if fw[o_ratio + c] > fw[o_floor + c]:
                    iw[o_alive + kept] = c
                    kept += 1
            n_alive = kept
        for t in range(n_alive):
            c = iw[o_alive + t]
            fw[o_dip + c] = min(fw[o_dip + c], fw[o_ratio + c] * d)


@kernel
def _nonzero_lists(
    iw: np.ndarray,
    tab: np.ndarray,
    o_w: int,
    nz: np.ndarray,
    o_nz: int,
    n_u: int,
    n_c: int,
    lay: _Layout,
) -> None:
    """The columns of the positive entries of each row ``u`` of ``w`` (at ``tab[o_w:]``,
    (n_u × n_c)), ascending: ``nz[o_nz + k]`` for ``k`` in ``nz_ptr[u] : nz_ptr[u + 1]``."""
    iw[lay.nz_ptr] = 0
    n_nz = 0
    for u in range(n_u):
        for c in range(n_c):
            if tab[o_w + u * n_c + c] > 0.0:
                nz[o_nz + n_nz] = c
                n_nz += 1
        iw[lay.nz_ptr + u + 1] = n_nz


@kernel
def _finish(iw: np.ndarray, fw: np.ndarray, n_a: int, n_z: int, n_c: int, discount: float) -> None:
    """The upper bounds ``c . τ + dip`` of the children from their dips, then both ``Q``
    bounds, into the results part of :class:`Work`."""
    m = n_a * n_z + 1
    lay = _layout(n_a, 0, n_z)
    o_up, o_rew = m, 3 * m
    o_qlo, o_qup = o_rew + n_a, o_rew + 2 * n_a
    for c in range(n_c):
        fw[o_up + iw[lay.used + c]] = fw[lay.up_c + c] + fw[lay.dip + c]
    for a in range(n_a):
        q_lo = fw[o_rew + a]
        q_up = fw[o_rew + a]
        for o in range(n_z):
            q_lo += discount * fw[a * n_z + o]
            q_up += discount * fw[o_up + a * n_z + o]
        fw[o_qlo + a] = q_lo
        fw[o_qup + a] = q_up


@kernel
def _lookahead_kernel(
    b_idx: np.ndarray,
    b_val: np.ndarray,
    t_indptr: np.ndarray,
    t_indices: np.ndarray,
    t_data: np.ndarray,
    o_indptr: np.ndarray,
    o_indices: np.ndarray,
    o_data: np.ndarray,
    rew: np.ndarray,
    vt: np.ndarray,
    n_vec: int,
    fib_t: np.ndarray,
    corner: np.ndarray,
    p_indptr: np.ndarray,
    p_indices: np.ndarray,
    p_inv: np.ndarray,
    p_delta: np.ndarray,
    n_points: int,
    iw: np.ndarray,
    fw: np.ndarray,
    n_z: int,
    discount: float,
) -> None:
    """Both bounds at ``b`` and its children, into the :class:`Work` arrays ``iw``/``fw``
    (read with :func:`results`; see :meth:`Lookahead.__call__`), with the first ``n_vec``
    vectors and ``n_points`` points.

    Besides the results, ``iw``/``fw`` keep the successor table, its columns and states and
    each column's corner value, mass and dips (:class:`_Layout`), from which SARSOP's trials
    bring a look-ahead up to date after the bounds grew (``_trials._refresh``).
    """
    n_a, n_s = rew.shape
    m = n_a * n_z + 1
    lay = _layout(n_a, n_s, n_z)
    o_cols, o_states, o_pos, o_vals = lay.cols, lay.states, lay.pos, lay.vals
    o_colof, o_used = lay.col_of, lay.used
    o_upc, o_dip, o_mass, o_fib = lay.up_c, lay.dip, lay.mass, lay.fib
    # Results (see results()): lo, up, probs, rewards, q_lo, q_up; best in the ints.
    o_probs, o_rew = 2 * m, 3 * m
    n_e = _predict_into(b_idx, b_val, t_indptr, t_indices, t_data, iw, fw, n_a, n_s, n_z)
    # Distinct states of the successors and of b itself; pos[s] is a state's row in w.
    # (The columns a·S + s' are ascending, so their action is followed rather than divided
    # out: a 64-bit division costs tens of cycles.)
    n_u = 0
    a = 0
    for e in range(n_e):
        col = iw[o_cols + e]
        while col >= (a + 1) * n_s:
            a += 1
        s = col - a * n_s
        if iw[o_pos + s] < 0:
            iw[o_pos + s] = n_u
            iw[o_states + n_u] = s
            n_u += 1
    for e in range(b_idx.shape[0]):
        s = b_idx[e]
        if iw[o_pos + s] < 0:
            iw[o_pos + s] = n_u
            iw[o_states + n_u] = s
            n_u += 1
    for j in range(3 * m + 3 * n_a):
        fw[j] = 0.0
    for j in range(m):
        iw[j] = 0
    a = 0
    for e in range(n_e):
        col = iw[o_cols + e]
        while col >= (a + 1) * n_s:
            a += 1
        for q in range(o_indptr[col], o_indptr[col + 1]):
            fw[o_probs + a * n_z + o_indices[q]] += fw[o_vals + e] * o_data[q]
    # Only children with positive probability (and b itself, last) get a column.
    n_c = 0
    for j in range(m - 1):
        if fw[o_probs + j] > 0.0:
            iw[o_colof + j] = n_c
            iw[o_used + n_c] = j
            n_c += 1
        else:
            iw[o_colof + j] = -1
    iw[o_colof + m - 1] = n_c
    iw[o_used + n_c] = m - 1
    n_c += 1
    # The successor table wt (n_c × n_u) and its transpose w (n_u × n_c), row-major.
    size = n_c * n_u
    in_work = 2 * size <= fw.shape[0] - lay.tables and size <= iw.shape[0] - lay.nz
    if in_work:
        tab, o_wt = fw, lay.tables
        nz, o_nz = iw, lay.nz
    else:
        tab, o_wt = np.empty(2 * size), 0
        nz, o_nz = np.empty(size, dtype=np.int64), 0
    iw[lay.meta] = n_c
    iw[lay.meta + 1] = n_u
    iw[lay.meta + 2] = 1 if in_work else 0
    o_w = o_wt + size
    for j in range(o_wt, o_wt + size):
        tab[j] = 0.0
    a = 0
    for e in range(n_e):
        col = iw[o_cols + e]
        while col >= (a + 1) * n_s:
            a += 1
        u = iw[o_pos + col - a * n_s]
        for q in range(o_indptr[col], o_indptr[col + 1]):
            c = iw[o_colof + a * n_z + o_indices[q]]
            if c >= 0:
                tab[o_wt + c * n_u + u] = fw[o_vals + e] * o_data[q]
    for e in range(b_idx.shape[0]):
        tab[o_wt + (n_c - 1) * n_u + iw[o_pos + b_idx[e]]] = b_val[e]
    for e in range(b_idx.shape[0]):
        for a in range(n_a):
            fw[o_rew + a] += rew[a, b_idx[e]] * b_val[e]
    # Lower bound: max_k alpha_k . child. A child of action a has mass at a's successors
    # alone, so when the children are sparse each is summed over its own support; when they
    # are dense (hallway-like beliefs) and large, one BLAS product over the gathered rows.
    n_f = fib_t.shape[1]
    for j in range(o_fib, o_fib + n_c * n_f):
        fw[j] = 0.0
    for c in range(n_c):
        fw[o_upc + c] = 0.0
    n_nonzero = 0
    for c in range(n_c):
        for u in range(n_u):
            x = tab[o_wt + c * n_u + u]
            if x != 0.0:
                n_nonzero += 1
                s = iw[o_states + u]
                for k in range(n_f):
                    fw[o_fib + c * n_f + k] += x * fib_t[s, k]
                fw[o_upc + c] += x * corner[s]
    if n_vec > 0 and 3 * n_nonzero > size and size * n_vec >= _BLAS_MIN:
        gathered = np.empty((n_u, n_vec))
        for u in range(n_u):
            s = iw[o_states + u]
            for k in range(n_vec):
                gathered[u, k] = vt[s, k]
        table = np.dot(tab[o_wt : o_wt + size].reshape((n_c, n_u)), gathered)
        for c in range(n_c):
            kb = 0
            vb = table[c, 0]
            for k in range(1, n_vec):
                if table[c, k] > vb:
                    vb = table[c, k]
                    kb = k
            iw[iw[o_used + c]] = kb
            fw[iw[o_used + c]] = vb
    elif n_vec > 0:
        scores = np.empty(n_vec)
        for c in range(n_c):
            for k in range(n_vec):
                scores[k] = 0.0
            for u in range(n_u):
                x = tab[o_wt + c * n_u + u]
                if x != 0.0:
                    s = iw[o_states + u]
                    for k in range(n_vec):
                        scores[k] += x * vt[s, k]
            kb = 0
            vb = scores[0]
            for k in range(1, n_vec):
                if scores[k] > vb:
                    vb = scores[k]
                    kb = k
            iw[iw[o_used + c]] = kb
            fw[iw[o_used + c]] = vb
    # Upper bound: the sawtooth over the points, capped by the informed bound: the dip
    # below the corner interpolation starts at the cap, then each point lowers it
    # (_saw_point).
    for u in range(n_u):
        for c in range(n_c):
            tab[o_w + u * n_c + c] = tab[o_wt + c * n_u + u]
    for c in range(n_c):
        fb = fw[o_fib + c * n_f]
        for k in range(1, n_f):
            fb = max(fb, fw[o_fib + c * n_f + k])
        fw[o_dip + c] = min(0.0, fb - fw[o_upc + c])
        fw[lay.dip0 + c] = fw[o_dip + c]
        fw[o_mass + c] = fw[o_probs + iw[o_used + c]] if c < n_c - 1 else 1.0
    _nonzero_lists(iw, tab, o_w, nz, o_nz, n_u, n_c, lay)
    _saw_points(
        iw,
        0,
        n_points,
        False,
        p_indptr,
        p_indices,
        p_inv,
        p_delta,
        iw,
        fw,
        tab,
        o_w,
        nz,
        o_nz,
        n_c,
        lay,
    )
    for u in range(n_u):
        iw[o_pos + iw[o_states + u]] = -1
    _finish(iw, fw, n_a, n_z, n_c, discount)


@kernel
def _lookahead_copy(
    b_idx: np.ndarray,
    b_val: np.ndarray,
    model: KernelModel,
    vt: np.ndarray,
    n_vec: int,
    fib_t: np.ndarray,
    points: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    n_points: int,
    iw: np.ndarray,
    fw: np.ndarray,
    discount: float,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_lookahead_kernel` with the sawtooth's ``points`` ``(corner, indptr, indices,
    inv, delta)``, then copies of the results part of ``iw``/``fw``."""
    corner, p_indptr, p_indices, p_inv, p_delta = points
    n_a, _, n_z = model.obs.shape
    _lookahead_kernel(
        b_idx,
        b_val,
        model.t_indptr,
        model.t_indices,
        model.t_data,
        model.o_indptr,
        model.o_indices,
        model.o_data,
        model.rew,
        vt,
        n_vec,
        fib_t,
        corner,
        p_indptr,
        p_indices,
        p_inv,
        p_delta,
        n_points,
        iw,
        fw,
        n_z,
        discount,
    )
    m = n_a * n_z + 1
    return iw[:m].copy(), fw[: 3 * m + 3 * n_a].copy()


@kernel
def _corner_round(
    states: np.ndarray,
    t_indptr: np.ndarray,
    t_indices: np.ndarray,
    t_data: np.ndarray,
    o_indptr: np.ndarray,
    o_indices: np.ndarray,
    o_data: np.ndarray,
    rew: np.ndarray,
    vt: np.ndarray,
    fib_t: np.ndarray,
    corner: np.ndarray,
    p_indptr: np.ndarray,
    p_indices: np.ndarray,
    p_inv: np.ndarray,
    p_delta: np.ndarray,
    n_points: int,
    c_indptr: np.ndarray,
    c_rows: np.ndarray,
    c_data: np.ndarray,
    iw: np.ndarray,
    fw: np.ndarray,
    n_z: int,
    discount: float,
) -> int:
    """Upper backups at the corners ``e_s`` of ``states``, in order, in place (Gauss-Seidel).

    Each lowered corner ``c_s`` at once raises ``delta_i = v_i − c.b_i`` by
    ``(c_s_old − c_s_new) b_i(s)`` for every point with mass at ``s`` (the CSC arrays
    ``c_*`` of the point matrix), so every point keeps its value and the next corner's backup
    already sees the lower corner. Returns the number of corners lowered. The lower bound is
    not needed here (no vectors are read). The arrays come one by one, as to
    :func:`_lookahead_kernel`, so that the call from Python is quick.
    """
    n_a = rew.shape[0]
    o_qup = 3 * (n_a * n_z + 1) + 2 * n_a
    one_idx = np.zeros(1, dtype=np.int64)
    one_val = np.ones(1)
    lowered = 0
    for s in states:
        one_idx[0] = s
        _lookahead_kernel(
            one_idx,
            one_val,
            t_indptr,
            t_indices,
            t_data,
            o_indptr,
            o_indices,
            o_data,
            rew,
            vt,
            0,
            fib_t,
            corner,
            p_indptr,
            p_indices,
            p_inv,
            p_delta,
            n_points,
            iw,
            fw,
            n_z,
            discount,
        )
        new = fw[o_qup]
        for a in range(1, n_a):
            new = max(new, fw[o_qup + a])
        if new < corner[s] - 1e-12 * (1.0 + abs(corner[s])):
            diff = corner[s] - new
            corner[s] = new
            for k in range(c_indptr[s], c_indptr[s + 1]):
                p_delta[c_rows[k]] += diff * c_data[k]
            lowered += 1
    return lowered


@kernel
def _points_by_state(
    indptr: np.ndarray, indices: np.ndarray, data: np.ndarray, n: int, n_s: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The first ``n`` point rows ``(indptr, indices, data)`` by state: CSC arrays
    ``(c_indptr (S+1,), c_rows, c_data)``, the rows ascending in each column."""
    nnz = indptr[n]
    c_indptr = np.zeros(n_s + 1, dtype=np.int64)
    for q in range(nnz):
        c_indptr[indices[q] + 1] += 1
    for s in range(n_s):
        c_indptr[s + 1] += c_indptr[s]
    fill = c_indptr[:-1].copy()
    c_rows = np.empty(nnz, dtype=np.int64)
    c_data = np.empty(nnz)
    for i in range(n):
        for q in range(indptr[i], indptr[i + 1]):
            k = fill[indices[q]]
            c_rows[k] = i
            c_data[k] = data[q]
            fill[indices[q]] = k + 1
    return c_indptr, c_rows, c_data


class Lookahead:
    """Both bounds at a belief and at all its successors, in one numba pass.

    Holds the prepared model, the lower bound (:class:`AlphaSet`), the informed bound
    ``fib`` (A, S) and the sawtooth :class:`PointSet` whose corners are ``max_a fib``. The
    plain-NumPy equivalent is :func:`expand` + :func:`lower_children` + :func:`sawtooth`.
    """

    def __init__(self, pm: PointModel, alphas: AlphaSet, fib: np.ndarray) -> None:
        self.pm = pm
        self.model = pm.kernel
        self.alphas = alphas
        self.fib_t = np.ascontiguousarray(np.asarray(fib, dtype=np.float64).T)
        self.points = PointSet(self.fib_t.max(axis=1))
        self.work = make_work(pm)
        self.scratch = Scratch(pm)
        """Work arrays of :meth:`child` and :meth:`sample_child`."""

    def __call__(
        self, b_idx: np.ndarray, b_val: np.ndarray, *, lower_only: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(lo, up, best, probs, rewards, q_lo, q_up)`` at ``b``.

        ``lo``/``up`` (A·Z + 1,) are the bounds at each unnormalised child ``τ(b, a, o)``
        (column ``a·Z + o``) and, last, at ``b``; ``best`` (A·Z + 1,) the maximal vectors;
        ``probs`` (A·Z,) ``P(o | b, a)``; ``rewards`` (A,) ``R[a] . b``; ``q_lo``/``q_up``
        (A,) the backed-up ``Q`` bounds ``R[a] . b + γ Σ_o bound(τ(b, a, o))``.

        With ``lower_only`` the sawtooth is skipped: ``up`` and ``q_up`` are then only the
        informed bound (still valid upper bounds, but looser), at a fraction of the cost.
        """
        pm = self.pm
        n_points = 0 if lower_only else self.points.n
        ps = self.points
        ints, floats = _lookahead_copy(
            b_idx,
            b_val,
            self.model,
            self.alphas.vt,
            self.alphas.k,
            self.fib_t,
            (ps.corner, ps.indptr, ps.indices, ps.inv, ps.delta),
            n_points,
            self.work.ints,
            self.work.floats,
            pm.discount,
        )
        return results(Work(ints, floats), pm.n_actions, pm.n_observations)

    def child(
        self, b_idx: np.ndarray, b_val: np.ndarray, action: int, observation: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """The normalised successor ``b_ao`` as a sparse pair."""
        pm = self.pm
        cols, vals = _predict_stacked(
            b_idx, b_val, pm.t_indptr, pm.t_indices, pm.t_data, self.scratch.acc, self.scratch.mark
        )
        lo, hi = action * pm.n_states, (action + 1) * pm.n_states
        keep = (cols >= lo) & (cols < hi)
        states = cols[keep] - lo
        mass = vals[keep] * pm.O[action, states, observation]
        pos = mass > 0.0
        return states[pos], mass[pos] / mass[pos].sum()

    def sample_child(
        self, b_idx: np.ndarray, b_val: np.ndarray, action: int, rng: np.random.Generator
    ) -> tuple[int, np.ndarray, np.ndarray]:
        """``(o, b_ao)`` for ``o ~ P(o | b, a)``, the successor as a normalised sparse pair."""
        pm = self.pm
        cols, vals = _predict_stacked(
            b_idx, b_val, pm.t_indptr, pm.t_indices, pm.t_data, self.scratch.acc, self.scratch.mark
        )
        lo, hi = action * pm.n_states, (action + 1) * pm.n_states
        keep = (cols >= lo) & (cols < hi)
        states = cols[keep] - lo
        pred = vals[keep]
        probs = pred @ pm.O[action, states, :]
        # rng.choice(Z, p=probs / probs.sum()) without its checks: the same draw.
        cdf = (probs / probs.sum()).cumsum()
        cdf /= cdf[-1]
        o = int(cdf.searchsorted(rng.random(), side="right"))
        mass = pred * pm.O[action, states, o]
        pos = mass > 0.0
        return o, states[pos], mass[pos] / mass[pos].sum()

    def corner_round(self, states: np.ndarray, deadline: float, *, chunk: int = 256) -> int:
        """Upper backups at the corner beliefs ``e_s`` (Gauss-Seidel, see
        :func:`_corner_round`), in chunks until ``deadline``; returns how many corners dropped.

        ``V̄(e_s) ← max_a R[a, s] + γ Σ_o V̄(τ(e_s, a, o))`` is a valid upper bound whenever
        ``V̄`` is, and a lower corner tightens the sawtooth everywhere.
        """
        pm, ps = self.pm, self.points
        c_indptr, c_rows, c_data = _points_by_state(
            ps.indptr, ps.indices, ps.data, ps.n, pm.n_states
        )
        lowered = 0
        for start in range(0, states.shape[0], chunk):
            if time.perf_counter() > deadline:
                break
            lowered += _corner_round(
                np.asarray(states[start : start + chunk], dtype=np.int64),
                pm.t_indptr,
                pm.t_indices,
                pm.t_data,
                pm.o_indptr,
                pm.o_indices,
                pm.o_data,
                pm.R,
                self.alphas.vt,
                self.fib_t,
                ps.corner,
                ps.indptr,
                ps.indices,
                ps.inv,
                ps.delta,
                ps.n,
                c_indptr,
                c_rows,
                c_data,
                self.work.ints,
                self.work.floats,
                pm.n_observations,
                pm.discount,
            )
        return lowered
