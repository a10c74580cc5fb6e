"""A map-based particle tracker: the belief over abstract states from poses on the map.

The event tracker (:mod:`twolayer.arch.tracker`) keeps a belief over the 64
abstract states, moved by the estimated event model and corrected by the per-state
observation probabilities. On the default map it loses the robot after one to three events
(docs/architecture-2layer.md): an abstract state hides where in its cell and at which exact
heading the robot is, and both decide when the next event comes and what the sensors see.
This module tracks the pose itself with a particle filter (Monte Carlo localisation: Dellaert,
Fox, Burgard & Thrun 1999; the injection of random particles when the observations stop
fitting follows the "augmented MCL" of Thrun, Burgard & Fox, *Probabilistic Robotics*, 2005,
§8.3.5), and gives the planner the belief over abstract states that the particles imply.

It uses only what the planning layer is entitled to: the map (the paper's planner "is given a
map of the environment"), the speeds the wheel encoders count (the commands after any motor
fault; 0 on a tick whose collision held the robot) and the 4 observation bits of the coder.

Per update, with the wheel speeds (L, R) of the m ticks since the last update and the
observation o after them (the loop updates when the observation or the speed pair changes,
and at least every ``update_ticks`` ticks; m = 1 is one tick):

1. motion: every particle moves by the simulator's kinematics (docs/simulator.md) with widened
   noise: each half-turn is ``h = (R − L)/200 · (1 + turn_noise·(2u₀ − 1)) + jitter·(2u₂ −
   1)/√m`` [rad], the move ``(R + L)/4 · (1 + move_noise·(2u₁ − 1))`` [mm]; m ticks compose
   to a turn of m·h, a move of ``(R + L)/4 · sin(m·h₀)/sin(h₀)`` (h₀ the noise-free
   half-turn; m when h₀ = 0) along the heading reached, and a second turn of m·h — exact for
   the noise-free motion, and for m = 1 the simulator's own tick; a particle whose ring
   hits an obstacle at the new centre follows the simulator's collision rule (it keeps its
   pose on a front or back hit and slides along the obstacle on a side hit), with the hits
   found from the ring table (:func:`twolayer.arch.observation_table.ring_cells`: one lookup
   for a centre whose cell's ring is clear, a few points near a wall);
2. correction: each weight is multiplied by ``Π_i p_i^bit_i (1 − p_i)^(1 − bit_i)``, where
   ``p_i`` is the probability that pseudo-sensor i reads 1 at the particle's pose under the
   simulator's IR noise (:mod:`twolayer.arch.observation_table`; clipped to ``[floor,
   1 − floor]``);
3. the belief over abstract states is the weighted histogram of the particles' states;
4. resampling (systematic) when the effective sample size falls below half the particles or
   when ℓ_fast has fallen below 0.9·ℓ_slow (below), and after 8 updates without one while
   more than ``n_min`` particles live: the number of particles after it is
   ``per_bin`` times
   the number of pose bins (20 mm × 20 mm × 30°) that hold a particle, within
   ``[n_min, n_max]`` (a spread-out belief keeps many particles, a sharp one few), and a
   fraction ``max(0, 1 − ℓ_fast/ℓ_slow)`` of them (at least ``inject``) is drawn afresh
   at random free poses, where ℓ_fast and ℓ_slow are fast and slow running means of the
   observations' average likelihood.

Random numbers come from a counter-based generator (:mod:`twolayer.arch.counter_rng`:
splitmix64 of a per-episode seed and the tick, particle and draw indices), so the compiled
kernel and its NumPy reference (:func:`twolayer.arch.reference.pf_step_reference`) draw the
same numbers without a shared stream, and a run depends only on its seed.

**Assumptions.** The tracker's sensor model is the nominal one (no impairment), as the
planner's model is estimated once without faults; the likelihood floor absorbs the mismatch.
The motion noise is wider than the simulator's so that unmodelled slides along walls and the
intermittent actuator failure stay inside the cloud.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from twolayer.arch.coder import N_PSEUDO
from twolayer.arch.config import TrackerConfig
from twolayer.arch.counter_rng import uniform, uniform3
from twolayer.arch.observation_table import Q_LEVELS, RING_SURE, ParticleMap
from twolayer.sim import kernels
from twolayer.sim._compiled import entry
from twolayer.sim.robot import RING_RADIUS_MM

__all__ = [
    "META_SIZE",
    "PARAM_SIZE",
    "P_SIZE",
    "init_particles",
    "n_bins",
    "pack_params",
    "pf_step_nb",
    "stepped",
]

_Q_INV = 1.0 / Q_LEVELS
"""The probability of one step of the observation table's bytes."""

