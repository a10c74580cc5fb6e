"""What an episode and a behaviour run share: their random streams and the simulator's start.

Random streams. The generator passed to a run is split with ``rng.spawn(4)`` into: the
simulator's uniforms (13 per tick) and standard normals (8 per tick), laid out as in
:mod:`twolayer.sim.kernels` (the start pose's sensing takes the first row); the controller's
uniforms (one per ε-greedy choice: the first choice, then one per tick, drawn whether or not
the RL low level is on); and the particle tracker's key (one integer). Each stream is drawn in
order in blocks, so the result depends only on the seed, never on the block size.
"""

from __future__ import annotations

import functools

import numpy as np

from twolayer.errors import InputError
from twolayer.sim import World, kernels
from twolayer.sim.faults import Faults
from twolayer.sim.kernels import STATE_SIZE
from twolayer.sim.simulator import robot_model

__all__ = ["BLOCK", "Streams", "sim_inputs", "start_sim"]

BLOCK = 1024
"""Most rows of random draws per block (any value gives the same result)."""


@functools.lru_cache(maxsize=16)
def sim_inputs(world: World, faults: Faults, noise: bool) -> tuple[np.ndarray, np.ndarray]:
    """(clearance field, packed model) of the simulator kernels for a world and faults
    (cached: a world is compared by identity, faults by value; the arrays are read-only)."""
    field = kernels.clearance_field(np.asarray(world.grid), float(world.resolution_mm))
    model = robot_model(world.resolution_mm, faults, noise=noise, state_grid=world.state_grid)
    field.setflags(write=False)
    model.setflags(write=False)
    return field, model


class Streams:
    """The random streams of one run, drawn in blocks (module docstring). Blocks start at 64
    rows and double up to ``block`` rows, so short runs draw little."""

    def __init__(self, rng: np.random.Generator, block: int = BLOCK) -> None:
        self._u_rng, self._n_rng, self._c_rng, p_rng = rng.spawn(4)
        self.pf_seed = np.uint64(int(p_rng.integers(0, 2**63)))
        """The particle tracker's generator key."""
        self.first = float(self._c_rng.random())
        """The controller stream's first value (the first ε-greedy choice)."""
        self._cap = max(1, block)
        self._next = min(64, self._cap)
        self.rand = np.empty((0, kernels.RAND_PER_TICK))
        """(n, RAND_PER_TICK) the simulator's draws of the current block."""
        self.ctl = np.empty(0)
        """(n,) the controller's uniforms of the current block."""
        self.t = 0
        """The next row of the current block."""

    def ensure(self) -> None:
        """Draws the next block when the current one is used up."""
        if self.t >= self.rand.shape[0]:
            n = self._next
            self._next = min(2 * n, self._cap)
            self.rand = np.empty((n, kernels.RAND_PER_TICK))
            self.rand[:, : kernels.UNIFORMS_PER_TICK] = self._u_rng.random(
                (n, kernels.UNIFORMS_PER_TICK)
            )
            self.rand[:, kernels.UNIFORMS_PER_TICK :] = self._n_rng.standard_normal(
                (n, kernels.NORMALS_PER_TICK)
            )
            self.ctl = self._c_rng.random(n)
            self.t = 0


def start_sim(
    world: World,
    faults: Faults | None,
    noise: bool,
    start_pose: tuple[float, float, float],
    streams: Streams,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(clearance field, packed model, robot state (STATE_SIZE,)) of a robot placed at
    ``start_pose`` (x [mm], y [mm], theta [rad]) that has sensed it (one row of ``streams``).

    Raises:
        InputError: faults that are not a :class:`Faults` value, or a pose that is not
            finite or not free.
    """
    faults = Faults() if faults is None else faults
    if not isinstance(faults, Faults):
        raise InputError(f"faults must be a Faults value, got {type(faults).__name__}")
    field, model = sim_inputs(world, faults, noise)
    try:
        x, y, theta = (float(v) for v in start_pose)
    except (TypeError, ValueError):
        raise InputError(f"start pose must be (x, y, theta), got {start_pose!r}") from None
    if not np.all(np.isfinite([x, y, theta])) or not kernels.ring_clear_entry(field, model, x, y):
        raise InputError(f"start pose ({x:g}, {y:g}) mm is not a free pose of the map")
    sim = np.zeros(STATE_SIZE)
    sim[:3] = x, y, float(kernels.wrap_angle_entry(theta))
    streams.ensure()
    kernels.sense_entry(field, model, sim, streams.rand, streams.t)
    streams.t += 1
    return field, model, sim
