"""numba kernels of the Khepera simulator: one tick of motors, collisions and 8 IR readings.

The model is documented in docs/simulator.md and :mod:`twolayer.sim.robot`; the plain-NumPy
oracle that the tests hold these kernels to is :mod:`twolayer.sim.reference`, which has the
same functions with the same arguments except that it takes the occupancy grid where the
kernels take its clearance field. Every kernel is compiled with ``fastmath`` off, and both
do each floating-point operation in the same order, so the two agree to the last bit.

The kernels take few arguments (each one costs time on every call from Python):

* ``field``: :func:`clearance_field` of the occupancy grid, uint8, shape (ny, nx): for each
  cell 0 if occupied, else 1 + a lower bound on the distance [mm] from any point of the cell
  to the nearest occupied point (points outside the grid count as occupied). A probe or ring
  point is occupied exactly when its cell holds 0, so the field is the grid; its
  distances only let the kernels skip tests that cannot hit (no ring test when the centre's
  clearance exceeds the ring radius, no ring points within a free ring point's clearance of
  it, no probes of a sensor whose clearance exceeds its reach, no probes nearer to a sensor
  than its clearance), which never changes a result.
* ``model``: everything else that is fixed during a run, packed by :func:`pack_model` into
  one float64 vector (layout: the ``M_*`` offsets; :func:`unpack_model` undoes it).
* ``state``: one robot, float64 (:data:`STATE_SIZE`,): x [mm], y [mm], theta [rad], the last
  left and right commands after the acceleration limit [speed units], the bump flag of the
  last tick (0/1), the true abstract state (−1 off the state grid, or when the model has no
  state grid), the 8 readings of the last tick [raw units], the 8 noise-free readings at the
  pose and a flag that they are valid (offsets ``S_*``; a state built or edited by hand must
  have the flag 0), then the left and right speeds the wheels ran at in the last tick, after
  the actuator faults [speed units]: what the wheel encoders count (:data:`S_WHEEL`; 0 when
  a collision kept the whole pose, the wheels then stall: *assumption*, slip is not modelled);
  ``states`` is (N, STATE_SIZE) for a batch. A tick that leaves the pose
  unchanged (a restored collision, a zero command) reuses the noise-free readings.

Structure. Every helper of the public kernels is declared ``inline="always"``: numba inlines
it into its caller's IR, so no call inside a tick hands over arrays (each array passed to a
compiled call costs a reference-count increment and decrement; over the nested helpers of a
tick that measured about a fifth of the tick). Inlining still leaves about 21 reference-count
calls per robot-tick (each inlined helper's array parameters, each row view), which numba's
reference-count pruning does not remove across the kernels' loops and branches; each is an
atomic operation. No kernel here allocates an array or raises with a runtime value, so all
are compiled without the numba runtime (numba's ``_nrt=False`` option, which its own test
suite uses): no reference counting at all. A robot standing still then costs about 50–75 ns
per tick instead of 180, and the moving batch's kernel about 400 ns per robot-tick instead
of 450 (bit-identical results). A kernel added here that allocates fails to compile under
that option and must drop it. A batch steps its robots one after the other with the code of
one robot, so a robot of a batch follows exactly its single-robot path.
Sensing a batch's robots together with the robot index innermost (structure of arrays: all
probes of all robots branch-free, or compacted to the probes that can still hit) and a
branch-free test of all ring points were measured slower than these per-robot loops with
their clearance skips (docs/simulator.md, Speed). Compiled code elsewhere that calls these
kernels (:mod:`twolayer.arch`) has them inlined into its own numba cache; the cache of every
kernel of ``sim``, ``arch`` and ``rl`` is keyed on all their kernel sources
(:mod:`twolayer.sim._kernel_cache`), so a change here recompiles those callers too.
:func:`pack_model` only ever appends to the model layout.

Random-stream layout. Each robot-tick consumes one row of ``rand``: :data:`UNIFORMS_PER_TICK`
U[0, 1) draws followed by :data:`NORMALS_PER_TICK` standard normals (:data:`RAND_PER_TICK`
columns), whether or not noise and faults are on. Blocks are (K, 21) for one robot and
(K, N, 21) for a batch; ``t`` is the row. The normals are read only for the sensors with a
Gaussian-noise std; when no sensor has one, the block may hold the uniforms alone, (K, 13) or
(K, N, 13) (the simulator then draws no normals at all; a kernel given such a block with a
nonzero std raises ValueError). Either way gives the same result bit for bit.

====== ==========================================================================
column uniforms
====== ==========================================================================
0      factor of both half-turns of the tick, 0.95 + 0.1·u (one draw per tick)
1, 2   factors of the x and y parts of the move, 0.9 + 0.2·u
3, 4   actuator failure of the left and right wheel (the wheel fails when u < p)
5..12  IR noise of sensors 0..7: ⌊7u⌋ below the noise floor, else × (0.9 + 0.2·u)
====== ==========================================================================

Column 13 + k (the k-th normal) is the extra Gaussian noise of sensor k (× its std).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numba import njit
from scipy import ndimage

from twolayer.sim._compiled import entry
from twolayer.sim.robot import (
    IR_MAX,
    IR_NOISE_FLOOR,
    IR_NOISE_RANGE,
    MM_PER_SPEED_UNIT_PER_TICK,
    MOTOR_FACTOR_RANGE,
    N_PROBES,
    N_RAYS,
    N_SENSORS,
    RING_RADIUS_MM,
    SECTOR_HALF_WIDTH_RAD,
    SENSOR_POSES,
    SPEED_MAX,
    TURN_FACTOR_RANGE,
    WHEEL_BASE_MM,
)

__all__ = [
    "NORMALS_PER_TICK",
    "RAND_PER_TICK",
    "STATE_SIZE",
    "S_WHEEL",
    "UNIFORMS_PER_TICK",
    "Model",
    "clearance_field",
    "pack_model",
    "place_rows",
    "ring_clear",
    "run_batch",
    "run_fixed",
    "sense",
    "sense_rows",
    "step",
    "step_batch",
    "unpack_model",
]

UNIFORMS_PER_TICK = 13
"""Columns of the uniform random block that one robot-tick consumes."""
NORMALS_PER_TICK = 8
"""Columns of the standard-normal random block that one robot-tick consumes."""
RAND_PER_TICK = UNIFORMS_PER_TICK + NORMALS_PER_TICK
"""Columns of a row of ``rand``: the uniforms, then the normals."""
U_TURN, U_X, U_Y, U_FAULT, U_IR = 0, 1, 2, 3, 5
N_NOISE = UNIFORMS_PER_TICK  # first normal column

S_X, S_Y, S_THETA, S_SPEED, S_BUMP, S_STATE, S_READ = 0, 1, 2, 3, 5, 6, 7
S_RAW = S_READ + N_SENSORS  # the noise-free readings at the pose
S_RAW_OK = S_RAW + N_SENSORS  # 1 when S_RAW holds the readings of the current pose
S_WHEEL = S_RAW_OK + 1  # the left and right wheel speeds after the actuator faults
STATE_SIZE = S_WHEEL + 2
"""Length of one robot's state vector."""

