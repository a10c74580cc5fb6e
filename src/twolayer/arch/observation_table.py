"""What the particle tracker knows of a map: the observation table and the free poses.

The table holds, for every pose bin (``n_headings`` headings × x/y bins of ``resolution_mm``)
and pseudo-sensor, the probability that the bit reads 1 at that pose under the simulator's IR
noise (:func:`particle_map`): each bin's centre is sensed with the simulator's noise-free
kernel (:func:`twolayer.sim.kernels.sense`), and the probability of each reading's noise
(uniform 0..6 below 7, otherwise ×U[0.9, 1.1) clipped to 1023) putting the pair's combined
value at or above the threshold is computed exactly for ``max`` and by a 64-node midpoint
rule for ``mean``. Each probability is stored as one byte (the nearest multiple of 1/255).
The free poses are the x/y bin centres whose collision ring is clear, grouped by position.
The ring table (:func:`ring_cells`) lists, per cell of the clearance field, the collision ring's
test points that can hit from a centre in that cell, so that the tracker's collision rule
looks up only those (about 4 of the ring's 96 points near a wall) instead of walking the ring.
"""

from __future__ import annotations

import hashlib
import math
import weakref
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from twolayer.arch.coder import N_PSEUDO
from twolayer.arch.config import CoderConfig
from twolayer.sim import World, kernels
from twolayer.sim._compiled import entry
from twolayer.sim.faults import Faults
from twolayer.sim.kernels import S_RAW, STATE_SIZE
from twolayer.sim.robot import IR_MAX, IR_NOISE_FLOOR, IR_NOISE_RANGE, RING_RADIUS_MM
from twolayer.sim.simulator import robot_model

__all__ = ["Q_LEVELS", "ParticleMap", "map_digest", "particle_map", "ring_cells"]

Q_LEVELS = 255
"""The table holds each probability as the nearest of 0, 1/255, ..., 1 (one byte)."""


@dataclass(frozen=True, eq=False)
class ParticleMap:
    """What the particle tracker knows of a map and a coder."""

    table: np.ndarray
    """(H, NY, NX, 4) uint8, 255 · P(bit_i = 1) (rounded) at the pose bin (heading bin h, y bin
    j, x bin i) for the pseudo-sensors in bit order, under the simulator's IR noise (0/1 without
    noise). Heading bin h covers ``[−π + h·2π/H, −π + (h + 1)·2π/H)``; x/y bins are
    ``resolution_mm`` wide from 0."""
    resolution_mm: float
    """The x/y bin width [mm]."""
    free_xy: np.ndarray
    """(M, 2) centres [mm] of the x/y bins whose pose is collision-free, sorted by position
    (cell) index."""
    position_start: np.ndarray
    """(P + 1,) ``free_xy[position_start[p]:position_start[p + 1]]`` are those in position p."""
    field: np.ndarray
    """The simulator's clearance field of the map (uint8, see
    :func:`twolayer.sim.kernels.clearance_field`)."""
    model: np.ndarray
    """The simulator's packed model (noise off, no faults) for ``state_of``."""
    cells: np.ndarray
    """:func:`ring_cells` of ``field`` and ``model``: the ring points that can hit from each
    cell (int32)."""

    @property
    def n_headings(self) -> int:
        return int(self.table.shape[0])


@njit(cache=True)
def _p_at_least(r: float, threshold: float, lo: float, span: float, noise: bool) -> float:
    """P(reading ≥ threshold) for a sensor whose noise-free reading is r."""
    if not noise:
        return 1.0 if r >= threshold else 0.0
    if r < IR_NOISE_FLOOR:  # uniform integers 0..floor − 1
        n = 0
        for k in range(int(IR_NOISE_FLOOR)):
            if k >= threshold:
                n += 1
        return n / IR_NOISE_FLOOR
    if threshold > IR_MAX:
        return 0.0
    # min(r·(lo + span·u), IR_MAX) ≥ threshold  ⟺  u ≥ (threshold / r − lo) / span
    q = (threshold / r - lo) / span
    return min(max(1.0 - q, 0.0), 1.0)


_MEAN_NODES = 64


@njit(cache=True)
def _p_pair(
    a: float, b: float, combine: int, threshold: float, lo: float, span: float, noise: bool
) -> float:
    """P(the pair's combined value ≥ threshold): ``max`` exactly, ``mean`` by the midpoint
    rule over the first sensor's noise (64 nodes)."""
    if combine == 0:
        pa = _p_at_least(a, threshold, lo, span, noise)
        pb = _p_at_least(b, threshold, lo, span, noise)
        return 1.0 - (1.0 - pa) * (1.0 - pb)
    if not noise:
        return 1.0 if 0.5 * (a + b) >= threshold else 0.0
    total = 0.0
    for k in range(_MEAN_NODES):
        u = (k + 0.5) / _MEAN_NODES
        if a < IR_NOISE_FLOOR:
            va = float(math.floor(u * IR_NOISE_FLOOR))
        else:
            va = min(a * (lo + span * u), IR_MAX)
        total += _p_at_least(b, 2.0 * threshold - va, lo, span, noise)
    return total / _MEAN_NODES


