"""The Python-level Khepera simulator: :class:`Simulator` (one robot) and
:class:`BatchSimulator` (N robots in one world, stepped together).

Both are thin shells around the numba kernels of :mod:`twolayer.sim.kernels`: the state of a
robot lives in one float64 vector, the fixed inputs in one packed model vector, and the
random draws in pre-allocated blocks that are refilled every ``block_ticks`` ticks, so a
call to :meth:`Simulator.step` costs one kernel call and one small record.

Random streams: the ``rng`` passed in is split with ``rng.spawn(2)`` into a stream of
uniforms and a stream of standard normals; tick t of robot i uses row t of each (robot-minor
in a batch; the column layout is in :mod:`twolayer.sim.kernels`). Each stream is drawn in
order, so the trajectory depends only on the seed, not on the block size. :meth:`reset`
consumes one row (it senses the start pose). The normals feed only the per-sensor Gaussian
noise fault: without it they are not drawn (the streams are independent, so this changes no
uniform draw) and the kernels get the uniform block alone.
"""

from __future__ import annotations

import math
import operator
from typing import NamedTuple, Protocol

import numpy as np

from twolayer.errors import InputError
from twolayer.sim import kernels
from twolayer.sim.faults import Faults, actuator_table, range_scale, sensor_table
from twolayer.sim.kernels import S_BUMP, S_READ, S_SPEED, S_STATE, S_WHEEL, STATE_SIZE
from twolayer.sim.robot import N_SENSORS, RING_DIRECTIONS, RING_RADIUS_MM, probe_table

__all__ = [
    "BatchSimulator",
    "BatchStepResult",
    "RunResult",
    "Simulator",
    "StepResult",
    "WorldLike",
    "robot_model",
]


class WorldLike(Protocol):
    """What the simulator needs of a world (:class:`twolayer.sim.world.World` has it).

    If the world also has ``state_grid`` (a property or method giving ``(x0_mm, y0_mm,
    cell_mm, rows, cols)``: the state grid's south-west corner, cell side and shape), the
    abstract state is computed inside the kernel; otherwise ``state_of`` is called per tick.
    """

    @property
    def grid(self) -> np.ndarray:
        """Occupancy, uint8, shape (ny, nx), 1 = occupied."""
        ...

    @property
    def resolution_mm(self) -> float:
        """Side of a grid cell [mm]."""
        ...

    def state_of(self, x: float, y: float, theta: float) -> int:
        """Abstract state of a pose (mm, mm, rad), −1 off the state grid."""
        ...


class StepResult(NamedTuple):
    """One robot after a tick (or after :meth:`Simulator.reset`)."""

    pose: tuple[float, float, float]
    """(x [mm], y [mm], theta [rad] in (−π, π])."""
    readings: np.ndarray
    """The 8 IR readings, float64, shape (8,) [raw units, 0..1023], a fresh copy."""
    bump: bool
    """Whether the tick ended in a collision response."""
    state: int
    """The true abstract state of the pose (world.state_of), −1 off the state grid."""


class BatchStepResult(NamedTuple):
    """N robots after a tick; fresh arrays."""

    poses: np.ndarray
    """(N, 3): x [mm], y [mm], theta [rad]."""
    readings: np.ndarray
    """(N, 8) IR readings [raw units]."""
    bumps: np.ndarray
    """(N,) bool."""
    states: np.ndarray
    """(N,) int64 true abstract states."""


class RunResult(NamedTuple):
    """One robot after each of K ticks run by :meth:`Simulator.run`."""

    poses: np.ndarray
    """(K, 3): x [mm], y [mm], theta [rad]."""
    readings: np.ndarray
    """(K, 8) IR readings [raw units]."""
    bumps: np.ndarray
    """(K,) bool."""
    states: np.ndarray
    """(K,) int64 true abstract states."""