N_PROBE_POINTS = N_RAYS * N_PROBES
N_HEAD = 9
M_INV_RES, M_NOISE, M_ACCEL, M_NRING = 0, 1, 2, 3
M_X0, M_Y0, M_CELL, M_ROWS, M_COLS = 4, 5, 6, 7, 8  # the state grid (M_ROWS = 0: none)
M_SENSOR = N_HEAD  # sensor fault table (3, 8)
M_ACT = M_SENSOR + 3 * N_SENSORS  # actuator fault table (2, 2)
M_REACH = M_ACT + 4  # (8, 3): sensor x, y in the robot frame [mm], reach [mm]
M_PROBES = M_REACH + 3 * N_SENSORS  # probe table (8, 15, 3)
M_PDIST = M_PROBES + 3 * N_PROBE_POINTS * N_SENSORS  # (8, 15): probe-sensor distance [mm]
M_RING = M_PDIST + N_PROBE_POINTS * N_SENSORS  # ring (M, 2) [mm], arc (M,) [mm], step [mm]

TURN_PER_UNIT = MM_PER_SPEED_UNIT_PER_TICK / WHEEL_BASE_MM / 2.0
"""Half-turn per tick per unit of (R − L) [rad]: 1/200."""
MOVE_PER_UNIT = MM_PER_SPEED_UNIT_PER_TICK / 2.0
"""Move per tick per unit of (R + L) [mm]: 1/4."""
TURN_LO = TURN_FACTOR_RANGE[0]
TURN_SPAN = TURN_FACTOR_RANGE[1] - TURN_FACTOR_RANGE[0]
MOTOR_LO = MOTOR_FACTOR_RANGE[0]
MOTOR_SPAN = MOTOR_FACTOR_RANGE[1] - MOTOR_FACTOR_RANGE[0]
IR_LO = IR_NOISE_RANGE[0]
IR_SPAN = IR_NOISE_RANGE[1] - IR_NOISE_RANGE[0]
COS_SECTOR = math.cos(SECTOR_HALF_WIDTH_RAD)
_COMPILE: dict[str, Any] = {"cache": True, "_nrt": False}
"""numba options of every kernel here: cached, and no numba runtime (module docstring)."""
_CLEARANCE_MARGIN_MM = 1e-3
_SKIP_MARGIN = 1.0 + 1e-9  # safety factor on the distances the kernels skip by