P_SIZE = 4
"""Columns of the particle array: x [mm], y [mm], theta [rad], weight."""

# ``params`` layout (float64)
(
    _P_INV_RES,
    _P_TURN,
    _P_MOVE,
    _P_JITTER,
    _P_RING,
    _P_NMIN,
    _P_NMAX,
    _P_PER_STATE,
    _P_INJECT,
    _P_SLOW,
    _P_FAST,
    _P_FIELD_INV_RES,
    _P_GOAL,
) = range(13)
_P_LUT = 13
"""``params[13 + q]`` is P(bit = 1) of table byte q clipped to [floor, 1 − floor],
``params[13 + 256 + q]`` its complement."""
_P_SIZE = _P_LUT + 2 * 256
PARAM_SIZE = _P_SIZE
"""Length of the kernel's parameter vector (:func:`pack_params`)."""

# ``meta`` layout (float64): particle count, ℓ_slow, ℓ_fast, resampling count, updates
# since the last resampling, particles stepped so far (the tracker's work)
_M_N, _M_SLOW, _M_FAST, _M_STAMP, _M_SINCE, _M_STEPPED = 0, 1, 2, 3, 4, 5
META_SIZE = 6

_RESIZE_UPDATES = 8
"""Updates after which a resampling is forced while more than the smallest count live, so
that the count follows the cloud's spread even when the weights stay even."""

BIN_MM = 20.0
"""Width [mm] of the x/y bins that size the particle count after a resampling."""
BIN_HEADINGS = 12
"""Heading bins (30°) of the same."""

_FRESH_TRIGGER = 0.1
"""A drop of ℓ_fast below 0.9·ℓ_slow forces a resampling with fresh particles."""

_RESAMPLE_INDEX = (1 << 20) - 1  # the index of the resampling draw
_INJECT_BASE = 1 << 19  # indices of the injected particles' draws

_TRIG_N = 4096
_TRIG_ANGLES = -math.pi + np.arange(_TRIG_N) * (2.0 * math.pi / _TRIG_N)
_COS = np.cos(_TRIG_ANGLES)
_SIN = np.sin(_TRIG_ANGLES)
"""Cosine and sine at 4096 headings: a particle moves along the nearest (within 0.8 mrad)."""


@njit(cache=True, inline="always")
def _trig_index(theta: float) -> int:
    """The nearest of the 4096 headings (theta in about (−π − 0.1, π + 0.1); the index is
    truncated, so a value just below −π maps to −π)."""
    return int((theta + math.pi) * (_TRIG_N / (2.0 * math.pi)) + 0.5) & (_TRIG_N - 1)


@njit(cache=True, inline="always")
def _cell_of(field: np.ndarray, inv_res: float, x: float, y: float) -> int:
    """The index j·nx + i of the clearance field's cell that holds (x, y) [mm] (the cell
    :func:`twolayer.sim.kernels.field_at` reads), −1 off the grid."""
    fx = x * inv_res
    fy = y * inv_res
    if not (fx >= 0.0 and fy >= 0.0 and fx < field.shape[1] and fy < field.shape[0]):
        return -1
    return int(fy) * field.shape[1] + int(fx)