@njit(cache=True)
def _fill_table(
    field: np.ndarray,
    model: np.ndarray,
    table: np.ndarray,
    res: float,
    pairs: np.ndarray,
    combine: int,
    threshold: float,
    lo: float,
    span: float,
    noise: bool,
) -> None:
    n_h, n_y, n_x, _ = table.shape
    state = np.zeros(STATE_SIZE)
    rand = np.zeros((1, kernels.UNIFORMS_PER_TICK))
    for h in range(n_h):
        theta = -math.pi + (h + 0.5) * (2.0 * math.pi / n_h)
        for j in range(n_y):
            for i in range(n_x):
                state[0] = (i + 0.5) * res
                state[1] = (j + 0.5) * res
                state[2] = theta
                state[kernels.S_RAW_OK] = 0.0
                kernels.sense(field, model, state, rand, 0)
                for b in range(N_PSEUDO):
                    table[h, j, i, b] = _p_pair(
                        state[S_RAW + pairs[b, 0]],
                        state[S_RAW + pairs[b, 1]],
                        combine,
                        threshold,
                        lo,
                        span,
                        noise,
                    )


_CACHE_SIZE = 8
"""Most particle maps kept (about 12 MB each on the default map: 6 MB of observation table,
5.6 MB of ring table)."""
_CACHE: OrderedDict[tuple[Any, ...], ParticleMap] = OrderedDict()
"""Particle maps by (map content, coder, settings), least recently used first."""
_DIGESTS: weakref.WeakKeyDictionary[World, str] = weakref.WeakKeyDictionary()
"""The content digest of each live world (a world is immutable: its arrays are read-only)."""


def map_digest(world: World) -> str:
    """SHA-256 of what the particle map depends on: the occupancy grid (shape and cells), its
    resolution and the state grid (computed once per world)."""
    hit = _DIGESTS.get(world)
    if hit is None:
        h = hashlib.sha256()
        grid = np.ascontiguousarray(world.grid, dtype=np.uint8)
        h.update(repr((grid.shape, float(world.resolution_mm), world.state_grid)).encode())
        h.update(grid.tobytes())
        hit = h.hexdigest()
        _DIGESTS[world] = hit
    return hit


def particle_map(
    world: World,
    coder: CoderConfig | None = None,
    *,
    noise: bool = True,
    resolution_mm: float = 4.0,
    n_headings: int = 72,
) -> ParticleMap:
    """The observation table, free poses and ring table of ``world`` for ``coder`` (about
    a second on the default map, and 0.2–0.5 s more for the ring table; the last few are
    cached by the map's content and the settings)."""
    coder = coder if coder is not None else CoderConfig()
    key = (map_digest(world), coder, bool(noise), float(resolution_mm), int(n_headings))
    hit = _CACHE.get(key)
    if hit is not None:
        _CACHE.move_to_end(key)
        return hit
    res_grid = float(world.resolution_mm)
    field = kernels.clearance_field(np.asarray(world.grid), res_grid)
    model = robot_model(res_grid, Faults(), noise=False, state_grid=world.state_grid)
    ny_grid, nx_grid = world.grid.shape
    n_x = math.ceil(nx_grid * res_grid / resolution_mm)
    n_y = math.ceil(ny_grid * res_grid / resolution_mm)
    probs = np.zeros((int(n_headings), n_y, n_x, N_PSEUDO))
    lo, hi = IR_NOISE_RANGE
    _fill_table_entry(
        field,
        model,
        probs,
        float(resolution_mm),
        coder.pair_array(),
        coder.combine_code,
        float(coder.threshold),
        float(lo),
        float(hi - lo),
        bool(noise),
    )
    table = np.rint(probs * Q_LEVELS).astype(np.uint8)
    xs = (np.arange(n_x) + 0.5) * resolution_mm
    ys = (np.arange(n_y) + 0.5) * resolution_mm
    mx, my = np.meshgrid(xs, ys)
    gx, gy = mx.ravel(), my.ravel()
    inv = 1.0 / res_grid
    pts = list(zip(gx.tolist(), gy.tolist(), strict=True))
    clear = np.array([_clearance(field, inv, x, y) for x, y in pts])
    pos = np.array(
        [world.position_of(x, y) if c else -1 for (x, y), c in zip(pts, clear, strict=True)]
    )
    keep = clear & (pos >= 0)
    order = np.argsort(pos[keep], kind="stable")
    free_xy = np.ascontiguousarray(np.stack([gx[keep], gy[keep]], axis=1)[order])
    counts = np.bincount(pos[keep], minlength=world.n_positions)
    position_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    cells = ring_cells(field, model)
    for a in (table, free_xy, position_start, field, model, cells):
        a.setflags(write=False)
    pm = ParticleMap(table, float(resolution_mm), free_xy, position_start, field, model, cells)
    _CACHE[key] = pm
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return pm