class Model(NamedTuple):
    """The unpacked ``model`` vector (shapes as stated)."""

    inv_res: float
    """1 / grid resolution [1/mm]."""
    noise: bool
    """Whether the motor and IR noise is on."""
    accel_limit: int
    """Largest change of a wheel's command per tick [speed units], −1 for none."""
    state_grid: tuple[float, float, float, int, int] | None
    """(x0 [mm], y0 [mm], cell [mm], rows, cols) of the state grid, or None."""
    sensor_tab: np.ndarray
    """:func:`twolayer.sim.faults.sensor_table`, (3, 8)."""
    actuator_tab: np.ndarray
    """:func:`twolayer.sim.faults.actuator_table`, (2, 2)."""
    probes: np.ndarray
    """:func:`twolayer.sim.robot.probe_table`, (8, 15, 3)."""
    ring: np.ndarray
    """Collision test points relative to the centre in the world frame, (M, 2) [mm]."""


def pack_model(
    resolution_mm: float,
    probes: np.ndarray,
    ring: np.ndarray,
    sensor_tab: np.ndarray,
    actuator_tab: np.ndarray,
    *,
    noise: bool,
    accel_limit: int | None,
    state_grid: tuple[float, float, float, int, int] | None = None,
) -> np.ndarray:
    """Packs the fixed inputs of the kernels into one float64 vector (see :class:`Model`).

    Besides the inputs it stores each probe's distance from its sensor and each sensor's reach
    (its farthest probe's distance) [mm], with which the kernels skip probes and sensors that
    cannot hit anything; after the ring the length of the polyline through the ring points
    from the first one to each [mm] (M,), then the longest step between consecutive ring
    points [mm] (one number, h): the points i < j lie at most (j − i)·h apart, so a free ring
    point of clearance c clears the ⌈c / h⌉ − 1 points after it (:func:`ring_hits`), and last
    1.0 when ``sensor_tab`` leaves every reading as it is (factor 1, no Gaussian noise, no
    stuck value), else 0.0 (:func:`_plain_offset`; the readings then skip the fault table).
    (The kernels use h; the polyline keeps the layout of earlier versions, so that compiled
    code cached against it stays valid.)
    """
    probes = np.asarray(probes, float).reshape(N_SENSORS, N_PROBE_POINTS, 3)
    ring = np.asarray(ring, float).reshape(-1, 2)
    pdist = np.hypot(
        probes[:, :, 0] - SENSOR_POSES[:, None, 0], probes[:, :, 1] - SENSOR_POSES[:, None, 1]
    )
    reach = np.empty((N_SENSORS, 3))
    reach[:, :2] = SENSOR_POSES[:, :2]
    reach[:, 2] = pdist.max(axis=1)
    n_ring = ring.shape[0]
    steps = np.hypot(np.diff(ring[:, 0]), np.diff(ring[:, 1]))
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    step = float(steps.max()) if n_ring > 1 else 1.0
    x0, y0, cell, rows, cols = (0.0, 0.0, 1.0, 0, 0) if state_grid is None else state_grid
    head = [
        1.0 / resolution_mm,
        float(noise),
        -1.0 if accel_limit is None else float(accel_limit),
        float(n_ring),
        x0,
        y0,
        cell,
        rows,
        cols,
    ]
    return np.concatenate(
        [
            np.array(head, dtype=float),
            np.asarray(sensor_tab, float).ravel(),
            np.asarray(actuator_tab, float).ravel(),
            reach.ravel(),
            probes.ravel(),
            (pdist * _SKIP_MARGIN).ravel(),
            ring.ravel(),
            arc * _SKIP_MARGIN,
            [step * _SKIP_MARGIN],
            [1.0 if _plain_sensors(sensor_tab) else 0.0],
        ]
    )


def _plain_sensors(sensor_tab: np.ndarray) -> bool:
    """Whether a :func:`twolayer.sim.faults.sensor_table` changes no reading: every factor 1,
    every Gaussian std 0, no stuck value (all overrides negative)."""
    tab = np.asarray(sensor_tab, float).reshape(3, N_SENSORS)
    return bool(np.all(tab[0] == 1.0) and np.all(tab[1] == 0.0) and np.all(tab[2] < 0.0))