@njit(cache=True, inline="always")
def _ring_clear(
    field: np.ndarray, model: np.ndarray, cells: np.ndarray, x: float, y: float
) -> bool:
    """:func:`twolayer.sim.kernels.ring_clear` at (x, y) [mm] by the ring table ``cells``
    (:func:`twolayer.arch.observation_table.ring_cells`): only the cell's maybe points are
    looked up."""
    inv_res = model[kernels.M_INV_RES]
    c = _cell_of(field, inv_res, x, y)
    if c < 0:
        return kernels.ring_clear(field, model, x, y)
    for e in range(cells[c], cells[c + 1]):
        v = cells[e]
        if v & RING_SURE:
            return False
        k = kernels.M_RING + (v >> 1) * 2
        if kernels.field_at(field, inv_res, x + model[k], y + model[k + 1]) < 0.0:
            return False
    return True


@njit(cache=True, inline="always")
def _collide(
    field: np.ndarray,
    model: np.ndarray,
    cells: np.ndarray,
    x: float,
    y: float,
    dx: float,
    dy: float,
    new_theta: float,
) -> tuple[float, float, bool]:
    """The simulator's collision rule for a particle at (x, y) [mm] moving by (dx, dy) [mm]
    to the heading ``new_theta`` [rad]: returns (x, y, whether the old heading is kept).
    A move whose ring hits nothing is made; a hit in the front or back sector keeps the old
    pose (heading included); a side hit keeps the new heading and slides: only the part of
    the move perpendicular to the mean direction of the hits is made, when that is clear.

    The hits are those of :func:`twolayer.sim.kernels.ring_hits`, found from the ring table
    ``cells`` (:func:`twolayer.arch.observation_table.ring_cells`) of the new centre's cell:
    its sure points hit, its maybe points are looked up, the rest cannot hit. They are taken
    in ring order and summed as the simulator sums them, and the slide is
    :func:`twolayer.sim.kernels.slide_part` with the table's ring test, as the simulator's
    :func:`~twolayer.sim.kernels.side_slide` has it with its own, so the result is the
    simulator's bit for bit (a centre off the grid takes the simulator's walk).
    """
    inv_res = model[kernels.M_INV_RES]
    hx = x + dx
    hy = y + dy
    cell = _cell_of(field, inv_res, hx, hy)
    if cell < 0:
        n_hits, end_hit, sx, sy = kernels.ring_hits(
            field, model, hx, hy, math.cos(new_theta), math.sin(new_theta)
        )
    else:
        first = cells[cell]
        last = cells[cell + 1]
        if first == last:
            return hx, hy, False
        c = math.cos(new_theta)
        s = math.sin(new_theta)
        n_hits = 0
        end_hit = False
        sx = 0.0
        sy = 0.0
        for e in range(first, last):
            v = cells[e]
            k = kernels.M_RING + (v >> 1) * 2
            ox = model[k]
            oy = model[k + 1]
            if not (v & RING_SURE) and kernels.field_at(field, inv_res, hx + ox, hy + oy) >= 0.0:
                continue
            n_hits += 1
            sx += ox
            sy += oy
            dot = (ox * c + oy * s) / math.hypot(ox, oy)
            if dot >= kernels.COS_SECTOR or dot <= -kernels.COS_SECTOR:
                end_hit = True
                break
    if n_hits == 0:
        return hx, hy, False
    if end_hit:
        return x, y, True
    presses, tx, ty = kernels.slide_part(dx, dy, sx, sy)
    if presses and _ring_clear(field, model, cells, x + tx, y + ty):
        return x + tx, y + ty, False
    return x, y, False


_PARAMS: dict[tuple[int, TrackerConfig, int], tuple[ParticleMap, np.ndarray]] = {}


