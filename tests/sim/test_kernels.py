"""The numba kernels agree with the plain-NumPy reference on the same random streams, and
their clearance field is what it claims to be."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba.core.registry import CPUDispatcher

from twolayer.sim import kernels, reference
from twolayer.sim.faults import Faults, actuator_table, sensor_table
from twolayer.sim.robot import RING_DIRECTIONS, RING_RADIUS_MM, probe_table
from twolayer.sim.simulator import robot_model
from twolayer.sim.world import World

RES = 2.0
STATE_GRID = (10.0, 10.0, 100.0, 3, 3)


def cluttered_grid(seed: int, n: int = 160) -> np.ndarray:
    """A 320 × 320 mm arena with random blocks and thin (one-cell) walls."""
    rng = np.random.default_rng(seed)
    grid = np.zeros((n, n), np.uint8)
    for _ in range(8):
        x, y = rng.integers(0, n - 10, 2)
        w, h = rng.integers(6, 30, 2)
        grid[y : y + h, x : x + w] = 1
    for _ in range(3):
        x, y = rng.integers(0, n - 40, 2)
        grid[y, x : x + 40] = 1
    return grid


def model_for(faults: Faults, *, noise: bool = True, accel_limit: int | None = None) -> np.ndarray:
    return robot_model(RES, faults, noise=noise, accel_limit=accel_limit, state_grid=STATE_GRID)


def free_start(grid: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    field = kernels.clearance_field(grid, RES)
    while True:
        x, y = rng.uniform(31.0, grid.shape[1] * RES - 31.0, 2)
        if field[int(y / RES), int(x / RES)] > RING_RADIUS_MM + 3.0:
            state = np.zeros(kernels.STATE_SIZE)
            state[:3] = x, y, rng.uniform(-math.pi, math.pi)
            return state


def random_rows(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """A random block: uniforms in the first 13 columns, standard normals in the last 8."""
    return np.concatenate(
        [
            rng.random((*shape, kernels.UNIFORMS_PER_TICK)),
            rng.standard_normal((*shape, kernels.NORMALS_PER_TICK)),
        ],
        axis=-1,
    )


def commands(rng: np.random.Generator, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Mostly forward, with turns, reversals and out-of-range values, held for a few ticks."""
    pairs = np.array([[10, 10], [10, 10], [8, 10], [10, 6], [10, -10], [-10, 10], [-7, -9]])
    pairs = np.vstack([pairs, rng.integers(-13, 14, (3, 2))])
    picks = rng.integers(0, len(pairs), k // 5 + 1).repeat(5)[:k]
    return pairs[picks, 0].copy(), pairs[picks, 1].copy()


FAULT_CASES = {  # name: (faults, noise, accel_limit, seed)
    "none": (Faults(), True, None, 1),
    "scale, noisy/dead/stuck sensors, right motor": (
        Faults(
            impairment=0.2,
            noise_std=((1, 30.0), (6, 5.0)),
            dead=(4,),
            stuck=((7, 500.0),),
            actuator_delta=(0, 2),
        ),
        True,
        None,
        2,
    ),
    "range, accel limit": (Faults(impairment=0.35, impairment_mode="range"), True, 3, 3),
    "no noise, both motors": (
        Faults(actuator_delta=(1, 3), actuator_probability=0.3),
        False,
        None,
        4,
    ),
}


@pytest.mark.parametrize("case", list(FAULT_CASES))
def test_single_robot_kernel_equals_the_reference_on_the_same_streams(case: str) -> None:
    faults, noise, accel, seed = FAULT_CASES[case]
    rng = np.random.default_rng(seed)
    grid = cluttered_grid(seed)
    field = kernels.clearance_field(grid, RES)
    model = model_for(faults, noise=noise, accel_limit=accel)
    k = 400
    rand = random_rows(rng, (k,))
    lefts, rights = commands(rng, k)
    start = free_start(grid, rng)
    fast, slow = start.copy(), start.copy()
    out_fast = np.zeros((k, kernels.STATE_SIZE))
    out_slow = np.zeros((k, kernels.STATE_SIZE))
    bumps_fast = kernels.run_fixed(field, model, fast, lefts, rights, rand, out_fast)
    bumps_slow = reference.run_fixed(grid, model, slow, lefts, rights, rand, out_slow)
    assert bumps_fast == bumps_slow
    assert 0 < bumps_fast < k  # the run exercises both collisions and free motion
    np.testing.assert_array_equal(out_fast, out_slow)


def test_single_step_kernel_and_sense_equal_the_reference() -> None:
    rng = np.random.default_rng(7)
    grid = cluttered_grid(7)
    field = kernels.clearance_field(grid, RES)
    model = model_for(Faults(noise_std=((2, 10.0),)))
    rand = random_rows(rng, (50,))
    fast = free_start(grid, rng)
    slow = fast.copy()
    kernels.sense(field, model, fast, rand, 0)
    reference.sense(grid, model, slow, rand, 0)
    np.testing.assert_array_equal(fast, slow)
    for t in range(1, 50):
        left, right = (int(v) for v in rng.integers(-10, 11, 2))
        assert kernels.step(field, model, fast, left, right, rand, t) == (
            reference.step(grid, model, slow, left, right, rand, t)
        )
        np.testing.assert_array_equal(fast, slow)


def test_batch_kernel_equals_the_reference_batch() -> None:
    rng = np.random.default_rng(8)
    grid = cluttered_grid(8)
    field = kernels.clearance_field(grid, RES)
    model = model_for(Faults(impairment=0.1, actuator_delta=(0, 1)), accel_limit=4)
    n, k = 6, 120
    states = np.array([free_start(grid, rng) for _ in range(n)])
    rand = random_rows(rng, (k, n))
    lefts = np.stack([commands(rng, k)[0] for _ in range(n)], axis=1)
    rights = np.stack([commands(rng, k)[1] for _ in range(n)], axis=1)
    fast, slow = states.copy(), states.copy()
    assert kernels.run_batch(field, model, fast, lefts, rights, rand) == (
        reference.run_batch(grid, model, slow, lefts, rights, rand)
    )
    np.testing.assert_array_equal(fast, slow)


def test_a_batch_robot_follows_the_same_path_as_a_single_robot_on_its_stream() -> None:
    rng = np.random.default_rng(9)
    grid = cluttered_grid(9)
    field = kernels.clearance_field(grid, RES)
    model = model_for(Faults())
    n, k = 3, 200
    states = np.array([free_start(grid, rng) for _ in range(n)])
    rand = random_rows(rng, (k, n))
    lefts, rights = commands(rng, k)
    batch = states.copy()
    kernels.run_batch(
        field,
        model,
        batch,
        np.repeat(lefts[:, None], n, 1),
        np.repeat(rights[:, None], n, 1),
        rand,
    )
    for i in range(n):
        single = states[i].copy()
        out = np.zeros((k, kernels.STATE_SIZE))
        kernels.run_fixed(
            field,
            model,
            single,
            lefts,
            rights,
            np.ascontiguousarray(rand[:, i]),
            out,
        )
        np.testing.assert_array_equal(single, batch[i])


def test_uniforms_alone_give_the_same_result_as_full_rows_when_no_sensor_has_gaussian_noise() -> (
    None
):
    rng = np.random.default_rng(10)
    grid = cluttered_grid(10)
    field = kernels.clearance_field(grid, RES)
    model = model_for(Faults(impairment=0.1, stuck=((4, 300.0),)))
    n, k = 4, 150
    states = np.array([free_start(grid, rng) for _ in range(n)])
    full = random_rows(rng, (k, n))  # nonzero normals: they must not matter
    uniforms = np.ascontiguousarray(full[..., : kernels.UNIFORMS_PER_TICK])
    lefts = np.stack([commands(rng, k)[0] for _ in range(n)], axis=1)
    rights = np.stack([commands(rng, k)[1] for _ in range(n)], axis=1)
    with_normals, alone, slow = states.copy(), states.copy(), states.copy()
    bumps = kernels.run_batch(field, model, with_normals, lefts, rights, full)
    assert kernels.run_batch(field, model, alone, lefts, rights, uniforms) == bumps
    assert reference.run_batch(grid, model, slow, lefts, rights, uniforms) == bumps
    np.testing.assert_array_equal(alone, with_normals)
    np.testing.assert_array_equal(slow, with_normals)


def test_uniforms_alone_are_refused_when_a_sensor_has_gaussian_noise() -> None:
    rng = np.random.default_rng(11)
    grid = cluttered_grid(11)
    field = kernels.clearance_field(grid, RES)
    model = model_for(Faults(noise_std=((3, 20.0),)))
    uniforms = rng.random((5, kernels.UNIFORMS_PER_TICK))
    state = free_start(grid, rng)
    with pytest.raises(ValueError, match="no normals"):
        kernels.sense(field, model, state.copy(), uniforms, 0)
    with pytest.raises(ValueError, match="no normals"):
        reference.sense(grid, model, state.copy(), uniforms, 0)


def test_ring_kernels_skipping_by_clearance_agree_with_testing_every_ring_point() -> None:
    rng = np.random.default_rng(12)
    grid = cluttered_grid(12)
    field = kernels.clearance_field(grid, RES)
    model = model_for(Faults())
    ring = RING_DIRECTIONS * RING_RADIUS_MM
    n_clear = 0
    for _ in range(3000):
        x, y = rng.uniform(0.0, grid.shape[1] * RES, 2)
        expected = not reference.occupied_points(
            grid, 1.0 / RES, x + ring[:, 0], y + ring[:, 1]
        ).any()
        assert kernels.ring_clear(field, model, x, y) == expected
        n_clear += expected
    assert 0 < n_clear < 3000


def test_skipping_by_the_longest_ring_step_is_exact_for_an_unevenly_spaced_ring() -> None:
    rng = np.random.default_rng(13)
    grid = cluttered_grid(13)
    field = kernels.clearance_field(grid, RES)
    angles = np.sort(rng.uniform(0.0, 2.0 * math.pi, 120))  # gaps from ~0 to several mm
    ring = RING_RADIUS_MM * np.column_stack([np.cos(angles), np.sin(angles)])
    model = kernels.pack_model(
        RES,
        probe_table(),
        ring,
        sensor_table(Faults()),
        actuator_table(Faults()),
        noise=True,
        accel_limit=None,
        state_grid=STATE_GRID,
    )
    n_clear = 0
    for x, y in rng.uniform(0.0, grid.shape[1] * RES, (3000, 2)):
        expected = not reference.occupied_points(
            grid, 1.0 / RES, x + ring[:, 0], y + ring[:, 1]
        ).any()
        assert kernels.ring_clear(field, model, x, y) == expected
        n_clear += expected
    assert 0 < n_clear < 3000
    k = 300
    rand = random_rows(rng, (k,))
    lefts, rights = commands(rng, k)
    start = free_start(grid, rng)
    fast, slow = start.copy(), start.copy()
    out_fast = np.zeros((k, kernels.STATE_SIZE))
    out_slow = np.zeros((k, kernels.STATE_SIZE))
    bumps = kernels.run_fixed(field, model, fast, lefts, rights, rand, out_fast)
    assert bumps == reference.run_fixed(grid, model, slow, lefts, rights, rand, out_slow)
    assert bumps > 0
    np.testing.assert_array_equal(out_fast, out_slow)


def test_clearance_field_is_negative_exactly_on_obstacles_and_a_lower_bound_elsewhere() -> None:
    grid = cluttered_grid(3, n=60)
    field = kernels.clearance_field(grid, RES)
    assert np.array_equal(field == 0, grid != 0)
    occupied = np.argwhere(grid != 0)  # (iy, ix)
    rng = np.random.default_rng(3)
    for x, y in rng.uniform(0.0, 60 * RES, (300, 2)):
        iy, ix = int(y / RES), int(x / RES)
        if grid[iy, ix]:
            continue
        # exact distance from the point to the nearest occupied cell or to the outside
        gx = np.maximum(np.maximum(occupied[:, 1] * RES - x, 0.0), x - (occupied[:, 1] + 1) * RES)
        gy = np.maximum(np.maximum(occupied[:, 0] * RES - y, 0.0), y - (occupied[:, 0] + 1) * RES)
        nearest = min(np.hypot(gx, gy).min(), x, y, 60 * RES - x, 60 * RES - y)
        assert field[iy, ix] - 1.0 <= nearest
        assert field[iy, ix] - 1.0 >= min(nearest, 254.0) - 2 * math.sqrt(2) * RES - 1.01


def test_kernel_state_abstraction_agrees_with_the_world() -> None:
    x0, y0, cell, rows, cols = STATE_GRID
    world = World(
        grid=np.zeros((160, 160), np.uint8),
        resolution_mm=RES,
        width_mm=320.0,
        height_mm=320.0,
        x0_mm=x0,
        y0_mm=y0,
        cell_mm=cell,
        rows=rows,
        cols=cols,
        goal_state=0,
    )
    model = model_for(Faults())
    rng = np.random.default_rng(4)
    poses = np.column_stack(
        [
            rng.uniform(-5.0, 330.0, 3000),
            rng.uniform(-5.0, 330.0, 3000),
            rng.uniform(-math.pi, math.pi, 3000),
        ]
    )
    poses[:8, 2] = [
        math.pi,
        -math.pi / 4,
        math.pi / 4,
        3 * math.pi / 4,
        0.0,
        -3 * math.pi / 4,
        math.pi / 2,
        -math.pi / 2,
    ]
    for x, y, theta in poses.tolist():
        assert kernels.state_of(model, x, y, theta) == world.state_of(x, y, theta)


def test_field_from_the_worlds_distance_transform_equals_the_computed_one() -> None:
    grid = cluttered_grid(5)
    world = World(
        grid=grid,
        resolution_mm=RES,
        width_mm=320.0,
        height_mm=320.0,
        x0_mm=10.0,
        y0_mm=10.0,
        cell_mm=100.0,
        rows=3,
        cols=3,
        goal_state=0,
    )
    np.testing.assert_array_equal(
        kernels.clearance_field(grid, RES, world.clearance_mm), kernels.clearance_field(grid, RES)
    )


def test_every_kernel_is_compiled_without_the_numba_runtime() -> None:
    """No reference counting inside a tick (module docstring, Structure): every compiled
    function of the module carries ``_nrt=False``."""
    compiled = [v for v in vars(kernels).values() if isinstance(v, CPUDispatcher)]
    assert len(compiled) >= 15
    assert all(fn.targetoptions.get("_nrt") is False for fn in compiled)


@pytest.mark.parametrize(
    ("faults", "plain"),
    [
        (Faults(), True),
        (Faults(impairment=0.35, impairment_mode="range"), True),  # probes move, readings not
        (Faults(actuator_delta=(0, 2)), True),
        (Faults(impairment=0.2), False),
        (Faults(dead=(3,)), False),
        (Faults(stuck=((5, 200.0),)), False),
        (Faults(noise_std=((0, 10.0),)), False),
    ],
)
def test_the_model_flags_sensor_faults_that_change_no_reading(faults: Faults, plain: bool) -> None:
    assert model_for(faults)[-1] == (1.0 if plain else 0.0)


def test_the_fast_readings_without_sensor_faults_equal_the_general_ones_bit_for_bit() -> None:
    rng = np.random.default_rng(8)
    grid = cluttered_grid(8)
    field = kernels.clearance_field(grid, RES)
    fast = model_for(Faults())
    general = fast.copy()
    general[-1] = 0.0  # the same (identity) fault table, taken through the general path
    k = 600
    rand = random_rows(rng, (k,))
    lefts, rights = commands(rng, k)
    start = free_start(grid, rng)
    out = {}
    for name, model in (("fast", fast), ("general", general)):
        state = start.copy()
        states = np.empty((k, kernels.STATE_SIZE))
        kernels.run_fixed(field, model, state, lefts, rights, rand, states)
        out[name] = states
    assert np.any(out["fast"][:, kernels.S_READ : kernels.S_READ + 8] > 0.0)
    np.testing.assert_array_equal(out["fast"], out["general"])