def unpack_model(model: np.ndarray) -> Model:
    """The inputs of :func:`pack_model` back from ``model`` (views into it)."""
    n_ring = int(model[M_NRING])
    rows = int(model[M_ROWS])
    grid = (
        (float(model[M_X0]), float(model[M_Y0]), float(model[M_CELL]), rows, int(model[M_COLS]))
        if rows > 0
        else None
    )
    return Model(
        inv_res=float(model[M_INV_RES]),
        noise=bool(model[M_NOISE]),
        accel_limit=int(model[M_ACCEL]),
        state_grid=grid,
        sensor_tab=model[M_SENSOR:M_ACT].reshape(3, N_SENSORS),
        actuator_tab=model[M_ACT:M_REACH].reshape(2, 2),
        probes=model[M_PROBES:M_PDIST].reshape(N_SENSORS, N_PROBE_POINTS, 3),
        ring=model[M_RING : M_RING + 2 * n_ring].reshape(n_ring, 2),
    )


def clearance_field(
    grid: np.ndarray, resolution_mm: float, centre_distance_mm: np.ndarray | None = None
) -> np.ndarray:
    """The kernels' view of an occupancy grid (see the module docstring).

    For a free cell, a lower bound on the distance from any point of the cell to the nearest
    occupied point: the distance d between its centre and the nearest occupied cell's centre
    (a Euclidean distance transform of the grid padded with one ring of occupied cells, which
    stands for "outside is occupied") minus the two half-diagonals, r·(d − √2), less a small
    margin, floored to whole millimetres and capped at 254 mm. The cell stores 1 + that bound,
    an occupied cell 0; the kernels read ``field − 1`` (−1 = occupied).

    Args:
        grid: occupancy, shape (ny, nx), nonzero = occupied.
        resolution_mm: side r of a cell [mm].
        centre_distance_mm: that distance transform, r·d [mm], if already known (the world's
            ``clearance_mm``); computed when None.

    Returns:
        uint8 array, shape (ny, nx), C-contiguous (one byte per cell, as small as the grid).
    """
    if centre_distance_mm is None:
        free = np.pad(np.asarray(grid) == 0, 1, constant_values=False)
        dist = np.asarray(ndimage.distance_transform_edt(free))[1:-1, 1:-1]
    else:
        dist = np.asarray(centre_distance_mm, dtype=float) / resolution_mm
    bound = resolution_mm * (dist - math.sqrt(2.0)) - _CLEARANCE_MARGIN_MM
    stored = 1.0 + np.clip(np.floor(bound), 0.0, 254.0)
    return np.ascontiguousarray(np.where(dist > 0, stored, 0.0), dtype=np.uint8)


@njit(inline="always", **_COMPILE)
def wrap_angle(theta: float) -> float:
    """theta wrapped to (−π, π] [rad]; exact for |theta| < 3π."""
    if theta > math.pi:
        return theta - 2.0 * math.pi
    if theta <= -math.pi:
        return theta + 2.0 * math.pi
    return theta


@njit(inline="always", **_COMPILE)
def field_at(field: np.ndarray, inv_res: float, px: float, py: float) -> float:
    """The clearance bound [mm] at the point (px, py) [mm]: −1 when occupied or outside."""
    fx = px * inv_res
    fy = py * inv_res
    if not (fx >= 0.0 and fy >= 0.0 and fx < field.shape[1] and fy < field.shape[0]):
        return -1.0
    return field[int(fy), int(fx)] - 1.0


@njit(inline="always", **_COMPILE)
def state_of(model: np.ndarray, x: float, y: float, theta: float) -> int:
    """The abstract state 4·position + heading of a pose, −1 off the state grid (or none).

    Positions are numbered row-major from the top-left cell; heading 0 = N, 1 = E, 2 = S,
    3 = W is the compass direction nearest theta (the same boundaries as
    :func:`twolayer.sim.states.heading_index`; the tests check the two agree).
    """
    rows = int(model[M_ROWS])
    cols = int(model[M_COLS])
    cell = model[M_CELL]
    u = (x - model[M_X0]) / cell
    v = (y - model[M_Y0]) / cell
    if not (u >= 0.0 and v >= 0.0 and u < cols and v < rows):
        return -1
    position = (rows - 1 - int(v)) * cols + int(u)
    q = math.pi / 4.0
    if theta > 3.0 * q or theta <= -3.0 * q:
        heading = 3
    elif theta > q:
        heading = 0
    elif theta > -q:
        heading = 1
    else:
        heading = 2
    return 4 * position + heading


@njit(inline="always", **_COMPILE)
def _ring_next(model: np.ndarray, i: int, n_ring: int, clear: float) -> int:
    """The first ring point after point i that its clearance ``clear`` ≥ 0 [mm] does not
    clear: the first j > i with (j − i)·h ≥ ``clear``, h the longest ring step (times the
    safety factor). One division instead of a walk along the ring; rounding in it can only
    make j smaller, i.e. skip fewer points."""
    jump = math.ceil(clear / model[M_RING + 3 * n_ring])
    return i + max(jump, 1)