def pack_params(pm: ParticleMap, config: TrackerConfig, goal: int = -1) -> np.ndarray:
    """The kernel's float64 parameter vector of a map, a tracker configuration and the goal
    state (−1: none; cached per map, by identity, configuration and goal; read-only).

    A particle in the goal state gets weight 0 at every correction: the episode ends when
    the robot reaches the goal, so while it runs the robot is elsewhere (*assumption*: the
    robot is told when it has arrived)."""
    hit = _PARAMS.get((id(pm), config, goal))
    if hit is not None and hit[0] is pm:
        return hit[1]
    p = np.zeros(_P_SIZE)
    p[_P_INV_RES] = 1.0 / pm.resolution_mm
    p[_P_TURN] = config.turn_noise
    p[_P_MOVE] = config.move_noise
    p[_P_JITTER] = config.heading_jitter
    p[_P_RING] = RING_RADIUS_MM
    p[_P_NMIN] = config.particles_min
    p[_P_NMAX] = config.particles
    p[_P_PER_STATE] = config.particles_per_bin
    p[_P_INJECT] = config.inject
    p[_P_SLOW] = 0.01
    p[_P_FAST] = 0.2
    p[_P_FIELD_INV_RES] = float(pm.model[kernels.M_INV_RES])
    p[_P_GOAL] = float(goal)
    floor = float(config.bit_floor)
    lut = np.clip(np.arange(256) * _Q_INV, floor, 1.0 - floor)
    p[_P_LUT : _P_LUT + 256] = lut
    p[_P_LUT + 256 : _P_LUT + 512] = 1.0 - lut
    p.setflags(write=False)
    if len(_PARAMS) >= 32:
        _PARAMS.clear()
    _PARAMS[(id(pm), config, goal)] = (pm, p)
    return p


def stepped(meta: np.ndarray) -> int:
    """The particles that :func:`pf_step_nb` stepped (moved, and weighed when it had an
    observation) since ``meta`` was made: summed over its calls, the tracker's work."""
    return int(meta[_M_STEPPED])


# ---- initialisation -------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _draw_state(cdf: np.ndarray, u: float) -> int:
    """The first state whose cumulative mass exceeds u·total."""
    target = u * cdf[cdf.shape[0] - 1]
    for s in range(cdf.shape[0]):
        if cdf[s] > target:
            return s
    return cdf.shape[0] - 1


@njit(cache=True)
def _init_nb(
    pf: np.ndarray,
    meta: np.ndarray,
    belief: np.ndarray,
    n: int,
    seed: np.uint64,
    free_xy: np.ndarray,
    position_start: np.ndarray,
) -> None:
    cdf = np.cumsum(belief)
    n_free = free_xy.shape[0]
    for i in range(n):
        s = _draw_state(cdf, uniform(seed, 0, i, 0))
        p = s // 4
        lo = position_start[p]
        hi = position_start[p + 1]
        if hi <= lo:  # no free pose in that position: anywhere
            lo = 0
            hi = n_free
        k = lo + int(uniform(seed, 0, i, 1) * (hi - lo))
        k = min(k, hi - 1)
        centre = _HEADING_ANGLE[s % 4]
        theta = centre + (uniform(seed, 0, i, 2) - 0.5) * (0.5 * math.pi)
        pf[i, 0] = free_xy[k, 0]
        pf[i, 1] = free_xy[k, 1]
        pf[i, 2] = kernels.wrap_angle(theta)
        pf[i, 3] = 1.0 / n
    meta[_M_N] = n
    meta[_M_SLOW] = 0.0
    meta[_M_FAST] = 0.0
    meta[_M_STAMP] = 0.0


_HEADING_ANGLE = np.array([0.5 * math.pi, 0.0, -0.5 * math.pi, math.pi])
"""The compass direction [rad] of headings 0 = N, 1 = E, 2 = S, 3 = W."""


