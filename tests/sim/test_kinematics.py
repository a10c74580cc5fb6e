"""Motors and kinematics of the simulated Khepera (docs/simulator.md): noise-free geometry by hand,
noise factors within their stated ranges, clipping and the acceleration limit."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from twolayer.sim.simulator import Simulator
from twolayer.sim.world import World


@functools.cache
def open_world(size_mm: float = 2000.0) -> World:
    """An empty square arena (only its edge is an obstacle); a World is immutable, so shared."""
    n = int(size_mm / 2.0)
    return World(
        grid=np.zeros((n, n), np.uint8),
        resolution_mm=2.0,
        width_mm=size_mm,
        height_mm=size_mm,
        x0_mm=0.0,
        y0_mm=0.0,
        cell_mm=size_mm / 4,
        rows=4,
        cols=4,
        goal_state=0,
    )


def test_full_speed_for_100_ticks_moves_500_mm_straight() -> None:
    sim = Simulator(open_world(), rng=np.random.default_rng(0), noise=False)
    sim.reset((200.0, 1000.0, 0.0))
    for _ in range(100):
        result = sim.step(10, 10)
    x, y, theta = result.pose
    assert x == pytest.approx(700.0, abs=1.0)
    assert y == pytest.approx(1000.0, abs=1e-9)
    assert theta == 0.0
    assert not result.bump


@pytest.mark.parametrize(("left", "right", "turn"), [(10, -10, -0.2), (-10, 10, 0.2)])
def test_spin_at_full_speed_turns_0_2_rad_per_tick_on_the_spot(
    left: int, right: int, turn: float
) -> None:
    sim = Simulator(open_world(), rng=np.random.default_rng(0), noise=False)
    sim.reset((1000.0, 1000.0, 0.5))
    headings = [sim.step(left, right).pose[2] for _ in range(5)]
    assert np.diff([0.5, *headings]) == pytest.approx(turn, abs=1e-12)
    assert sim.pose[:2] == (1000.0, 1000.0)


def test_a_tick_is_half_turn_then_move_then_half_turn() -> None:
    # L = 3, R = 7: half-turn (7 − 3)/200 = 0.02 rad, move (3 + 7)/4 = 2.5 mm along the
    # heading after the first half-turn, then the second half-turn.
    sim = Simulator(open_world(), rng=np.random.default_rng(0), noise=False)
    sim.reset((1000.0, 1000.0, 1.0))
    x, y, theta = sim.step(3, 7).pose
    assert x == pytest.approx(1000.0 + 2.5 * math.cos(1.02), abs=1e-12)
    assert y == pytest.approx(1000.0 + 2.5 * math.sin(1.02), abs=1e-12)
    assert theta == pytest.approx(1.04, abs=1e-12)


def test_commands_beyond_ten_are_clipped_to_ten() -> None:
    a = Simulator(open_world(), rng=np.random.default_rng(0), noise=False)
    b = Simulator(open_world(), rng=np.random.default_rng(0), noise=False)
    a.reset((1000.0, 1000.0, 0.0))
    b.reset((1000.0, 1000.0, 0.0))
    assert a.step(50, -99).pose == b.step(10, -10).pose
    assert a.wheel_speeds == (10, -10)


def test_acceleration_limit_ramps_each_wheel_by_at_most_the_limit_per_tick() -> None:
    sim = Simulator(open_world(), rng=np.random.default_rng(0), noise=False, accel_limit=2)
    sim.reset((1000.0, 1000.0, 0.0))
    speeds = []
    for _ in range(6):
        sim.step(10, 10)
        speeds.append(sim.wheel_speeds)
    assert speeds == [(2, 2), (4, 4), (6, 6), (8, 8), (10, 10), (10, 10)]
    # (2 + 4 + 6 + 8 + 10 + 10) speed units × 0.5 mm
    assert sim.pose[0] == pytest.approx(1000.0 + 20.0, abs=1e-9)
    sim.step(-10, -10)
    assert sim.wheel_speeds == (8, 8)


def test_heading_stays_in_minus_pi_to_pi() -> None:
    sim = Simulator(open_world(), rng=np.random.default_rng(3))
    sim.reset((1000.0, 1000.0, 3.0))
    for _ in range(200):
        theta = sim.step(-10, 10).pose[2]
        assert -math.pi < theta <= math.pi


def test_motor_noise_factors_lie_in_their_ranges_and_average_one() -> None:
    sim = Simulator(open_world(), rng=np.random.default_rng(11))
    theta0 = math.pi / 4
    sim.reset((200.0, 200.0, theta0))
    poses = np.array([sim.pose] + [sim.step(10, 10).pose for _ in range(400)])
    assert np.all(poses[:, 2] == theta0)  # R − L = 0: no turn, whatever the factor
    fx = np.diff(poses[:, 0]) / (5.0 * math.cos(theta0))
    fy = np.diff(poses[:, 1]) / (5.0 * math.sin(theta0))
    for f in (fx, fy):
        assert f.min() >= 0.9 - 1e-12
        assert f.max() < 1.1
        assert f.min() < 0.91 and f.max() > 1.09  # the noise does act
        assert abs(f.mean() - 1.0) < 0.01
    assert np.corrcoef(fx, fy)[0, 1] < 0.2  # independent draws for x and y

    sim.reset((1000.0, 1000.0, 0.0))
    headings = np.unwrap([sim.pose[2]] + [sim.step(-10, 10).pose[2] for _ in range(400)])
    turn = np.diff(headings) / 0.2
    assert turn.min() >= 0.95 - 1e-12
    assert turn.max() < 1.05
    assert abs(turn.mean() - 1.0) < 0.01