@njit(inline="always", **_COMPILE)
def ring_hits(
    field: np.ndarray, model: np.ndarray, x: float, y: float, c: float, s: float
) -> tuple[int, bool, float, float]:
    """The ring test points of a robot at (x, y) with heading (cos, sin) = (c, s) that hit.

    The walk is in ring order; a free point's clearance skips the points after it that lie
    nearer to it than that clearance (they are free too), which never changes the result.

    Returns:
        (number of hits, whether a hit lies in the front or back sector, sum of the hit
        points' offsets from the centre in x [mm], the same in y [mm]), summed in ring order;
        the walk stops at the first front or back hit (then only the flag is meaningful).
    """
    inv_res = model[M_INV_RES]
    n_ring = int(model[M_NRING])
    n_hits = 0
    end_hit = False
    sx = 0.0
    sy = 0.0
    i = 0
    while i < n_ring:
        ox = model[M_RING + 2 * i]
        oy = model[M_RING + 2 * i + 1]
        clear = field_at(field, inv_res, x + ox, y + oy)
        if clear < 0.0:
            n_hits += 1
            sx += ox
            sy += oy
            dot = (ox * c + oy * s) / math.hypot(ox, oy)
            if dot >= COS_SECTOR or dot <= -COS_SECTOR:
                return n_hits, True, sx, sy  # the old pose is restored: the rest is moot
            i += 1
        else:
            i = _ring_next(model, i, n_ring, clear)
    return n_hits, end_hit, sx, sy


@njit(inline="always", **_COMPILE)
def slide_part(dx: float, dy: float, sx: float, sy: float) -> tuple[bool, float, float]:
    """The part of a move by (dx, dy) [mm] perpendicular to the mean direction of its hit
    points, which sum to the offset (sx, sy) [mm] (:func:`ring_hits`). Returns (whether the
    move presses into the hits, so that there is a slide to try, its x part, its y part)."""
    norm = math.hypot(sx, sy)
    if norm > 0.0:
        nx = sx / norm
        ny = sy / norm
        into = dx * nx + dy * ny
        if into > 0.0:
            return True, dx - into * nx, dy - into * ny
    return False, 0.0, 0.0


@njit(inline="always", **_COMPILE)
def side_slide(
    field: np.ndarray,
    model: np.ndarray,
    x: float,
    y: float,
    dx: float,
    dy: float,
    sx: float,
    sy: float,
) -> tuple[bool, float, float]:
    """The slide after a side hit of a move by (dx, dy) [mm] from (x, y) [mm], whose hit
    points sum to the offset (sx, sy) [mm] (:func:`ring_hits`): only the part of the move
    perpendicular to the hits' mean direction is made (:func:`slide_part`), when that is
    clear. Returns (whether it is made, its x part, its y part)."""
    presses, tx, ty = slide_part(dx, dy, sx, sy)
    if presses and ring_clear(field, model, x + tx, y + ty):
        return True, tx, ty
    return False, 0.0, 0.0


@njit(inline="always", **_COMPILE)
def ring_clear(field: np.ndarray, model: np.ndarray, x: float, y: float) -> bool:
    """Whether no ring test point of a robot centred at (x, y) [mm] hits an obstacle."""
    inv_res = model[M_INV_RES]
    if field_at(field, inv_res, x, y) > RING_RADIUS_MM * _SKIP_MARGIN:
        return True
    n_ring = int(model[M_NRING])
    i = 0
    while i < n_ring:
        clear = field_at(field, inv_res, x + model[M_RING + 2 * i], y + model[M_RING + 2 * i + 1])
        if clear < 0.0:
            return False
        i = _ring_next(model, i, n_ring, clear)
    return True


@njit(inline="always", **_COMPILE)
def _move(
    field: np.ndarray,
    model: np.ndarray,
    state: np.ndarray,
    left: int,
    right: int,
    u_turn: float,
    u_x: float,
    u_y: float,
) -> bool:
    """Moves the robot one tick with the given motor commands and factors; returns the bump."""
    x = state[S_X]
    y = state[S_Y]
    theta = state[S_THETA]
    half = (right - left) * TURN_PER_UNIT * u_turn
    mid = theta + half
    new_theta = wrap_angle(mid + half)
    state[S_THETA] = new_theta
    if right + left == 0:
        return False  # no move (dx, dy would be ±0; no trig needed)
    dist = (right + left) * MOVE_PER_UNIT
    dx = dist * math.cos(mid) * u_x
    dy = dist * math.sin(mid) * u_y
    if dx == 0.0 and dy == 0.0:
        return False  # the ring is fixed in the world: turning on the spot cannot collide
    n_hits = 0
    end_hit = False
    sx = 0.0
    sy = 0.0
    if field_at(field, model[M_INV_RES], x + dx, y + dy) <= RING_RADIUS_MM * _SKIP_MARGIN:
        n_hits, end_hit, sx, sy = ring_hits(
            field, model, x + dx, y + dy, math.cos(new_theta), math.sin(new_theta)
        )
    if n_hits == 0:
        state[S_X] = x + dx
        state[S_Y] = y + dy
        return False
    if end_hit:
        state[S_THETA] = theta
        return True
    # A side hit: keep the new heading and slide along the obstacle
    slid, tx, ty = side_slide(field, model, x, y, dx, dy, sx, sy)
    if slid:
        state[S_X] = x + tx
        state[S_Y] = y + ty
    return True