def robot_model(
    resolution_mm: float,
    faults: Faults,
    *,
    noise: bool,
    accel_limit: int | None = None,
    state_grid: tuple[float, float, float, int, int] | None = None,
) -> np.ndarray:
    """The kernels' packed model (:func:`twolayer.sim.kernels.pack_model`) of the Khepera
    robot with ``faults`` in a grid of ``resolution_mm`` cells [mm]: the probe table scaled
    by the faults' range scaling, the 30 mm collision ring, the faults' sensor and actuator
    tables; ``accel_limit`` [speed units per tick] (None = none) and ``state_grid`` (x0 [mm],
    y0 [mm], cell [mm], rows, cols; None = the state is not computed in the kernel)."""
    return kernels.pack_model(
        float(resolution_mm),
        probe_table(range_scale(faults)),
        RING_DIRECTIONS * RING_RADIUS_MM,
        sensor_table(faults),
        actuator_table(faults),
        noise=noise,
        accel_limit=accel_limit,
        state_grid=state_grid,
    )


def _wrap(theta: float) -> float:
    theta = math.remainder(theta, 2.0 * math.pi)  # in [−π, π]
    return math.pi if theta <= -math.pi else theta


class _Core:
    """What :class:`Simulator` and :class:`BatchSimulator` share: world, model, streams."""

    def __init__(
        self,
        world: WorldLike,
        n_robots: int,
        *,
        rng: np.random.Generator,
        faults: Faults,
        noise: bool,
        accel_limit: int | None,
        block_ticks: int,
    ) -> None:
        if accel_limit is not None and (int(accel_limit) != accel_limit or accel_limit < 0):
            raise InputError(f"accel_limit must be a non-negative integer, got {accel_limit}")
        if block_ticks < 1:
            raise InputError(f"block_ticks must be >= 1, got {block_ticks}")
        if not isinstance(faults, Faults):
            raise InputError(f"faults must be a Faults value, got {type(faults).__name__}")
        self.world = world
        self.faults = faults
        self.noise = bool(noise)
        self.accel_limit = None if accel_limit is None else int(accel_limit)
        grid = np.asarray(world.grid)
        if grid.ndim != 2:
            raise InputError(f"the world's grid must be 2-D, got shape {grid.shape}")
        state_grid = getattr(world, "state_grid", None)
        if callable(state_grid):
            state_grid = state_grid()
        if state_grid is not None:
            x0, y0, cell, rows, cols = state_grid
            state_grid = (float(x0), float(y0), float(cell), int(rows), int(cols))
        self._state_in_kernel = state_grid is not None
        known = getattr(world, "clearance_mm", None)  # World's distance transform, if any
        if known is not None and np.shape(known) != grid.shape:
            known = None
        self._field = kernels.clearance_field(grid, float(world.resolution_mm), known)
        self._model = robot_model(
            float(world.resolution_mm),
            faults,
            noise=self.noise,
            accel_limit=self.accel_limit,
            state_grid=state_grid,
        )
        self._uniform_rng, self._normal_rng = rng.spawn(2)
        shape = (block_ticks,) if n_robots == 0 else (block_ticks, n_robots)
        # Without Gaussian sensor noise no normal is ever read: the block is the uniforms
        # alone, drawn straight into it (no normals drawn, nothing copied).
        self._with_normals = bool(np.any(sensor_table(faults)[1] != 0.0))
        self._uniforms = np.empty((*shape, kernels.UNIFORMS_PER_TICK))
        if self._with_normals:
            self._normals = np.empty((*shape, kernels.NORMALS_PER_TICK))
            self._rand = np.empty((*shape, kernels.RAND_PER_TICK))
        else:
            self._rand = self._uniforms
        self._block = block_ticks
        self._t = block_ticks  # the next row to use; block_ticks means "refill first"

    def _refill(self) -> None:
        self._uniform_rng.random(out=self._uniforms)
        if self._with_normals:
            self._normal_rng.standard_normal(out=self._normals)
            self._rand[..., : kernels.UNIFORMS_PER_TICK] = self._uniforms
            self._rand[..., kernels.UNIFORMS_PER_TICK :] = self._normals
        self._t = 0

    def _check_pose(self, pose: object, what: str) -> tuple[float, float, float]:
        try:
            x, y, theta = (float(v) for v in pose)  # type: ignore[attr-defined]
        except (TypeError, ValueError):
            raise InputError(f"{what} must be three numbers (x, y, theta), got {pose!r}") from None
        if not all(math.isfinite(v) for v in (x, y, theta)):
            raise InputError(f"{what} must be finite, got {(x, y, theta)}")
        if not kernels.ring_clear(self._field, self._model, x, y):
            raise InputError(
                f"{what} ({x:g}, {y:g}) mm overlaps an obstacle or the arena's edge (the "
                f"collision ring of {RING_RADIUS_MM:g} mm around it must be free)"
            )
        return x, y, _wrap(theta)


