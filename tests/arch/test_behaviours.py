"""Hand-coded behaviours: the rules, compiled == Python, and what they do in the simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twolayer.arch.behaviour_run import run_behaviour
from twolayer.arch.behaviours import Behaviour, HandCodedConfig, hand_command, hand_command_nb
from twolayer.errors import InputError
from twolayer.sim import load_map


@pytest.fixture(scope="module")
def world():
    return load_map("default")


def test_turns_spin_on_the_spot_in_their_direction() -> None:
    config = HandCodedConfig(turn_speed=3)
    readings = np.zeros(8)
    assert hand_command(Behaviour.LEFT, readings, config) == (-3, 3)
    assert hand_command(Behaviour.RIGHT, readings, config) == (3, -3)


def test_forward_drives_straight_when_nothing_is_close() -> None:
    config = HandCodedConfig(speed=7, centring=0.0)
    assert hand_command(Behaviour.FORWARD, np.full(8, 200.0), config) == (7, 7)


def test_bump_reaction_spins_away_from_the_nearer_side() -> None:
    config = HandCodedConfig(bump_threshold=900.0, bump_turn_speed=5)
    left_obstacle = np.array([300.0, 950.0, 400.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    right_obstacle = left_obstacle[[5, 4, 3, 2, 1, 0, 6, 7]]
    assert hand_command(Behaviour.FORWARD, left_obstacle, config) == (5, -5)  # turn right
    assert hand_command(Behaviour.FORWARD, right_obstacle, config) == (-5, 5)  # turn left


def test_centring_steers_away_from_the_nearer_side_wall() -> None:
    config = HandCodedConfig(speed=8, centring=1.0)
    readings = np.zeros(8)
    readings[0] = 600.0  # a wall close on the left
    left, right = hand_command(Behaviour.FORWARD, readings, config)
    assert left > right


def test_compiled_behaviours_equal_the_python_ones() -> None:
    rng = np.random.default_rng(0)
    configs = [
        HandCodedConfig(),
        HandCodedConfig(speed=10, centring=0.7, bump_threshold=500.0, bump_sensors=(0, 5)),
        HandCodedConfig(quarter_turns=True, turn_speed=10, align=0.6, bump_turn_speed=0),
        HandCodedConfig(hold=1.0, bump_turn_speed=0, square=100.0, centring=0.3),
    ]
    for config in configs:
        params = config.pack()
        for _ in range(300):
            readings = rng.uniform(0, 1023, size=8) * rng.integers(0, 2, size=8)
            age = int(rng.integers(0, 12))
            turned = int(rng.integers(-60, 61))
            for b in Behaviour:
                assert hand_command(b, readings, config, age, turned) == hand_command_nb(
                    int(b), readings, params, age, turned
                )


def test_quarter_turn_schedule_rotates_a_quarter_turn_nominally() -> None:
    # a spin at ±t turns t / 50 rad per tick (docs/simulator.md, Motors)
    for t in (4, 7, 10):
        config = HandCodedConfig(turn_speed=t, quarter_turns=True)
        full, last = config.turn_schedule
        total = sum(
            hand_command(Behaviour.LEFT, np.zeros(8), config, k)[1] / 50.0
            for k in range(config.turn_ticks)
        )
        assert abs(total - math.pi / 2) <= 0.5 / 50.0
        assert config.turn_ticks == full + (last > 0)
    assert HandCodedConfig().turn_ticks == 0


def test_a_bump_speed_of_zero_stops_in_front_of_an_obstacle() -> None:
    config = HandCodedConfig(bump_turn_speed=0)
    readings = np.array([0.0, 0.0, 950.0, 950.0, 0.0, 0.0, 0.0, 0.0])
    assert hand_command(Behaviour.FORWARD, readings, config) == (0, 0)


def test_alignment_steers_away_from_a_wall_seen_by_a_diagonal_sensor() -> None:
    config = HandCodedConfig(centring=0.0, align=1.0)
    readings = np.zeros(8)
    readings[4] = 500.0  # a wall ahead on the right
    left, right = hand_command(Behaviour.FORWARD, readings, config)
    assert left < right


def test_a_quarter_turn_run_lasts_its_schedule_and_ends_one_heading_over(world) -> None:
    config = HandCodedConfig(turn_speed=10, quarter_turns=True)
    x, y = world.cell_centre(9)
    for seed in range(3):
        run = run_behaviour(
            world, None, Behaviour.RIGHT, config, None, (x, y, math.pi / 2), 200,
            np.random.default_rng(seed),
        )  # fmt: skip
        assert run.ticks == config.turn_ticks and not run.timed_out
        assert run.start_state == 4 * 9 + 0 and run.end_state == 4 * 9 + 1
        assert run.bits.shape == (1, 4) and run.states.tolist() == [run.end_state]


def test_unknown_behaviour_is_an_input_error() -> None:
    with pytest.raises(InputError):
        hand_command(3, np.zeros(8))


def test_a_left_turn_run_ends_one_heading_to_the_left(world) -> None:
    # position 9 (open corridor cell), facing north; the state changes when the orientation
    # crosses north-west (+45° from north), i.e. after about 45° of turning
    config = HandCodedConfig(turn_speed=4)
    x, y = world.cell_centre(9)
    run = run_behaviour(
        world,
        None,
        Behaviour.LEFT,
        config,
        None,
        (x, y, math.pi / 2),
        200,
        np.random.default_rng(1),
    )
    assert not run.timed_out
    assert run.start_state == 4 * 9 + 0 and run.end_state == 4 * 9 + 3
    # nominal 0.08 rad per tick (±5 % noise): 45° takes about 10 ticks
    assert 8 <= run.ticks <= 12
    # the turn goes on past the change; those ticks' bits are kept too
    assert run.bits.shape == (run.ticks + config.turn_overshoot, 4)
    assert run.states[run.ticks - 1] == run.end_state


def test_forward_along_the_corridor_enters_the_next_cell(world) -> None:
    x, y = world.cell_centre(9)
    run = run_behaviour(
        world,
        None,
        Behaviour.FORWARD,
        HandCodedConfig(),
        None,
        (x, y, 0.0),
        400,
        np.random.default_rng(2),
    )
    assert run.end_state == 4 * 10 + 1  # position 10, still facing east


def test_forward_into_a_wall_turns_instead_of_passing_it(world) -> None:
    # position 13 facing south: the arena's south wall is 70 mm ahead
    x, y = world.cell_centre(13)
    ends = []
    for seed in range(5):
        run = run_behaviour(
            world,
            None,
            Behaviour.FORWARD,
            HandCodedConfig(),
            None,
            (x, y, -math.pi / 2),
            400,
            np.random.default_rng(seed),
        )
        ends.append(run.end_state)
    assert all(e // 4 == 13 and e % 4 in (1, 3) for e in ends)