@njit(inline="always", **_COMPILE)
def _sense_raw(field: np.ndarray, model: np.ndarray, state: np.ndarray) -> None:
    """The noise-free readings at the state's pose into ``state[S_RAW:]``, marked valid.

    A sensor whose own clearance exceeds its reach reads 0 without probing. Otherwise each ray
    starts at its first probe not nearer to the sensor than that clearance (the nearer ones
    are free) and transforms and looks up its probes one by one up to the first hit. In the
    office map a sensed robot probes 6.5 sensors but looks up only 22 probes in all, so the
    probes are transformed only when looked up; this measured 1.6x faster than transforming
    all 15 probes of a probed sensor first.
    """
    inv_res = model[M_INV_RES]
    x = state[S_X]
    y = state[S_Y]
    c = math.cos(state[S_THETA])
    s = math.sin(state[S_THETA])
    ny, nx = field.shape
    for k in range(N_SENSORS):
        r0 = M_REACH + 3 * k
        kx = model[r0]
        ky = model[r0 + 1]
        sensor_clear = field_at(field, inv_res, x + (c * kx - s * ky), y + (s * kx + c * ky))
        if sensor_clear > model[r0 + 2] * _SKIP_MARGIN:
            state[S_RAW + k] = 0.0
            continue
        base = M_PROBES + 3 * N_PROBE_POINTS * k
        near = M_PDIST + N_PROBE_POINTS * k
        total = 0.0
        for r in range(N_RAYS):
            # A ray's probes are nearest first: skip those nearer to the sensor than any
            # obstacle (free), then test the rest without comparing distances again.
            p0 = 0
            while p0 < N_PROBES and model[near + r * N_PROBES + p0] < sensor_clear:
                p0 += 1
            for p in range(p0, N_PROBES):
                q = r * N_PROBES + p
                px = model[base + 3 * q]
                py = model[base + 3 * q + 1]
                fx = (x + (c * px - s * py)) * inv_res
                fy = (y + (s * px + c * py)) * inv_res
                if not (fx >= 0.0 and fy >= 0.0 and fx < nx and fy < ny) or (
                    field[int(fy), int(fx)] == 0
                ):
                    total += model[base + 3 * q + 2]
                    break
        state[S_RAW + k] = min(total, IR_MAX)
    state[S_RAW_OK] = 1.0


@njit(inline="always", **_COMPILE)
def _plain_offset(model: np.ndarray) -> int:
    """Index in ``model`` of the flag that the sensor faults change no reading (the last
    entry, after the ring's variable-length block)."""
    return M_RING + 3 * int(model[M_NRING]) + 1


@njit(inline="always", **_COMPILE)
def _ir_noise(total: float, u: float, noise: bool) -> float:
    """A noise-free reading ``total`` with the IR noise of uniform draw ``u`` (when ``noise``):
    ⌊7u⌋ below the noise floor, else × (0.9 + 0.2·u), at most IR_MAX."""
    low = math.floor(u * IR_NOISE_FLOOR)
    high = min(total * (IR_LO + IR_SPAN * u), IR_MAX)
    noisy = low if total < IR_NOISE_FLOOR else high
    return noisy if noise else total


@njit(inline="always", **_COMPILE)
def _sense_row(model: np.ndarray, state: np.ndarray, rand: np.ndarray) -> None:
    """The 8 faulty, noisy readings from ``state[S_RAW:]`` into ``state[S_READ:]``; ``rand``
    is one row of 21 or, when no sensor has Gaussian noise, of 13 columns.

    The loop over the sensors has no branches (selects only); the Gaussian term is added
    only for a sensor with a nonzero std (adding 0 · a finite normal would change no bit).
    Without sensor faults (the flag of :func:`pack_model`) the fault table is skipped: its
    factor 1 and absent override change no bit either, and this loop was ~17 % of a moving
    robot-tick's instructions."""
    noise = model[M_NOISE] != 0.0
    if model[_plain_offset(model)] != 0.0:
        for k in range(N_SENSORS):
            total = _ir_noise(state[S_RAW + k], rand[U_IR + k], noise)
            state[S_READ + k] = min(max(total, 0.0), IR_MAX)
        return
    has_normals = rand.shape[0] > N_NOISE
    if not has_normals:
        for k in range(N_SENSORS):
            if model[M_SENSOR + N_SENSORS + k] != 0.0:
                raise ValueError("a sensor has Gaussian noise but the random row has no normals")
    for k in range(N_SENSORS):
        total = _ir_noise(state[S_RAW + k], rand[U_IR + k], noise)
        std = model[M_SENSOR + N_SENSORS + k]
        if has_normals:
            total = total + std * rand[N_NOISE + k] if std != 0.0 else total
        value = min(max(total, 0.0), IR_MAX) * model[M_SENSOR + k]
        override = model[M_SENSOR + 2 * N_SENSORS + k]
        state[S_READ + k] = override if override >= 0.0 else value


