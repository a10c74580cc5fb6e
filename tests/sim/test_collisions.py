"""Collisions: the ring of test points, the front/back and side responses, and the invariant
that no tick ends with the robot overlapping an obstacle (a hypothesis property)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from twolayer.sim.robot import BODY_RADIUS_MM, RING_DIRECTIONS, RING_RADIUS_MM
from twolayer.sim.simulator import Simulator
from twolayer.sim.world import World

RES = 2.0


def make_world(grid: np.ndarray) -> World:
    ny, nx = grid.shape
    return World(
        grid=grid,
        resolution_mm=RES,
        width_mm=nx * RES,
        height_mm=ny * RES,
        x0_mm=0.0,
        y0_mm=0.0,
        cell_mm=nx * RES / 2,
        rows=ny // (nx // 2) or 1,
        cols=2,
        goal_state=0,
    )


def ring_points_hit(grid: np.ndarray, x: float, y: float) -> int:
    """How many of the collision test points of a robot at (x, y) lie in an obstacle."""
    px = x + RING_RADIUS_MM * RING_DIRECTIONS[:, 0]
    py = y + RING_RADIUS_MM * RING_DIRECTIONS[:, 1]
    ix = np.floor(px / RES).astype(int)
    iy = np.floor(py / RES).astype(int)
    ny, nx = grid.shape
    inside = (ix >= 0) & (iy >= 0) & (ix < nx) & (iy < ny)
    hit = ~inside
    hit[inside] |= grid[iy[inside], ix[inside]] != 0
    return int(hit.sum())


def box_world(wall_at_x: float | None = None, wall_at_y: float | None = None) -> World:
    """A 600 × 600 mm arena, optionally with a wall filling x ≥ wall_at_x or y ≥ wall_at_y."""
    grid = np.zeros((300, 300), np.uint8)
    if wall_at_x is not None:
        grid[:, int(wall_at_x / RES) :] = 1
    if wall_at_y is not None:
        grid[int(wall_at_y / RES) :, :] = 1
    return make_world(grid)


def test_driving_head_on_into_a_wall_stops_at_the_old_pose_with_bump() -> None:
    sim = Simulator(box_world(wall_at_x=400.0), rng=np.random.default_rng(1))
    sim.reset((300.0, 300.0, 0.1))
    previous = sim.pose
    for _ in range(100):
        result = sim.step(10, 10)
        if result.bump:
            break
        previous = result.pose
    assert result.bump
    assert result.pose == previous
    assert 400.0 - RING_RADIUS_MM - 6.0 < result.pose[0] < 400.0 - RING_RADIUS_MM
    # pushing on changes nothing, and the held wheels stall: the encoders count nothing
    assert sim.encoder_speeds == (0, 0)
    assert sim.step(10, 10).pose == previous
    assert sim.encoder_speeds == (0, 0)
    sim.step(-10, -10)  # free again
    assert sim.encoder_speeds == (-10, -10)


def test_backing_into_a_wall_restores_the_old_pose() -> None:
    sim = Simulator(box_world(wall_at_x=400.0), rng=np.random.default_rng(2))
    sim.reset((400.0 - RING_RADIUS_MM - 8.0, 300.0, math.pi))  # facing west, the wall behind
    before = sim.pose
    for _ in range(10):
        result = sim.step(-10, -10)
        if result.bump:
            break
        before = result.pose
    assert result.bump
    assert result.pose == before


def test_a_side_hit_slides_along_the_wall_and_keeps_the_new_heading() -> None:
    # Wall to the north (y ≥ 400), robot heading east along it: the hits are at the robot's
    # left side, so it slides east and keeps turning.
    sim = Simulator(box_world(wall_at_y=400.0), rng=np.random.default_rng(3), noise=False)
    sim.reset((100.0, 400.0 - RING_RADIUS_MM - 0.5, 0.0))
    for _ in range(30):
        before = sim.pose
        result = sim.step(9, 10)  # a slight left curve into the wall
        if result.bump:
            break
    assert result.bump
    assert sim.encoder_speeds == (9, 10)  # sliding, the wheels turn
    x, y, theta = result.pose
    assert theta == pytest.approx(before[2] + 0.01, abs=1e-12)  # two half-turns of 1/200
    assert x > before[0]  # it slid along the wall
    assert y <= before[1] + 1e-9  # and did not move into it
    assert ring_points_hit(sim.world.grid, x, y) == 0


def test_turning_on_the_spot_next_to_a_wall_never_bumps() -> None:
    sim = Simulator(box_world(wall_at_x=400.0), rng=np.random.default_rng(4))
    sim.reset((400.0 - RING_RADIUS_MM - 0.1, 300.0, 0.0))
    assert not any(sim.step(10, -10).bump for _ in range(100))


@st.composite
def arenas(draw: st.DrawFn) -> np.ndarray:
    """A 160 × 160 mm arena with up to 5 rectangular obstacles of sides ≥ 16 mm."""
    n = 80
    grid = np.zeros((n, n), np.uint8)
    for _ in range(draw(st.integers(0, 5))):
        x0 = draw(st.integers(0, n - 8))
        y0 = draw(st.integers(0, n - 8))
        w = draw(st.integers(8, 30))
        h = draw(st.integers(8, 30))
        grid[y0 : y0 + h, x0 : x0 + w] = 1
    return grid


@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
@given(
    grid=arenas(),
    start=st.tuples(st.floats(30.5, 129.5), st.floats(30.5, 129.5), st.floats(-3.1, 3.1)),
    commands=st.lists(
        st.tuples(st.integers(-12, 12), st.integers(-12, 12)), min_size=1, max_size=40
    ),
    repeat=st.integers(1, 8),
    seed=st.integers(0, 2**32 - 1),
)
def test_no_tick_ends_with_the_robot_overlapping_an_obstacle(
    grid: np.ndarray,
    start: tuple[float, float, float],
    commands: list[tuple[int, int]],
    repeat: int,
    seed: int,
) -> None:
    world = make_world(grid)
    assume(world.is_free(start[0], start[1], RING_RADIUS_MM + RES))
    sim = Simulator(world, rng=np.random.default_rng(seed))
    sim.reset(start)
    for left, right in commands:
        for _ in range(repeat):
            x, y, _theta = sim.step(left, right).pose
            assert ring_points_hit(grid, x, y) == 0
            assert world.is_free(x, y, BODY_RADIUS_MM)