def init_particles(
    pm: ParticleMap, belief: np.ndarray, n: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """(particles (n_max, 4), meta (5,)) with n particles drawn from ``belief`` (S,): a state
    by its mass, a free x/y bin centre of its position, a heading within ±45° of its compass
    direction (draws of tick 0 of ``seed``)."""
    b = np.asarray(belief, dtype=np.float64)
    pf = np.zeros((max(int(n), 1), P_SIZE))
    meta = np.zeros(META_SIZE)
    _init_nb_entry(pf, meta, b, int(n), np.uint64(seed), pm.free_xy, pm.position_start)
    return pf, meta


# ---- one tick -------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _bin_index(v: float, inv: float, n: int) -> int:
    k = int(v * inv) if v > 0.0 else 0
    return min(k, n - 1)


@njit(cache=True, inline="always")
def _heading_bin(theta: float, n_h: int) -> int:
    k = int((theta + math.pi) * (n_h / (2.0 * math.pi)))
    if k < 0:
        return 0
    return min(k, n_h - 1)


@njit(cache=True, inline="always")
def _table_bin(
    table: np.ndarray, inv_res: float, x: float, y: float, theta: float
) -> tuple[int, int, int]:
    """(heading bin, y bin, x bin) of the observation table at the pose (x [mm], y [mm],
    theta [rad]); ``inv_res`` is 1 / the bins' width [1/mm]."""
    n_h, n_y, n_x, _ = table.shape
    return _heading_bin(theta, n_h), _bin_index(y, inv_res, n_y), _bin_index(x, inv_res, n_x)


@njit(cache=True, inline="always")
def _likelihood(
    table: np.ndarray, params: np.ndarray, x: float, y: float, theta: float, o: int
) -> float:
    h, j, i = _table_bin(table, params[_P_INV_RES], x, y, theta)
    lik = 1.0
    for b in range(N_PSEUDO):
        off = _P_LUT if (o >> b) & 1 else _P_LUT + 256
        lik *= params[off + table[h, j, i, b]]
    return lik


def _prefetch_typing(typingctx: Any, array: Any, offset: Any) -> Any:
    """``_prefetch(array, offset)`` asks the CPU to fetch the cache line at byte ``offset``
    of ``array``'s data (LLVM's ``llvm.prefetch``: a read, to all cache levels); it changes
    no value, and an address outside the array is ignored."""
    if not isinstance(array, types.Array) or not isinstance(offset, types.Integer):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        byte_ptr = ir.IntType(8).as_pointer()
        address = builder.gep(builder.bitcast(data, byte_ptr), [args[1]])
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [byte_ptr, i32, i32, i32])
        fn = builder.module.declare_intrinsic("llvm.prefetch", [byte_ptr], fnty)
        builder.call(fn, [address, i32(0), i32(3), i32(1)])
        return context.get_dummy_value()

    return types.void(array, offset), codegen


_prefetch: Any = intrinsic(_prefetch_typing)


_STEP_COMPILE: dict[str, Any] = {"cache": True, "_nrt": False}
"""numba options of :func:`pf_step_nb`: cached, and without the numba runtime, as the
simulator's kernels (:mod:`twolayer.sim.kernels`): its inlined helpers' array arguments
would otherwise cost an atomic reference-count increment and decrement each, per particle
(with the ring table's collision rule, 0.4 of the kernel's time went to them). It
allocates nothing."""

_PREFETCH_AHEAD = 32
"""The correction pass prefetches the table entry of the particle this many rows ahead (the
entries of a spread cloud are mostly cache misses; 16 and 32 measured alike, 8 no gain)."""


@njit(cache=True, inline="always")
def _pose_bin(x: float, y: float, theta: float, nbx: int, nby: int) -> int:
    i = _bin_index(x, 1.0 / BIN_MM, nbx)
    j = _bin_index(y, 1.0 / BIN_MM, nby)
    return (_heading_bin(theta, BIN_HEADINGS) * nby + j) * nbx + i


@njit(cache=True, inline="always")
def _bin_grid(field: np.ndarray, finv: float) -> tuple[int, int]:
    """(x bins, y bins) of the pose bins over a clearance field whose cells are 1/finv mm."""
    return (
        math.ceil(field.shape[1] / (finv * BIN_MM)),
        math.ceil(field.shape[0] / (finv * BIN_MM)),
    )


def n_bins(pm: ParticleMap) -> int:
    """The length of the kernel's ``stamps`` work space for a map."""
    nbx, nby = _bin_grid_entry(pm.field, float(pm.model[kernels.M_INV_RES]))
    return nbx * nby * BIN_HEADINGS


