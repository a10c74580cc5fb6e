"""numba's structure of SARSOP's search (:class:`Search`) and its constructor.

Used only inside the kernels of :mod:`._trials` (whose entries build the structure from the
arrays and pass it on), so it exists only where numba does: :mod:`._compiled` imports this
module when it sets up the JIT, or compiles the kernels ahead of time.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from numba.core import types
from numba.experimental import structref

__all__ = ["Search", "new_search"]


@structref.register
class _SearchType(types.StructRef):
    """numba's type of :class:`Search`."""

    def preprocess_fields(self, fields: Any) -> tuple[tuple[str, Any], ...]:
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class Search(structref.StructRefProxy):
    """Everything a trial or sweep kernel reads and updates, as one record held by reference.

    The kernels pass it from helper to helper. A numba record of arrays (a NamedTuple) is
    handed over by value, and a function that passes one on to a call that can raise counts
    a reference to each of its arrays on the way in and out: about 25 ns per array, so 1 µs
    per call for these 37 arrays, as much as a small model's whole look-ahead. A structure
    held by reference is one pointer and one count. Its fields, in order:

    * the model's arrays (:class:`~._pointbased.KernelModel`, stacked transitions ``t_*``,
      observations ``obs`` and their rows ``o_*``, rewards ``rew``) and ``t_seg`` (S, A+1):
      row ``s`` of the stacked transitions holds action ``a``'s entries at positions
      ``t_seg[s, a] : t_seg[s, a + 1]``;
    * the bounds: the informed bound ``fib_t`` (S, A), the lower bound's vectors ``vt``
      (S, capacity) and their ``actions``, the sawtooth's ``corner`` and points ``p_*``
      (:class:`~._pointbased.PointSet`; ``p_of_node``: each node's point, ``-1``: none);
    * the belief tree (:class:`~._trials.Tree`): beliefs ``b_ptr``/``b_idx``/``b_val``, their keys
      ``b_key`` and the table ``slots`` of nodes by key; the edges ``edge_key`` (``node ·
      A·Z + a·Z + o``, ``-1``: empty) and ``edge_child``;
    * the simulated beliefs ``v_*`` (:class:`~._trials.Visited`);
    * the look-ahead's work space ``iw``/``fw`` (:class:`~._lookahead.Work`);
    * the current trial's look-ahead snapshots: ``slot_of`` (the node's snapshot, ``-1``:
      none), ``slot_meta`` (slots, 7) (offsets into ``slot_ints`` and ``slot_floats``,
      columns ``n_c``, states ``n_u``, the vectors and the log entries it has seen, node),
      ``slot_ints`` (states, columns' children, best vectors), ``slot_floats`` (tables ``w``
      (states × columns), per-child and per-column values), ``log`` (the points set or
      lowered in the trial, in order);
    * ``sizes`` (``_trials._N_SIZES``,) int64: nodes, their entries, edges, vectors, points, their
      entries, simulated beliefs, their entries, backups, look-aheads, then the current
      trial's snapshots, their ints and floats, log entries, and the refreshed look-aheads.
    """

    t_indptr: np.ndarray
    t_indices: np.ndarray
    t_data: np.ndarray
    obs: np.ndarray
    o_indptr: np.ndarray
    o_indices: np.ndarray
    o_data: np.ndarray
    rew: np.ndarray
    t_seg: np.ndarray
    fib_t: np.ndarray
    vt: np.ndarray
    actions: np.ndarray
    corner: np.ndarray
    p_indptr: np.ndarray
    p_indices: np.ndarray
    p_data: np.ndarray
    p_inv: np.ndarray
    p_delta: np.ndarray
    p_of_node: np.ndarray
    b_ptr: np.ndarray
    b_idx: np.ndarray
    b_val: np.ndarray
    b_key: np.ndarray
    slots: np.ndarray
    edge_key: np.ndarray
    edge_child: np.ndarray
    v_ptr: np.ndarray
    v_idx: np.ndarray
    v_val: np.ndarray
    iw: np.ndarray
    fw: np.ndarray
    slot_of: np.ndarray
    slot_meta: np.ndarray
    slot_ints: np.ndarray
    slot_floats: np.ndarray
    log: np.ndarray
    sizes: np.ndarray


structref.define_proxy(Search, _SearchType, list(Search.__annotations__))


@numba.njit(cache=True)
def new_search(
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
) -> Search:
    """A :class:`Search` of these arrays (built in compiled code: ``Search(...)`` from Python
    compiles a constructor anew in every process, 0.5 s)."""
    return Search(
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