@njit(inline="always", **_COMPILE)
def _fail(command: int, delta: float, probability: float, u: float) -> int:
    if u < probability:
        d = int(delta)
        if command > 0:
            return max(command - d, 0)
        if command < 0:
            return min(command + d, 0)
    return command


@njit(inline="always", **_COMPILE)
def _act(
    field: np.ndarray,
    model: np.ndarray,
    state: np.ndarray,
    left: int,
    right: int,
    rand: np.ndarray,
) -> tuple[bool, bool]:
    """Commands, faults, motion, collision and state of one tick; returns (bump, whether the
    noise-free readings must be sensed afresh)."""
    lc = min(max(left, -SPEED_MAX), SPEED_MAX)
    rc = min(max(right, -SPEED_MAX), SPEED_MAX)
    accel = int(model[M_ACCEL])
    if accel >= 0:
        last_l = int(state[S_SPEED])
        last_r = int(state[S_SPEED + 1])
        lc = min(max(lc, last_l - accel), last_l + accel)
        rc = min(max(rc, last_r - accel), last_r + accel)
    state[S_SPEED] = lc
    state[S_SPEED + 1] = rc
    lc = _fail(lc, model[M_ACT], model[M_ACT + 2], rand[U_FAULT])
    rc = _fail(rc, model[M_ACT + 1], model[M_ACT + 3], rand[U_FAULT + 1])
    state[S_WHEEL] = lc
    state[S_WHEEL + 1] = rc
    if model[M_NOISE] != 0.0:
        u_turn = TURN_LO + TURN_SPAN * rand[U_TURN]
        u_x = MOTOR_LO + MOTOR_SPAN * rand[U_X]
        u_y = MOTOR_LO + MOTOR_SPAN * rand[U_Y]
    else:
        u_turn = 1.0
        u_x = 1.0
        u_y = 1.0
    x = state[S_X]
    y = state[S_Y]
    theta = state[S_THETA]
    bump = _move(field, model, state, lc, rc, u_turn, u_x, u_y)
    state[S_BUMP] = 1.0 if bump else 0.0
    if bump and state[S_X] == x and state[S_Y] == y and state[S_THETA] == theta:
        # held by the obstacle: the wheels stall, the encoders count nothing
        state[S_WHEEL] = 0.0
        state[S_WHEEL + 1] = 0.0
    state[S_STATE] = state_of(model, state[S_X], state[S_Y], state[S_THETA])
    fresh = not (
        state[S_RAW_OK] == 1.0 and state[S_X] == x and state[S_Y] == y and state[S_THETA] == theta
    )
    return bump, fresh


@njit(inline="always", **_COMPILE)
def _step_row(
    field: np.ndarray,
    model: np.ndarray,
    state: np.ndarray,
    left: int,
    right: int,
    rand: np.ndarray,
) -> bool:
    bump, fresh = _act(field, model, state, left, right, rand)
    if fresh:
        _sense_raw(field, model, state)
    _sense_row(model, state, rand)
    return bump


@njit(**_COMPILE)
def sense(
    field: np.ndarray,
    model: np.ndarray,
    state: np.ndarray,
    rand: np.ndarray,
    t: int,
) -> None:
    """Readings and abstract state at the state's pose, without moving, from random row ``t``
    (only the IR and sensor-noise columns are used)."""
    state[S_STATE] = state_of(model, state[S_X], state[S_Y], state[S_THETA])
    _sense_raw(field, model, state)
    _sense_row(model, state, rand[t])


@njit(**_COMPILE)
def sense_rows(
    field: np.ndarray,
    model: np.ndarray,
    states: np.ndarray,
    robots: np.ndarray,
    rand: np.ndarray,
    t: int,
) -> None:
    """:func:`sense` for the robots ``robots`` (M,) of ``states`` (N, STATE_SIZE), robot i with
    row i of ``rand[t]`` ((K, N, 21) or (K, N, 13)); the other robots are left alone."""
    for j in range(robots.shape[0]):
        i = robots[j]
        state = states[i]
        state[S_STATE] = state_of(model, state[S_X], state[S_Y], state[S_THETA])
        _sense_raw(field, model, state)
        _sense_row(model, state, rand[t, i])