RING_SURE = 1
"""Flag bit of a :func:`ring_cells` entry: the point hits from anywhere in the cell."""
_CELL_MARGIN_MM = 1e-6
"""Widening [mm] of a cell against the rounding of the centre's and the points' coordinates."""


def ring_cells(field: np.ndarray, model: np.ndarray) -> np.ndarray:
    """The collision ring's test points that can hit from each cell of a clearance field.

    A robot centred anywhere in cell (j, i) of ``field`` (the cell that
    :func:`twolayer.sim.kernels.field_at` reads at the centre) puts ring point k in the
    block of cells that the cell shifted by the point's offset overlaps (widened by 1e-6 mm on
    each side against rounding, which is below 1e-10 mm on a map of metres). If every cell of
    the block is free the point cannot hit and is left out; if every one is occupied or
    outside the grid it hits from anywhere in the cell (a sure entry); else it hits from part
    of the cell and must be looked up (a maybe entry).

    Args:
        field: :func:`twolayer.sim.kernels.clearance_field`, (ny, nx) uint8.
        model: the packed model (:func:`twolayer.sim.kernels.pack_model`) whose ring and
            resolution ``field`` is read with.

    Returns:
        int32 array: entries 0..ny·nx are offsets into the array itself, ``table[c]`` to
        ``table[c + 1]`` (exclusive) the entries of cell c = j·nx + i; each entry is
        2·k + :data:`RING_SURE` for a sure point k, 2·k for a maybe point, in ring order. A
        cell without entries has a clear ring wherever in it the centre lies.
    """
    ny, nx = field.shape
    inv = float(model[kernels.M_INV_RES])
    res = 1.0 / inv
    ring = kernels.unpack_model(model).ring
    # occupied cells, with one ring of occupied cells standing for the outside
    occupied = np.ones((ny + 2, nx + 2), dtype=np.int64)
    occupied[1:-1, 1:-1] = field == 0
    counts = np.zeros((ny + 3, nx + 3), dtype=np.int64)  # summed-area table
    counts[1:, 1:] = occupied.cumsum(axis=0).cumsum(axis=1)

    def block(n: int, offset: float) -> tuple[np.ndarray, np.ndarray]:
        """First and last padded index of the cells that cells 0..n−1 shifted by ``offset``
        [mm] overlap."""
        lo = np.floor((np.arange(n) * res - _CELL_MARGIN_MM + offset) * inv)
        hi = np.floor(((np.arange(n) + 1) * res + _CELL_MARGIN_MM + offset) * inv)
        return (np.clip(lo, -1, n).astype(np.int64) + 1, np.clip(hi, -1, n).astype(np.int64) + 1)

    kind = np.zeros((ny * nx, ring.shape[0]), dtype=np.int8)  # 0 none, 1 maybe, 2 sure
    for k, (ox, oy) in enumerate(ring):
        x0, x1 = block(nx, float(ox))
        y0, y1 = block(ny, float(oy))
        hits = (
            counts[y1[:, None] + 1, x1[None, :] + 1]
            - counts[y0[:, None], x1[None, :] + 1]
            - counts[y1[:, None] + 1, x0[None, :]]
            + counts[y0[:, None], x0[None, :]]
        )
        area = (y1 - y0 + 1)[:, None] * (x1 - x0 + 1)[None, :]
        kind[:, k] = (np.where(hits == area, 2, 1) * (hits > 0)).ravel()
    cell, point = np.nonzero(kind)  # row-major: by cell, then in ring order
    n_cells = ny * nx
    offsets = n_cells + 1 + np.concatenate([[0], np.cumsum(np.count_nonzero(kind, axis=1))])
    entries = 2 * point + (kind[cell, point] == 2) * RING_SURE
    return np.concatenate([offsets, entries]).astype(np.int32)


def _clearance(field: np.ndarray, inv_res: float, x: float, y: float) -> bool:
    return bool(kernels.field_at_entry(field, inv_res, x, y) >= RING_RADIUS_MM)


# The Python callers of these kernels call them through their entries (numba's dispatcher, or
# the module compiled ahead of time by `twolayer compile`: twolayer/sim/_compiled.py).
_fill_table_entry = entry(_fill_table)