class Simulator(_Core):
    """One simulated Khepera robot in a world.

    Args:
        world: the world (see :class:`WorldLike`).
        rng: the source of all randomness (split into two streams, see the module docstring).
        faults: the robot's faults (default: none).
        noise: whether the motor and IR noise is on.
        accel_limit: largest change of a wheel's speed per tick [speed units], None = none.
        block_ticks: ticks of random draws pre-drawn at a time.

    Call :meth:`reset` before the first :meth:`step`.
    """

    def __init__(
        self,
        world: WorldLike,
        *,
        rng: np.random.Generator,
        faults: Faults | None = None,
        noise: bool = True,
        accel_limit: int | None = None,
        block_ticks: int = 4096,
    ) -> None:
        super().__init__(
            world,
            0,
            rng=rng,
            faults=Faults() if faults is None else faults,
            noise=noise,
            accel_limit=accel_limit,
            block_ticks=block_ticks,
        )
        self._state = np.zeros(STATE_SIZE)
        self._ready = False

    def reset(self, pose: tuple[float, float, float]) -> StepResult:
        """Puts the robot at ``pose`` (x [mm], y [mm], theta [rad]) at rest and senses.

        Raises:
            InputError: the pose is not three finite numbers, or its collision ring is not
                free.
        """
        x, y, theta = self._check_pose(pose, "start pose")
        self._state[:] = 0.0
        self._state[:3] = x, y, theta
        if self._t >= self._block:
            self._refill()
        kernels.sense(self._field, self._model, self._state, self._rand, self._t)
        self._t += 1
        self._ready = True
        return self._result()

    def step(self, left: int, right: int) -> StepResult:
        """One tick with the wheel commands ``left``, ``right`` (integers, clipped to −10..10)."""
        if not self._ready:
            raise RuntimeError("call reset(pose) before step()")
        if self._t >= self._block:
            self._refill()
        kernels.step(
            self._field,
            self._model,
            self._state,
            operator.index(left),
            operator.index(right),
            self._rand,
            self._t,
        )
        self._t += 1
        return self._result()

    def run(self, lefts: np.ndarray, rights: np.ndarray) -> RunResult:
        """K ticks with the commands ``lefts``, ``rights`` (K,) in one compiled loop.

        Same result as K calls of :meth:`step` (same random rows).
        """
        if not self._ready:
            raise RuntimeError("call reset(pose) before run()")
        lefts = np.ascontiguousarray(lefts, dtype=np.int64)
        rights = np.ascontiguousarray(rights, dtype=np.int64)
        if lefts.ndim != 1 or lefts.shape != rights.shape:
            raise InputError(
                f"lefts and rights must be 1-D of equal length, got {lefts.shape}, {rights.shape}"
            )
        out = np.empty((lefts.shape[0], STATE_SIZE))
        done = 0
        while done < lefts.shape[0]:
            if self._t >= self._block:
                self._refill()
            n = min(lefts.shape[0] - done, self._block - self._t)
            kernels.run_fixed(
                self._field,
                self._model,
                self._state,
                lefts[done : done + n],
                rights[done : done + n],
                self._rand[self._t : self._t + n],
                out[done : done + n],
            )
            self._t += n
            done += n
        if self._state_in_kernel:
            states = out[:, S_STATE].astype(np.int64)
        else:
            states = np.array([self.world.state_of(*p) for p in out[:, :3].tolist()], np.int64)
        return RunResult(
            poses=out[:, :3],
            readings=out[:, S_READ : S_READ + N_SENSORS],
            bumps=out[:, S_BUMP] != 0,
            states=states,
        )

    def readings(self) -> np.ndarray:
        """The readings of the last tick, shape (8,) [raw units] (a copy)."""
        return self._state[S_READ : S_READ + N_SENSORS].copy()

    @property
    def pose(self) -> tuple[float, float, float]:
        """(x [mm], y [mm], theta [rad])."""
        x, y, theta = self._state[:3].tolist()
        return (x, y, theta)

    @property
    def wheel_speeds(self) -> tuple[int, int]:
        """The last (left, right) commands after clipping and the acceleration limit."""
        return (int(self._state[S_SPEED]), int(self._state[S_SPEED + 1]))

    @property
    def encoder_speeds(self) -> tuple[int, int]:
        """The (left, right) speeds the wheels ran at in the last tick, after the actuator
        faults [speed units]: what the wheel encoders count; (0, 0) when a collision kept
        the whole pose (the wheels stall against the obstacle)."""
        return (int(self._state[S_WHEEL]), int(self._state[S_WHEEL + 1]))

    def _result(self) -> StepResult:
        v = self._state.tolist()
        if self._state_in_kernel:
            state = int(v[S_STATE])
        else:
            state = int(self.world.state_of(v[0], v[1], v[2]))
        return StepResult(
            (v[0], v[1], v[2]),
            self._state[S_READ : S_READ + N_SENSORS].copy(),
            v[S_BUMP] != 0.0,
            state,
        )


