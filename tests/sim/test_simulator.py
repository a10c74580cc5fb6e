"""The Python-level Simulator and BatchSimulator: reproducibility, the random-stream layout,
the true state, input checks, and agreement between the batch and single robots."""

from __future__ import annotations

import numpy as np
import pytest

from twolayer.errors import InputError
from twolayer.sim import load_map
from twolayer.sim.faults import Faults
from twolayer.sim.simulator import BatchSimulator, Simulator

OFFICE = load_map("office")


class PlainWorld:
    """A world-like object without ``state_grid``: the simulator must call ``state_of``."""

    def __init__(self) -> None:
        self.grid = OFFICE.grid
        self.resolution_mm = OFFICE.resolution_mm
        self.calls = 0

    def state_of(self, x: float, y: float, theta: float) -> int:
        self.calls += 1
        return OFFICE.state_of(x, y, theta)


def start_pose(state: int = 5, seed: int = 0) -> tuple[float, float, float]:
    return OFFICE.sample_pose(state, np.random.default_rng(seed))


def wander(sim: Simulator, ticks: int = 300) -> list[tuple[float, ...]]:
    cmd = [(10, 10)] * 25 + [(10, -10)] * 7 + [(6, 10)] * 20 + [(-10, -10)] * 3
    out = []
    for t in range(ticks):
        r = sim.step(*cmd[t % len(cmd)])
        out.append((*r.pose, *r.readings.tolist(), r.bump, r.state))
    return out


def test_same_seed_gives_the_same_trajectory_and_another_seed_does_not() -> None:
    runs = []
    for seed in (42, 42, 43):
        sim = Simulator(OFFICE, rng=np.random.default_rng(seed), faults=Faults.right_motor(1))
        sim.reset(start_pose())
        runs.append(wander(sim))
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]


def test_trajectory_does_not_depend_on_the_random_block_size() -> None:
    runs = []
    for block in (1, 7, 4096):
        sim = Simulator(OFFICE, rng=np.random.default_rng(5), block_ticks=block)
        sim.reset(start_pose())
        runs.append(wander(sim, 120))
    assert runs[0] == runs[1] == runs[2]


def test_run_in_one_compiled_loop_equals_repeated_steps() -> None:
    rng = np.random.default_rng(1)
    lefts = rng.integers(-10, 11, 500)
    rights = np.where(rng.random(500) < 0.7, lefts, rng.integers(-10, 11, 500))
    a = Simulator(OFFICE, rng=np.random.default_rng(9), block_ticks=64)
    b = Simulator(OFFICE, rng=np.random.default_rng(9), block_ticks=64)
    a.reset(start_pose())
    b.reset(start_pose())
    run = a.run(lefts, rights)
    steps = [b.step(int(left), int(right)) for left, right in zip(lefts, rights, strict=True)]
    np.testing.assert_array_equal(run.poses, [s.pose for s in steps])
    np.testing.assert_array_equal(run.readings, [s.readings for s in steps])
    np.testing.assert_array_equal(run.bumps, [s.bump for s in steps])
    np.testing.assert_array_equal(run.states, [s.state for s in steps])
    assert a.pose == b.pose


def test_step_reports_the_worlds_true_state_of_its_pose() -> None:
    sim = Simulator(OFFICE, rng=np.random.default_rng(2))
    sim.reset(start_pose(20))
    seen = set()
    for row in wander(sim, 600):
        x, y, theta, state = row[0], row[1], row[2], row[-1]
        assert state == OFFICE.state_of(x, y, theta)
        seen.add(state)
    assert len(seen) > 3


def test_a_world_without_state_grid_gets_state_of_called_every_tick() -> None:
    world = PlainWorld()
    plain = Simulator(world, rng=np.random.default_rng(3))
    office = Simulator(OFFICE, rng=np.random.default_rng(3))
    plain.reset(start_pose())
    office.reset(start_pose())
    assert wander(plain, 100) == wander(office, 100)
    assert world.calls == 101


def test_readings_returns_a_copy_of_the_last_readings() -> None:
    sim = Simulator(OFFICE, rng=np.random.default_rng(4))
    sim.reset(start_pose())
    result = sim.step(10, 10)
    readings = sim.readings()
    np.testing.assert_array_equal(readings, result.readings)
    readings[:] = -1.0
    assert sim.readings().min() >= 0.0
    assert result.readings.shape == (8,) and result.readings.dtype == np.float64


def test_reset_rejects_poses_that_overlap_obstacles_or_are_not_numbers() -> None:
    sim = Simulator(OFFICE, rng=np.random.default_rng(0))
    with pytest.raises(InputError, match="overlaps"):
        sim.reset((5.0, 5.0, 0.0))
    with pytest.raises(InputError, match="overlaps"):
        sim.reset((-100.0, 300.0, 0.0))
    with pytest.raises(InputError, match="finite"):
        sim.reset((float("nan"), 300.0, 0.0))
    with pytest.raises(InputError, match="three numbers"):
        sim.reset((1.0, 2.0))  # type: ignore[arg-type]
    with pytest.raises(RuntimeError, match="reset"):
        sim.step(1, 1)


def test_bad_settings_raise_input_error() -> None:
    with pytest.raises(InputError):
        Simulator(OFFICE, rng=np.random.default_rng(0), accel_limit=-1)
    with pytest.raises(InputError):
        Simulator(OFFICE, rng=np.random.default_rng(0), block_ticks=0)
    with pytest.raises(InputError):
        BatchSimulator(OFFICE, 0, rng=np.random.default_rng(0))


