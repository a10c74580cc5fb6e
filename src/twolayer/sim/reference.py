"""Plain-NumPy reference of every kernel in :mod:`twolayer.sim.kernels` and of the world's
compiled disc test (:func:`disc_is_free`): the test oracles.

Same functions, same arguments, same random-stream layout; written for clarity, not speed:
the IR probes and the collision ring are evaluated as whole arrays, the faults go through
the pure hooks of :mod:`twolayer.sim.faults`, and every probe and ring point is looked up in
the occupancy ``grid`` (uint8, (ny, nx), nonzero = occupied), which the reference takes where
the kernels take its clearance field. Each floating-point operation is done in the same
order as in the kernels, so the two agree to the last bit on the same random streams.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from twolayer.sim.faults import apply_actuator_table, apply_sensor_table
from twolayer.sim.kernels import (
    COS_SECTOR,
    IR_LO,
    IR_SPAN,
    MOTOR_LO,
    MOTOR_SPAN,
    MOVE_PER_UNIT,
    N_NOISE,
    S_BUMP,
    S_RAW,
    S_RAW_OK,
    S_READ,
    S_SPEED,
    S_STATE,
    S_THETA,
    S_WHEEL,
    S_X,
    S_Y,
    TURN_LO,
    TURN_PER_UNIT,
    TURN_SPAN,
    U_FAULT,
    U_IR,
    U_TURN,
    U_X,
    U_Y,
    Model,
    unpack_model,
)
from twolayer.sim.robot import IR_MAX, IR_NOISE_FLOOR, N_PROBES, N_RAYS, N_SENSORS, SPEED_MAX

__all__ = [
    "disc_is_free",
    "occupied_points",
    "ring_clear",
    "run_batch",
    "run_fixed",
    "sense",
    "state_of",
    "step",
    "step_batch",
    "wrap_angle",
]


def wrap_angle(theta: float) -> float:
    """theta wrapped to (−π, π] [rad]; exact for |theta| < 3π."""
    if theta > math.pi:
        return theta - 2.0 * math.pi
    if theta <= -math.pi:
        return theta + 2.0 * math.pi
    return theta


def occupied_points(grid: np.ndarray, inv_res: float, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """Whether each point (px, py) [mm] (equal shapes) is occupied or outside the grid."""
    fx = np.asarray(px, float) * inv_res
    fy = np.asarray(py, float) * inv_res
    inside = (fx >= 0.0) & (fy >= 0.0) & (fx < grid.shape[1]) & (fy < grid.shape[0])
    ix = np.where(inside, fx, 0.0).astype(np.int64)
    iy = np.where(inside, fy, 0.0).astype(np.int64)
    return ~inside | (grid[iy, ix] != 0)


def state_of(m: Model, x: float, y: float, theta: float) -> int:
    """Reference of :func:`twolayer.sim.kernels.state_of`."""
    if m.state_grid is None:
        return -1
    x0, y0, cell, rows, cols = m.state_grid
    u, v = (x - x0) / cell, (y - y0) / cell
    if not (0.0 <= u < cols and 0.0 <= v < rows):
        return -1
    position = (rows - 1 - math.floor(v)) * cols + math.floor(u)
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


def _ring_hits(
    grid: np.ndarray, m: Model, x: float, y: float, theta: float
) -> tuple[int, bool, float, float]:
    hit = occupied_points(grid, m.inv_res, x + m.ring[:, 0], y + m.ring[:, 1])
    offsets = m.ring[hit]
    dots = (offsets[:, 0] * math.cos(theta) + offsets[:, 1] * math.sin(theta)) / np.hypot(
        offsets[:, 0], offsets[:, 1]
    )
    sx = 0.0
    sy = 0.0
    for ox, oy in offsets:  # in ring order, as the kernel sums them
        sx += float(ox)
        sy += float(oy)
    end_hit = bool(np.any((dots >= COS_SECTOR) | (dots <= -COS_SECTOR)))
    return int(hit.sum()), end_hit, sx, sy


def ring_clear(grid: np.ndarray, model: np.ndarray, x: float, y: float) -> bool:
    """Reference of :func:`twolayer.sim.kernels.ring_clear`."""
    return _ring_clear(grid, unpack_model(model), x, y)


def _ring_clear(grid: np.ndarray, m: Model, x: float, y: float) -> bool:
    return not bool(occupied_points(grid, m.inv_res, x + m.ring[:, 0], y + m.ring[:, 1]).any())


def _move(
    grid: np.ndarray,
    m: Model,
    state: np.ndarray,
    left: int,
    right: int,
    factors: tuple[float, float, float],
) -> bool:
    x, y, theta = float(state[S_X]), float(state[S_Y]), float(state[S_THETA])
    u_turn, u_x, u_y = factors
    half = (right - left) * TURN_PER_UNIT * u_turn
    mid = theta + half
    dist = (right + left) * MOVE_PER_UNIT
    dx = dist * math.cos(mid) * u_x
    dy = dist * math.sin(mid) * u_y
    new_theta = wrap_angle(mid + half)
    state[S_THETA] = new_theta
    if dx == 0.0 and dy == 0.0:
        return False
    n_hits, end_hit, sx, sy = _ring_hits(grid, m, x + dx, y + dy, new_theta)
    if n_hits == 0:
        state[S_X], state[S_Y] = x + dx, y + dy
        return False
    if end_hit:
        state[S_THETA] = theta
        return True
    norm = math.hypot(sx, sy)
    if norm > 0.0:
        nx, ny = sx / norm, sy / norm
        into = dx * nx + dy * ny
        if into > 0.0:
            tx, ty = dx - into * nx, dy - into * ny
            if _ring_clear(grid, m, x + tx, y + ty):
                state[S_X], state[S_Y] = x + tx, y + ty
    return True


def _sense_row(grid: np.ndarray, m: Model, state: np.ndarray, rand: np.ndarray) -> None:
    x, y, theta = float(state[S_X]), float(state[S_Y]), float(state[S_THETA])
    c, s = math.cos(theta), math.sin(theta)
    px, py = m.probes[:, :, 0], m.probes[:, :, 1]
    hit = occupied_points(grid, m.inv_res, x + (c * px - s * py), y + (s * px + c * py))
    hit = hit.reshape(N_SENSORS, N_RAYS, N_PROBES)
    values = m.probes[:, :, 2].reshape(N_SENSORS, N_RAYS, N_PROBES)
    first = np.argmax(hit, axis=2)  # index of the first probe in an obstacle
    ray_values = np.where(
        hit.any(axis=2), np.take_along_axis(values, first[..., None], axis=2)[..., 0], 0.0
    )
    raw = np.minimum(ray_values[:, 0] + ray_values[:, 1] + ray_values[:, 2], IR_MAX)
    state[S_RAW : S_RAW + N_SENSORS] = raw
    state[S_RAW_OK] = 1.0
    if m.noise:
        u = rand[U_IR : U_IR + N_SENSORS]
        raw = np.where(
            raw < IR_NOISE_FLOOR,
            np.floor(u * IR_NOISE_FLOOR),
            np.minimum(raw * (IR_LO + IR_SPAN * u), IR_MAX),
        )
    normals = rand[N_NOISE : N_NOISE + N_SENSORS]
    if normals.shape[0] == 0:  # a block of uniforms alone: only valid without Gaussian noise
        if np.any(m.sensor_tab[1] != 0.0):
            raise ValueError("a sensor has Gaussian noise but the random row has no normals")
        normals = np.zeros(N_SENSORS)
    state[S_READ : S_READ + N_SENSORS] = apply_sensor_table(raw, m.sensor_tab, normals)


def _step_row(
    grid: np.ndarray,
    m: Model,
    state: np.ndarray,
    left: int,
    right: int,
    rand: np.ndarray,
) -> bool:
    lc = int(np.clip(left, -SPEED_MAX, SPEED_MAX))
    rc = int(np.clip(right, -SPEED_MAX, SPEED_MAX))
    if m.accel_limit >= 0:
        last_l, last_r = int(state[S_SPEED]), int(state[S_SPEED + 1])
        lc = int(np.clip(lc, last_l - m.accel_limit, last_l + m.accel_limit))
        rc = int(np.clip(rc, last_r - m.accel_limit, last_r + m.accel_limit))
    state[S_SPEED], state[S_SPEED + 1] = lc, rc
    lc, rc = apply_actuator_table(lc, rc, m.actuator_tab, rand[U_FAULT : U_FAULT + 2])
    state[S_WHEEL], state[S_WHEEL + 1] = lc, rc
    if m.noise:
        factors = (
            TURN_LO + TURN_SPAN * float(rand[U_TURN]),
            MOTOR_LO + MOTOR_SPAN * float(rand[U_X]),
            MOTOR_LO + MOTOR_SPAN * float(rand[U_Y]),
        )
    else:
        factors = (1.0, 1.0, 1.0)
    before = state[:3].copy()
    bump = _move(grid, m, state, lc, rc, factors)
    state[S_BUMP] = float(bump)
    if bump and np.array_equal(state[:3], before):
        state[S_WHEEL], state[S_WHEEL + 1] = 0, 0  # held: the wheels stall
    state[S_STATE] = state_of(m, float(state[S_X]), float(state[S_Y]), float(state[S_THETA]))
    _sense_row(grid, m, state, rand)
    return bump


def sense(
    grid: np.ndarray,
    model: np.ndarray,
    state: np.ndarray,
    rand: np.ndarray,
    t: int,
) -> None:
    """Reference of :func:`twolayer.sim.kernels.sense`."""
    m = unpack_model(model)
    state[S_STATE] = state_of(m, float(state[S_X]), float(state[S_Y]), float(state[S_THETA]))
    _sense_row(grid, m, state, rand[t])


def step(
    grid: np.ndarray,
    model: np.ndarray,
    state: np.ndarray,
    left: int,
    right: int,
    rand: np.ndarray,
    t: int,
) -> bool:
    """Reference of :func:`twolayer.sim.kernels.step`."""
    return _step_row(grid, unpack_model(model), state, int(left), int(right), rand[t])


def run_fixed(
    grid: np.ndarray,
    model: np.ndarray,
    state: np.ndarray,
    lefts: np.ndarray,
    rights: np.ndarray,
    rand: np.ndarray,
    states_out: np.ndarray,
) -> int:
    """Reference of :func:`twolayer.sim.kernels.run_fixed`."""
    m = unpack_model(model)
    n_bumps = 0
    for t, (left, right) in enumerate(zip(lefts, rights, strict=True)):
        n_bumps += _step_row(grid, m, state, int(left), int(right), rand[t])
        states_out[t] = state
    return n_bumps


def step_batch(
    grid: np.ndarray,
    model: np.ndarray,
    states: np.ndarray,
    lefts: np.ndarray,
    rights: np.ndarray,
    rand: np.ndarray,
    t: int,
) -> int:
    """Reference of :func:`twolayer.sim.kernels.step_batch`."""
    m = unpack_model(model)
    return sum(
        _step_row(grid, m, states[i], int(lefts[i]), int(rights[i]), rand[t, i])
        for i in range(states.shape[0])
    )


def run_batch(
    grid: np.ndarray,
    model: np.ndarray,
    states: np.ndarray,
    lefts: np.ndarray,
    rights: np.ndarray,
    rand: np.ndarray,
) -> int:
    """Reference of :func:`twolayer.sim.kernels.run_batch`."""
    return sum(
        step_batch(grid, model, states, lefts[t], rights[t], rand, t) for t in range(lefts.shape[0])
    )


def disc_is_free(
    grid: NDArray[np.uint8], resolution: float, x: float, y: float, radius: float
) -> bool:
    """Plain-NumPy reference of `twolayer.sim.world._disc_is_free`: whether the disc of
    ``radius`` [mm] around (x, y) [mm] touches no occupied cell of ``grid``."""
    r = resolution
    ix0, ix1 = math.floor((x - radius) / r), math.floor((x + radius) / r)
    iy0, iy1 = math.floor((y - radius) / r), math.floor((y + radius) / r)
    window = grid[iy0 : iy1 + 1, ix0 : ix1 + 1]
    xs = np.arange(ix0, ix1 + 1) * r
    ys = np.arange(iy0, iy1 + 1) * r
    dx = np.maximum(np.maximum(xs - x, 0.0), x - (xs + r))
    dy = np.maximum(np.maximum(ys - y, 0.0), y - (ys + r))
    d2 = dy[:, None] ** 2 + dx[None, :] ** 2
    return not bool(np.any((window != 0) & (d2 <= radius * radius)))