class BatchSimulator(_Core):
    """N simulated robots in one world, stepped together; they share the faults and do not
    see or hit each other.

    Args are those of :class:`Simulator`, plus ``n_robots``.
    """

    def __init__(
        self,
        world: WorldLike,
        n_robots: int,
        *,
        rng: np.random.Generator,
        faults: Faults | None = None,
        noise: bool = True,
        accel_limit: int | None = None,
        block_ticks: int = 256,
    ) -> None:
        if int(n_robots) != n_robots or n_robots < 1:
            raise InputError(f"n_robots must be a positive integer, got {n_robots}")
        super().__init__(
            world,
            int(n_robots),
            rng=rng,
            faults=Faults() if faults is None else faults,
            noise=noise,
            accel_limit=accel_limit,
            block_ticks=block_ticks,
        )
        self.n_robots = int(n_robots)
        self._states = np.zeros((self.n_robots, STATE_SIZE))
        self._ready = False
        self.bump_count = 0
        """Robot-ticks that ended in a collision response since the last :meth:`reset`."""

    def reset(self, poses: np.ndarray) -> BatchStepResult:
        """Puts robot i at ``poses[i]`` ((N, 3): x [mm], y [mm], theta [rad]) and senses."""
        poses = np.asarray(poses, dtype=float)
        if poses.shape != (self.n_robots, 3):
            raise InputError(f"poses must have shape ({self.n_robots}, 3), got {poses.shape}")
        self._states[:] = 0.0
        for i, pose in enumerate(poses):
            self._states[i, :3] = self._check_pose(pose, f"start pose of robot {i}")
        if self._t >= self._block:
            self._refill()
        for i in range(self.n_robots):  # row i of this tick's (N, 13) block is robot i's
            kernels.sense(
                self._field,
                self._model,
                self._states[i],
                self._rand[self._t],
                i,
            )
        self._t += 1
        self._ready = True
        self.bump_count = 0
        return self._result()

    def place(self, robots: np.ndarray, poses: np.ndarray) -> BatchStepResult:
        """Puts the robots ``robots`` (M,) at ``poses`` ((M, 3): x [mm], y [mm], theta [rad])
        at rest and senses them; the other robots are left as they are. Consumes one random
        row (the placed robots' entries of it), as :meth:`reset` does.

        Raises:
            InputError: shapes or indices are wrong, or a pose is not free.
        """
        if not self._ready:
            raise RuntimeError("call reset(poses) before place()")
        robots = np.asarray(robots)
        poses = np.array(poses, dtype=float)  # a copy: theta is wrapped in place
        if robots.ndim != 1 or poses.shape != (robots.shape[0], 3):
            raise InputError(
                f"robots must be (M,) and poses (M, 3), got {robots.shape}, {poses.shape}"
            )
        if robots.size and robots.dtype.kind not in "iu":
            raise InputError(f"robots must be indices in 0..{self.n_robots - 1}, got {robots}")
        theta = poses[:, 2]
        outside = np.flatnonzero(~((theta > -math.pi) & (theta <= math.pi)))  # NaN included
        for j in outside.tolist():  # _wrap is the identity on (-pi, pi]
            theta[j] = _wrap(theta[j]) if math.isfinite(theta[j]) else theta[j]
        if self._t >= self._block:
            self._refill()
        robots = robots.astype(np.int64, copy=False)
        bad = kernels.place_rows(
            self._field, self._model, self._states, robots, poses, self._rand, self._t
        )
        if bad >= 0:  # the kernel changed nothing; say what is wrong
            if not 0 <= robots[bad] < self.n_robots:
                raise InputError(f"robots must be indices in 0..{self.n_robots - 1}, got {robots}")
            if not np.isfinite(poses[bad]).all():
                raise InputError(f"poses must be finite, got {poses[bad]}")
            self._check_pose(poses[bad], f"pose of robot {robots[bad]}")  # raises
        self._t += 1
        return self._result()

    def step(self, lefts: np.ndarray, rights: np.ndarray) -> BatchStepResult:
        """One tick; ``lefts``, ``rights`` (N,) integer wheel commands (clipped to −10..10)."""
        if not self._ready:
            raise RuntimeError("call reset(poses) before step()")
        lefts = np.asarray(lefts)
        rights = np.asarray(rights)
        if lefts.shape != (self.n_robots,) or rights.shape != (self.n_robots,):
            raise InputError(
                f"lefts and rights must have shape ({self.n_robots},), "
                f"got {lefts.shape}, {rights.shape}"
            )
        if self._t >= self._block:
            self._refill()
        self.bump_count += kernels.step_batch(
            self._field,
            self._model,
            self._states,
            lefts.astype(np.int64, copy=False),
            rights.astype(np.int64, copy=False),
            self._rand,
            self._t,
        )
        self._t += 1
        return self._result()

    def run(self, lefts: np.ndarray, rights: np.ndarray) -> BatchStepResult:
        """K ticks with the commands ``lefts``, ``rights`` (K, N) in one compiled loop; returns
        the robots after the last tick (same as K calls of :meth:`step`)."""
        if not self._ready:
            raise RuntimeError("call reset(poses) before run()")
        lefts = np.ascontiguousarray(lefts, dtype=np.int64)
        rights = np.ascontiguousarray(rights, dtype=np.int64)
        if lefts.ndim != 2 or lefts.shape[1:] != (self.n_robots,) or lefts.shape != rights.shape:
            raise InputError(
                f"lefts and rights must have shape (K, {self.n_robots}), "
                f"got {lefts.shape}, {rights.shape}"
            )
        done = 0
        while done < lefts.shape[0]:
            if self._t >= self._block:
                self._refill()
            n = min(lefts.shape[0] - done, self._block - self._t)
            self.bump_count += kernels.run_batch(
                self._field,
                self._model,
                self._states,
                lefts[done : done + n],
                rights[done : done + n],
                self._rand[self._t : self._t + n],
            )
            self._t += n
            done += n
        return self._result()

    @property
    def poses(self) -> np.ndarray:
        """(N, 3): x [mm], y [mm], theta [rad] (a copy)."""
        return self._states[:, :3].copy()

    def readings(self) -> np.ndarray:
        """(N, 8) readings of the last tick (a copy)."""
        return self._states[:, S_READ : S_READ + N_SENSORS].copy()

    def _result(self) -> BatchStepResult:
        now = self._states.copy()  # one copy; the fields are views into it
        if self._state_in_kernel:
            states = now[:, S_STATE].astype(np.int64)
        else:
            states = np.array([self.world.state_of(*p) for p in now[:, :3].tolist()], np.int64)
        return BatchStepResult(
            poses=now[:, :3],
            readings=now[:, S_READ : S_READ + N_SENSORS],
            bumps=now[:, S_BUMP] != 0.0,
            states=states,
        )