def test_reset_wraps_the_heading() -> None:
    sim = Simulator(OFFICE, rng=np.random.default_rng(0))
    x, y, theta = start_pose()
    assert sim.reset((x, y, theta + 4 * np.pi)).pose[2] == pytest.approx(theta, abs=1e-12)


def test_noise_free_batch_robots_follow_the_paths_of_single_robots() -> None:
    starts = np.array([start_pose(s, seed=s) for s in (5, 17, 30, 44)])
    batch = BatchSimulator(OFFICE, len(starts), rng=np.random.default_rng(0), noise=False)
    batch.reset(starts)
    singles = [Simulator(OFFICE, rng=np.random.default_rng(s), noise=False) for s in range(4)]
    for sim, pose in zip(singles, starts, strict=True):
        sim.reset(tuple(pose))
    rng = np.random.default_rng(1)
    for _ in range(200):
        lefts = rng.integers(-10, 11, 4)
        rights = np.clip(lefts + rng.integers(-3, 4, 4), -10, 10)
        result = batch.step(lefts, rights)
        for i, sim in enumerate(singles):
            r = sim.step(int(lefts[i]), int(rights[i]))
            assert tuple(result.poses[i]) == r.pose
            np.testing.assert_array_equal(result.readings[i], r.readings)
            assert result.bumps[i] == r.bump and result.states[i] == r.state


def test_batch_is_reproducible_from_its_seed_and_checks_shapes() -> None:
    starts = np.array([start_pose(s, seed=s) for s in (5, 6, 7)])
    results = []
    for _ in range(2):
        batch = BatchSimulator(OFFICE, 3, rng=np.random.default_rng(8), faults=Faults.impaired(0.1))
        batch.reset(starts)
        for _ in range(50):
            last = batch.step(np.full(3, 10), np.array([10, 6, -10]))
        results.append(last)
    np.testing.assert_array_equal(results[0].poses, results[1].poses)
    np.testing.assert_array_equal(results[0].readings, results[1].readings)
    assert results[0].readings.max() <= 0.9 * 1023 + 1e-9
    with pytest.raises(InputError):
        batch.step(np.zeros(2), np.zeros(2))
    with pytest.raises(InputError):
        batch.reset(starts[:2])


def test_gaussian_sensor_noise_changes_only_its_sensor_and_leaves_the_uniform_stream_alone() -> (
    None
):
    runs = {}
    for name, faults in (("clean", Faults()), ("noisy", Faults(noise_std=((2, 50.0),)))):
        sim = Simulator(OFFICE, rng=np.random.default_rng(3), faults=faults, block_ticks=9)
        sim.reset(start_pose())
        runs[name] = np.array(wander(sim, 150))
    clean, noisy = runs["clean"], runs["noisy"]
    sensor_2 = 3 + 2  # columns: x, y, theta, then the 8 readings
    others = [c for c in range(clean.shape[1]) if c != sensor_2]
    np.testing.assert_array_equal(noisy[:, others], clean[:, others])
    assert np.mean(noisy[:, sensor_2] != clean[:, sensor_2]) > 0.5


def test_place_moves_only_the_named_robots_and_bump_count_sums_the_bumps() -> None:
    starts = np.array([start_pose(s, seed=s) for s in (5, 6, 7)])
    batch = BatchSimulator(OFFICE, 3, rng=np.random.default_rng(2), noise=False)
    batch.reset(starts)
    bumps = 0
    for _ in range(60):  # straight ahead: some robots meet a wall
        bumps += int(batch.step(np.full(3, 10), np.full(3, 10)).bumps.sum())
    assert bumps > 0 and batch.bump_count == bumps
    final = batch.run(np.full((40, 3), 10), np.full((40, 3), 10))
    assert batch.bump_count >= bumps + int(final.bumps.sum())
    before = batch.poses
    new_pose = start_pose(40, seed=1)
    placed = batch.place(np.array([1]), np.array([new_pose]))
    alone = Simulator(OFFICE, rng=np.random.default_rng(0), noise=False).reset(new_pose)
    assert tuple(placed.poses[1]) == alone.pose
    np.testing.assert_array_equal(placed.readings[1], alone.readings)
    np.testing.assert_array_equal(placed.poses[[0, 2]], before[[0, 2]])
    with pytest.raises(InputError):
        batch.place(np.array([3]), np.array([new_pose]))
    with pytest.raises(InputError):
        batch.place(np.array([0]), np.array([[1.0, 1.0, 0.0]]))  # overlaps the arena's edge


def test_a_refused_place_names_the_problem_and_changes_no_robot() -> None:
    starts = np.array([start_pose(s, seed=s) for s in (5, 6, 7)])
    batch = BatchSimulator(OFFICE, 3, rng=np.random.default_rng(2))
    batch.reset(starts)
    batch.run(np.full((30, 3), 10), np.full((30, 3), 8))
    before = batch._states.copy()
    good = start_pose(40, seed=1)
    cases = {
        "indices": (np.array([0, 5]), np.array([good, good])),
        "finite": (np.array([0, 1]), np.array([good, [good[0], good[1], np.inf]])),
        "overlaps": (np.array([2, 0]), np.array([good, [1.0, 1.0, 0.0]])),
    }
    for words, (robots, poses) in cases.items():
        with pytest.raises(InputError, match=words):
            batch.place(robots, poses)
        np.testing.assert_array_equal(batch._states, before)
    placed = batch.place(np.array([2, 0]), np.array([good, good]))
    assert tuple(placed.poses[0]) == tuple(placed.poses[2]) == tuple(good)
    np.testing.assert_array_equal(placed.poses[1], before[1, :3])