@njit(**_STEP_COMPILE)
def pf_step_nb(
    pf: np.ndarray,
    meta: np.ndarray,
    seed: np.uint64,
    tick: int,
    left: int,
    right: int,
    ticks: int,
    o: int,
    table: np.ndarray,
    params: np.ndarray,
    field: np.ndarray,
    model: np.ndarray,
    cells: np.ndarray,
    free_xy: np.ndarray,
    scratch: np.ndarray,
    stamps: np.ndarray,
    belief: np.ndarray,
) -> None:
    """One tick of the particle tracker in place (module docstring; compiled).

    Args:
        pf: (n_max, 4) particles (x [mm], y [mm], theta [rad], weight); the first
            ``meta[0]`` rows are live.
        meta: (6,) live count, ℓ_slow, ℓ_fast, resamplings, updates since the last one,
            particles stepped (moved, and weighed when ``o`` ≥ 0) since the start.
        seed, tick: the counter-based generator's key (``tick`` ≥ 1).
        left, right: the wheel speeds of the ticks (the encoders' counts in the loop).
        ticks: how many ticks (≥ 1) ran with that speed pair since the last update: the
            particles move by their composition (module docstring).
        o: the observation after the last of them (0..15), or −1 to move the particles only
            (weights, belief and counts stay as they are).
        table, params, field, model, cells, free_xy: :class:`ParticleMap` arrays and
            :func:`pack_params`.
        scratch: (n_max, 4) work space.
        stamps: (:func:`n_bins`,) int64 work space (zeros at the start of an episode).
        belief: (S,) out: the belief over abstract states.
    """
    n = int(meta[_M_N])
    meta[_M_STEPPED] += n
    half0 = (right - left) / 200.0
    move0 = (right + left) / 4.0
    fm = float(ticks)
    chord = fm if half0 == 0.0 else math.sin(fm * half0) / math.sin(half0)
    turn_noise = params[_P_TURN]
    move_noise = params[_P_MOVE]
    jitter = params[_P_JITTER] / math.sqrt(fm)
    finv = params[_P_FIELD_INV_RES]
    for i in range(n):
        u0, u1, u2 = uniform3(seed, tick, i)
        half = fm * (half0 * (1.0 + turn_noise * (2.0 * u0 - 1.0)) + jitter * (2.0 * u2 - 1.0))
        theta = pf[i, 2] + half
        d = move0 * (1.0 + move_noise * (2.0 * u1 - 1.0)) * chord
        new_theta = kernels.wrap_angle(theta + half)
        if d != 0.0:
            k = _trig_index(theta)
            dx = d * _COS[k]
            dy = d * _SIN[k]
            x, y, old_heading = _collide(field, model, cells, pf[i, 0], pf[i, 1], dx, dy, new_theta)
            pf[i, 0] = x
            pf[i, 1] = y
            if old_heading:
                new_theta = pf[i, 2]
        pf[i, 2] = new_theta
    if o < 0:  # motion only
        return
    # the correction in a pass of its own, with the table entries prefetched: its table
    # lookups (mostly cache misses while the cloud is spread) then overlap across particles,
    # which the motion's branches between them prevented
    total = 0.0
    sq = 0.0
    n_s = belief.shape[0]
    for s in range(n_s):
        belief[s] = 0.0
    inv_res = params[_P_INV_RES]
    goal = int(params[_P_GOAL])
    for i in range(n):
        if i + _PREFETCH_AHEAD < n:
            a = i + _PREFETCH_AHEAD
            h, j, k = _table_bin(table, inv_res, pf[a, 0], pf[a, 1], pf[a, 2])
            st = table.strides
            _prefetch(table, h * st[0] + j * st[1] + k * st[2])
        px = pf[i, 0]
        py = pf[i, 1]
        theta = pf[i, 2]
        s = kernels.state_of(model, px, py, theta)
        # while the episode runs the robot is not at the goal
        w = 0.0 if s == goal else pf[i, 3] * _likelihood(table, params, px, py, theta, o)
        pf[i, 3] = w
        total += w
        sq += w * w
        if s >= 0:
            belief[s] += w
    # the running means of the observation's likelihood (weights summed to 1 before)
    slow = meta[_M_SLOW]
    fast = meta[_M_FAST]
    slow = total if slow == 0.0 else slow + params[_P_SLOW] * (total - slow)
    fast = total if fast == 0.0 else fast + params[_P_FAST] * (total - fast)
    meta[_M_SLOW] = slow
    meta[_M_FAST] = fast
    if total > 0.0:
        inv = 1.0 / total
        for i in range(n):
            pf[i, 3] *= inv
        sq *= inv * inv
    else:  # no particle fits: even weights
        for s in range(n_s):
            belief[s] = 0.0
        for i in range(n):
            pf[i, 3] = 1.0 / n
            s = kernels.state_of(model, pf[i, 0], pf[i, 1], pf[i, 2])
            if s >= 0:
                belief[s] += 1.0 / n
        sq = 1.0 / n
    mass = 0.0
    for s in range(n_s):
        mass += belief[s]
    if mass > 0.0:
        for s in range(n_s):
            belief[s] /= mass
    else:
        for s in range(n_s):
            belief[s] = 1.0 / n_s
    ratio = fast / slow if slow > 0.0 else 1.0
    fresh_frac = max(0.0, 1.0 - ratio)
    # resample when the effective sample size 1/sq is below n/2, or when the observations
    # fit clearly worse than they used to (fresh particles are due)
    meta[_M_SINCE] += 1.0
    resize = meta[_M_SINCE] >= _RESIZE_UPDATES and n > params[_P_NMIN]
    if sq * n > 2.0 or fresh_frac > _FRESH_TRIGGER or resize:
        meta[_M_SINCE] = 0.0
        stamp = meta[_M_STAMP] + 1.0
        meta[_M_STAMP] = stamp
        occupied = 0
        nbx, nby = _bin_grid(field, finv)
        for i in range(n):
            k = _pose_bin(pf[i, 0], pf[i, 1], pf[i, 2], nbx, nby)
            if stamps[k] != stamp:
                stamps[k] = stamp
                occupied += 1
        m = int(min(max(params[_P_PER_STATE] * occupied, params[_P_NMIN]), params[_P_NMAX]))
        fresh = max(int(params[_P_INJECT]), int(fresh_frac * m))
        fresh = min(fresh, m // 2)
        # systematic resampling of m − fresh particles
        keep = m - fresh
        u = uniform(seed, tick, _RESAMPLE_INDEX, 0)
        c = pf[0, 3]
        j = 0
        for k in range(keep):
            target = (k + u) / keep
            while c < target and j < n - 1:
                j += 1
                c += pf[j, 3]
            scratch[k, 0] = pf[j, 0]
            scratch[k, 1] = pf[j, 1]
            scratch[k, 2] = pf[j, 2]
        n_free = free_xy.shape[0]
        for k in range(keep, m):
            idx = _INJECT_BASE + (k - keep)
            f = min(int(uniform(seed, tick, idx, 0) * n_free), n_free - 1)
            scratch[k, 0] = free_xy[f, 0]
            scratch[k, 1] = free_xy[f, 1]
            scratch[k, 2] = -math.pi + 2.0 * math.pi * uniform(seed, tick, idx, 1)
        for k in range(m):
            pf[k, 0] = scratch[k, 0]
            pf[k, 1] = scratch[k, 1]
            pf[k, 2] = scratch[k, 2]
            pf[k, 3] = 1.0 / m
        meta[_M_N] = m
        if fresh > 0 and fresh_frac > 0.0:
            meta[_M_FAST] = slow  # the fresh particles answer this drop once


# The Python callers of these kernels call them through their entries (numba's dispatcher, or
# the module compiled ahead of time by `twolayer compile`: twolayer/sim/_compiled.py).
_init_nb_entry = entry(_init_nb)
pf_step_nb_entry = entry(pf_step_nb)
_bin_grid_entry = entry(_bin_grid)