@njit(**_COMPILE)
def place_rows(
    field: np.ndarray,
    model: np.ndarray,
    states: np.ndarray,
    robots: np.ndarray,
    poses: np.ndarray,
    rand: np.ndarray,
    t: int,
) -> int:
    """Puts the robots ``robots`` (M,) of ``states`` (N, STATE_SIZE) at rest at ``poses``
    ((M, 3): x [mm], y [mm], theta [rad], theta already wrapped) and senses them
    (:func:`sense_rows`), provided every index is in 0..N−1 and every pose finite with a
    clear ring (:func:`ring_clear`).

    Returns:
        −1 when done; else the first j that fails a check, and nothing is changed.
    """
    n = states.shape[0]
    for j in range(robots.shape[0]):
        x = poses[j, 0]
        y = poses[j, 1]
        if not (
            0 <= robots[j] < n
            and math.isfinite(x)
            and math.isfinite(y)
            and math.isfinite(poses[j, 2])
            and ring_clear(field, model, x, y)
        ):
            return j
    for j in range(robots.shape[0]):
        state = states[robots[j]]
        state[:] = 0.0
        state[S_X] = poses[j, 0]
        state[S_Y] = poses[j, 1]
        state[S_THETA] = poses[j, 2]
        state[S_STATE] = state_of(model, state[S_X], state[S_Y], state[S_THETA])
        _sense_raw(field, model, state)
        _sense_row(model, state, rand[t, robots[j]])
    return -1


@njit(**_COMPILE)
def step(
    field: np.ndarray,
    model: np.ndarray,
    state: np.ndarray,
    left: int,
    right: int,
    rand: np.ndarray,
    t: int,
) -> bool:
    """One tick of one robot with random row ``t`` of ``rand`` (K, 21); updates ``state`` and
    returns the bump flag."""
    return _step_row(field, model, state, left, right, rand[t])


@njit(**_COMPILE)
def run_fixed(
    field: np.ndarray,
    model: np.ndarray,
    state: np.ndarray,
    lefts: np.ndarray,
    rights: np.ndarray,
    rand: np.ndarray,
    states_out: np.ndarray,
) -> int:
    """K ticks of one robot with the commands ``lefts``, ``rights`` (K,) and random rows
    0..K−1; the state after every tick goes to ``states_out`` (K, STATE_SIZE). Returns the
    number of ticks that bumped."""
    n_bumps = 0
    for t in range(lefts.shape[0]):
        if _step_row(field, model, state, lefts[t], rights[t], rand[t]):
            n_bumps += 1
        for i in range(STATE_SIZE):
            states_out[t, i] = state[i]
    return n_bumps


@njit(**_COMPILE)
def step_batch(
    field: np.ndarray,
    model: np.ndarray,
    states: np.ndarray,
    lefts: np.ndarray,
    rights: np.ndarray,
    rand: np.ndarray,
    t: int,
) -> int:
    """One tick of N robots (``states`` (N, STATE_SIZE), commands (N,)) with random row ``t``
    of ``rand`` (K, N, 21); all share the field and the model. Returns the number of robots
    that bumped.

    (Sensing all robots together in branch-free, robot-minor loops was tried: numba does not
    vectorise the grid lookups, and it measured no faster than this loop.)"""
    n_bumps = 0
    for i in range(states.shape[0]):
        if _step_row(field, model, states[i], lefts[i], rights[i], rand[t, i]):
            n_bumps += 1
    return n_bumps


@njit(**_COMPILE)
def run_batch(
    field: np.ndarray,
    model: np.ndarray,
    states: np.ndarray,
    lefts: np.ndarray,
    rights: np.ndarray,
    rand: np.ndarray,
) -> int:
    """K ticks of N robots with the commands ``lefts``, ``rights`` (K, N) and random rows
    0..K−1; leaves the final states and returns the number of robot-ticks that bumped."""
    n_bumps = 0
    for t in range(lefts.shape[0]):
        n_bumps += step_batch(field, model, states, lefts[t], rights[t], rand, t)
    return n_bumps


# The Python callers of these kernels call them through their entries (numba's dispatcher, or
# the module compiled ahead of time by `twolayer compile`: twolayer/sim/_compiled.py).
sense_entry = entry(sense)
ring_clear_entry = entry(ring_clear)
wrap_angle_entry = entry(wrap_angle)
field_at_entry = entry(field_at)
