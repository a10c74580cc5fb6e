"""The World: occupancy queries, free space, the state abstraction and pose sampling."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from twolayer.errors import InputError
from twolayer.sim.maps import load_map
from twolayer.sim.states import COMPASS_ANGLES, wrap_angle
from twolayer.sim.world import World

OFFICE = load_map("default")


def _world(grid: np.ndarray, *, cell_mm: float, rows: int, cols: int, goal: int = 0) -> World:
    ny, nx = grid.shape
    return World(
        grid=grid.astype(np.uint8),
        resolution_mm=2.0,
        width_mm=2.0 * nx,
        height_mm=2.0 * ny,
        x0_mm=0.0,
        y0_mm=0.0,
        cell_mm=cell_mm,
        rows=rows,
        cols=cols,
        goal_state=goal,
    )


def _disc_lattice(x: float, y: float, radius: float, step: float = 0.25) -> np.ndarray:
    """Points of a fine lattice inside the closed disc, shape (n, 2)."""
    k = np.arange(-radius, radius + step / 2, step)
    px, py = np.meshgrid(x + k, y + k)
    inside = (px - x) ** 2 + (py - y) ** 2 <= radius**2
    return np.column_stack([px[inside], py[inside]])


def _any_occupied(world: World, points: np.ndarray) -> bool:
    """Whether any point lies in an occupied cell or off the grid (the contract's lookup)."""
    ix = np.floor(points[:, 0] / world.resolution_mm).astype(int)
    iy = np.floor(points[:, 1] / world.resolution_mm).astype(int)
    ny, nx = world.grid.shape
    off = (ix < 0) | (iy < 0) | (ix >= nx) | (iy >= ny)
    if off.any():
        return True
    return bool(world.grid[iy, ix].any())


def test_the_grid_is_a_read_only_c_contiguous_uint8_array() -> None:
    grid = OFFICE.grid
    assert grid.dtype == np.uint8 and grid.flags.c_contiguous and not grid.flags.writeable
    assert grid.shape == (290, 290)
    with pytest.raises(ValueError):
        grid[0, 0] = 0


def test_a_grid_that_does_not_cover_the_arena_is_rejected() -> None:
    with pytest.raises(ValueError, match="does not cover"):
        World(
            grid=np.zeros((10, 10), np.uint8),
            resolution_mm=2.0,
            width_mm=30.0,
            height_mm=20.0,
            x0_mm=0.0,
            y0_mm=0.0,
            cell_mm=10.0,
            rows=2,
            cols=2,
            goal_state=0,
        )
    with pytest.raises(ValueError, match="uint8"):
        World(
            grid=np.zeros((10, 10), np.float32),  # type: ignore[arg-type]
            resolution_mm=2.0,
            width_mm=20.0,
            height_mm=20.0,
            x0_mm=0.0,
            y0_mm=0.0,
            cell_mm=10.0,
            rows=2,
            cols=2,
            goal_state=0,
        )


def test_points_outside_the_grid_count_as_occupied() -> None:
    world = _world(np.zeros((50, 50)), cell_mm=50.0, rows=2, cols=2)
    assert not world.is_occupied(50.0, 50.0)
    for x, y in [(-0.1, 50.0), (100.0, 50.0), (50.0, -1e-9), (50.0, 100.0), (math.nan, 1.0)]:
        assert world.is_occupied(x, y)
    assert world.is_free(50.0, 50.0, 30.0)
    assert not world.is_free(29.9, 50.0, 30.0)  # the disc pokes out of the west edge
    assert not world.is_free(50.0, 70.1, 30.0)  # ... and out of the north edge


def test_is_free_agrees_with_a_dense_test_of_the_disc() -> None:
    grid = np.zeros((60, 60))
    grid[20:26, 30:33] = 1  # x 60..66 mm, y 40..52 mm
    grid[45, 10] = 1
    world = _world(grid, cell_mm=60.0, rows=2, cols=2)
    rng = np.random.default_rng(5)
    verdicts = set()
    for x, y, radius in zip(
        rng.uniform(20, 100, 150), rng.uniform(20, 100, 150), rng.uniform(5, 20, 150), strict=True
    ):
        free = world.is_free(x, y, radius)
        verdicts.add(free)
        if free:
            assert not _any_occupied(world, _disc_lattice(x, y, radius))
        else:
            assert _any_occupied(world, _disc_lattice(x, y, radius + 0.5))
    assert verdicts == {True, False}


def test_every_state_pose_lies_in_its_state() -> None:
    for state in range(OFFICE.n_states):
        x, y, theta = OFFICE.state_pose(state)
        assert OFFICE.state_of(x, y, theta) == state
        assert theta == COMPASS_ANGLES[state % 4]


def test_pose_to_state_to_pose_stays_in_the_cell_and_the_heading_quarter() -> None:
    rng = np.random.default_rng(6)
    for x, y, theta in zip(
        rng.uniform(10, 570, 500), rng.uniform(10, 570, 500), rng.uniform(-4, 4, 500), strict=True
    ):
        state = OFFICE.state_of(x, y, theta)
        assert 0 <= state < 64
        cx, cy, compass = OFFICE.state_pose(state)
        assert abs(x - cx) <= 70.0 and abs(y - cy) <= 70.0
        assert abs(wrap_angle(theta - compass)) <= math.pi / 4 + 1e-12
        assert OFFICE.position_of(x, y) == state // 4 == OFFICE.position_of(cx, cy)
        assert OFFICE.heading_index(theta) == state % 4


def test_cell_bounds_tile_the_state_grid_from_the_north_west() -> None:
    assert OFFICE.cell_bounds(0) == (10.0, 430.0, 150.0, 570.0)
    assert OFFICE.cell_bounds(15) == (430.0, 10.0, 570.0, 150.0)
    assert OFFICE.cell_centre(3) == (500.0, 500.0)
    with pytest.raises(InputError, match="position 16"):
        OFFICE.cell_bounds(16)
    with pytest.raises(InputError, match="state 64"):
        OFFICE.state_pose(64)


WORLDS = {name: load_map(name) for name in ("office", "large", "empty")}


@settings(max_examples=80, deadline=None)
@given(data=st.data(), name=st.sampled_from(sorted(WORLDS)), seed=st.integers(0, 2**32 - 1))
def test_sample_pose_returns_a_free_pose_in_the_requested_state(
    data: st.DataObject, name: str, seed: int
) -> None:
    world = WORLDS[name]
    state = data.draw(st.integers(0, world.n_states - 1), label="state")
    x, y, theta = world.sample_pose(state, np.random.default_rng(seed))
    assert world.state_of(x, y, theta) == state
    assert world.is_free(x, y, 30.0)
    assert not _any_occupied(world, _disc_lattice(x, y, 30.0, step=1.0))
    assert -math.pi < theta <= math.pi
    assert abs(wrap_angle(theta - COMPASS_ANGLES[state % 4])) <= math.pi / 4


def test_sample_pose_spreads_over_the_cell_and_the_heading_quarter() -> None:
    rng = np.random.default_rng(7)
    poses = np.array([OFFICE.sample_pose(9, rng) for _ in range(300)])  # position 2, heading E
    xmin, ymin, xmax, ymax = OFFICE.cell_bounds(2)
    assert poses[:, 0].min() < xmin + 50 and poses[:, 0].max() > xmax - 50
    assert poses[:, 1].min() < ymin + 50 and poses[:, 1].max() > ymax - 50
    offsets = np.array([wrap_angle(t - COMPASS_ANGLES[1]) for t in poses[:, 2]])
    assert offsets.min() < -0.7 and offsets.max() > 0.7  # close to ±π/4 ≈ ±0.785


def test_sample_pose_is_reproducible_from_the_seed() -> None:
    a = OFFICE.sample_pose(21, np.random.default_rng(8))
    b = OFFICE.sample_pose(21, np.random.default_rng(8))
    c = OFFICE.sample_pose(21, np.random.default_rng(9))
    assert a == b and a != c


def test_sample_pose_fails_clearly_in_a_blocked_cell() -> None:
    grid = np.zeros((50, 100))
    grid[:, :50] = 1  # the western cell is solid
    world = _world(grid, cell_mm=100.0, rows=1, cols=2)
    with pytest.raises(InputError, match="no collision-free pose found for state 2"):
        world.sample_pose(2, np.random.default_rng(0), max_draws=200)
    with pytest.raises(InputError, match=r"position 0 .* no collision-free point"):
        world.free_cell_centre(0)
    assert world.sample_pose(5, np.random.default_rng(0), max_draws=200)[0] > 100


def test_free_cell_centre_steps_off_an_obstacle_at_the_centre() -> None:
    grid = np.zeros((60, 60))
    grid[28:32, 28:32] = 1  # a 8 mm block around the centre (60, 60) mm of the only cell
    world = _world(grid, cell_mm=120.0, rows=1, cols=1)
    x, y = world.free_cell_centre(0, radius_mm=20.0)
    assert world.is_free(x, y, 20.0)
    assert not world.is_free(60.0, 60.0, 20.0)
    assert 24.0 <= math.hypot(x - 60.0, y - 60.0) <= 30.0  # just clear of the block
    assert OFFICE.free_cell_centre(5) == OFFICE.cell_centre(5)


def test_goal_and_sizes_follow_the_state_grid() -> None:
    assert (OFFICE.rows, OFFICE.cols, OFFICE.n_positions, OFFICE.n_states) == (4, 4, 16, 64)
    assert OFFICE.goal_state == 13
    assert OFFICE.state_grid == (10.0, 10.0, 140.0, 4, 4)
    gx, gy, gtheta = OFFICE.state_pose(OFFICE.goal_state)
    assert (gx, gy, gtheta) == (500.0, 500.0, 0.0)  # north-east cell, facing east


def test_the_compiled_disc_test_equals_the_numpy_reference() -> None:
    from twolayer.sim.reference import disc_is_free
    from twolayer.sim.world import _disc_is_free

    rng = np.random.default_rng(10)
    grid = (rng.random((80, 90)) < 0.02).astype(np.uint8)
    verdicts = []
    for x, y, radius in zip(
        rng.uniform(41, 139, 400), rng.uniform(41, 119, 400), rng.uniform(1, 40, 400), strict=True
    ):
        got = _disc_is_free(grid, 2.0, x, y, radius)
        assert got == disc_is_free(grid, 2.0, x, y, radius)
        verdicts.append(got)
    assert 0 < sum(verdicts) < len(verdicts)


def test_world_state_of_equals_the_compiled_state_index() -> None:
    from twolayer.sim.states import state_index

    rng = np.random.default_rng(11)
    n = 3000
    x = rng.uniform(-20, 600, n)
    y = rng.uniform(-20, 600, n)
    x[::4] = 10.0 + 140.0 * rng.integers(-1, 6, x[::4].size)  # on cell edges
    theta = rng.uniform(-12, 12, n)
    theta[::3] = (math.pi / 4) * rng.integers(-12, 13, theta[::3].size)  # on quarter edges
    for a, b, c in zip(x, y, theta, strict=True):
        assert OFFICE.state_of(a, b, c) == state_index(a, b, c, *OFFICE.state_grid)
        assert OFFICE.heading_index(c) == state_index(500.0, 500.0, c, *OFFICE.state_grid) - 12


def test_a_pickled_world_comes_back_equal_and_read_only() -> None:
    import pickle

    data = pickle.dumps(OFFICE)
    again = pickle.loads(data)
    assert len(data) < 2 * OFFICE.grid.nbytes + 50_000  # the derived clearance is not stored
    np.testing.assert_array_equal(again.grid, OFFICE.grid)
    np.testing.assert_array_equal(again.clearance_mm, OFFICE.clearance_mm)
    assert not again.grid.flags.writeable
    assert again.map == OFFICE.map and again.state_grid == OFFICE.state_grid
    assert again.goal_state == OFFICE.goal_state
