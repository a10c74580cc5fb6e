"""Counts → event model → planning POMDP, and the model files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from twolayer.arch.collect import RunData
from twolayer.arch.estimate import (
    EstimateConfig,
    estimate,
    joint_observations,
    load_model,
    mdp_values,
    planning_pomdp,
    save_model,
    state_names,
)
from twolayer.errors import InputError
from twolayer.pomdp.io import read_pomdp

CODER = {"pairs": ((0, 1), (2, 3), (4, 5), (6, 7)), "combine": "max", "threshold": 300.0}


def _data(rows: list[tuple[int, int, int, int, bool]], n_states: int = 4) -> RunData:
    arr = np.array([r[:4] for r in rows], dtype=np.int64)
    rng = np.random.default_rng(5)
    ticks = rng.integers(20, 40, n_states)
    ones = np.stack([rng.integers(0, t + 1, 4) for t in ticks])
    return RunData(
        action=arr[:, 0],
        start=arr[:, 1],
        end=arr[:, 2],
        ticks=arr[:, 3],
        timed_out=np.array([r[4] for r in rows]),
        bit_ones=ones.astype(np.int64),
        bit_ticks=ticks.astype(np.int64),
        n_states=n_states,
        timeout=100,
    )


def _ring_rows(trials: int = 5) -> list[tuple[int, int, int, int, bool]]:
    """Four states in a ring: forward s → s+1 in 10 ticks, left and right time out."""
    rows = []
    for s in range(4):
        for _ in range(trials):
            rows.append((0, s, (s + 1) % 4, 10, False))
            rows.append((1, s, s, 100, True))
            rows.append((2, s, (s + 3) % 4, 4, False))
    return rows


def test_transitions_are_smoothed_counts_with_the_stated_prior() -> None:
    cfg = EstimateConfig(transition_prior=0.4)
    model = estimate(_data(_ring_rows(trials=5)), goal=3, config=cfg)
    T = model.event_T
    # five runs 0 -> 1 under forward, prior 0.4 spread over 4 successors
    assert T[0, 0, 1] == pytest.approx((5 + 0.1) / 5.4)
    assert T[0, 0, 2] == pytest.approx(0.1 / 5.4)
    # timeouts count as staying
    assert T[1, 2, 2] == pytest.approx((5 + 0.1) / 5.4)
    assert np.all(T > 0)
    np.testing.assert_allclose(T.sum(axis=2), 1.0)


def test_dwell_is_mean_run_length_shrunk_towards_the_action_mean() -> None:
    rows = [(0, 0, 1, 10, False), (0, 0, 1, 30, False), (0, 1, 2, 50, False)]
    model = estimate(_data(rows), goal=3, config=EstimateConfig(dwell_prior=1.0))
    mean_forward = (10 + 30 + 50) / 3
    assert model.dwell[0, 0] == pytest.approx((40 + mean_forward) / 3)
    assert model.dwell[0, 1] == pytest.approx((50 + mean_forward) / 2)
    # no data for state 2: the action's mean
    assert model.dwell[0, 2] == pytest.approx(mean_forward)
    # no data at all for an action: the collection timeout
    assert model.dwell[1, 0] == pytest.approx(100.0)


def test_sensor_probabilities_are_laplace_smoothed_and_joint_is_their_product() -> None:
    data = _data(_ring_rows())
    model = estimate(data, goal=3, config=EstimateConfig(sensor_prior=1.0))
    expected = (data.bit_ones + 1.0) / (data.bit_ticks[:, None] + 2.0)
    np.testing.assert_allclose(model.sensor_p, expected.T)
    O = joint_observations(model.sensor_p)
    np.testing.assert_allclose(O.sum(axis=1), 1.0)
    p = model.sensor_p[:, 2]
    # observation 0b0101: left and right on, front and back off
    assert O[2, 5] == pytest.approx(p[0] * (1 - p[1]) * p[2] * (1 - p[3]))


def test_planning_pomdp_has_absorbing_goal_and_the_contract_rewards() -> None:
    model = estimate(_data(_ring_rows()), goal=3, config=EstimateConfig(shaping=False))
    m = model.pomdp
    T = np.asarray(m.T)
    goal = 3
    np.testing.assert_array_equal(T[:, goal, goal], 1.0)
    for a in range(3):
        for s in range(3):
            assert m.R[a, s] == pytest.approx(-1.0 + 10.0 * T[a, s, goal])
    np.testing.assert_array_equal(m.R[:, goal], 0.0)
    assert m.discount == 0.95
    assert m.start[goal] == 0.0
    np.testing.assert_allclose(m.start[:3], 1 / 3)
    # the tracker's model keeps the goal's own transitions
    assert model.event_T[0, goal, goal] < 0.5
    # the same observation model for every action
    O = np.asarray(m.O)
    np.testing.assert_array_equal(O[0], O[2])


def test_reward_and_discount_are_configuration() -> None:
    T = np.full((3, 4, 4), 0.25)
    cfg = EstimateConfig(goal_reward=4.0, step_cost=0.5, discount=0.9, shaping=False)
    m = planning_pomdp(T, np.full((4, 4), 0.5), 1, cfg)
    assert m.discount == 0.9
    assert m.R[0, 0] == pytest.approx(-0.5 + 4.0 * 0.25)


def test_shaping_adds_the_mdp_potential_and_keeps_the_optimal_policy() -> None:
    rng = np.random.default_rng(4)
    T = rng.dirichlet(np.full(6, 0.3), size=(3, 6))
    sensor_p = rng.uniform(0.1, 0.9, size=(4, 6))
    plain = planning_pomdp(T, sensor_p, 2, EstimateConfig(shaping=False))
    shaped = planning_pomdp(T, sensor_p, 2, EstimateConfig(shaping=True))
    Tg = np.asarray(plain.T)
    phi = mdp_values(Tg, plain.R, 0.95)
    # phi is the fixed point of the Bellman optimality operator
    np.testing.assert_allclose(phi, (plain.R + 0.95 * Tg @ phi).max(axis=0), atol=1e-8)
    assert phi[2] == pytest.approx(0.0)
    np.testing.assert_allclose(shaped.R, plain.R + 0.95 * Tg @ phi - phi[None, :], atol=1e-12)
    # the shaped MDP's optimal values are 0 (v* − phi) and its greedy actions are the same
    q_plain = plain.R + 0.95 * Tg @ phi
    v_shaped = mdp_values(np.asarray(shaped.T), shaped.R, 0.95)
    np.testing.assert_allclose(v_shaped, 0.0, atol=1e-7)
    q_shaped = shaped.R + 0.95 * np.asarray(shaped.T) @ v_shaped
    np.testing.assert_array_equal(q_plain.argmax(axis=0), q_shaped.argmax(axis=0))


def test_model_files_round_trip(tmp_path: Path) -> None:
    model = estimate(_data(_ring_rows()), goal=2, coder=CODER)
    save_model(model, tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dwell.npz", "model.POMDP"]
    back = load_model(tmp_path)
    np.testing.assert_allclose(np.asarray(back.pomdp.T), np.asarray(model.pomdp.T))
    np.testing.assert_allclose(np.asarray(back.pomdp.O), np.asarray(model.pomdp.O))
    np.testing.assert_allclose(back.pomdp.R, model.pomdp.R)
    np.testing.assert_allclose(back.event_T, model.event_T)
    np.testing.assert_allclose(back.dwell, model.dwell)
    np.testing.assert_allclose(back.sensor_p, model.sensor_p)
    np.testing.assert_array_equal(back.counts, model.counts)
    assert back.goal == 2
    assert back.coder == CODER
    assert back.pomdp.states == state_names(4)
    # the .POMDP is an ordinary Cassandra file
    assert read_pomdp(tmp_path / "model.POMDP").actions == ("forward", "left", "right")


def test_state_names_spell_position_and_heading() -> None:
    assert state_names(64)[13] == "p3E"
    assert state_names(64)[0] == "p0N"


def test_a_dwell_file_that_does_not_fit_the_model_is_refused(tmp_path: Path) -> None:
    save_model(estimate(_data(_ring_rows()), goal=2, coder=CODER), tmp_path)
    with np.load(tmp_path / "dwell.npz") as z:
        arrays = dict(z)
    arrays["dwell"] = np.ones((3, 5))
    np.savez(tmp_path / "dwell.npz", **arrays)
    with pytest.raises(InputError, match=r"dwell\.npz.*dwell has shape \(3, 5\)"):
        load_model(tmp_path)


def test_a_damaged_dwell_archive_names_the_file(tmp_path: Path) -> None:
    save_model(estimate(_data(_ring_rows()), goal=2, coder=CODER), tmp_path)
    np.savez(tmp_path / "dwell.npz", dwell=np.ones((3, 4)))
    with pytest.raises(InputError, match=r"dwell\.npz: not a dwell-time archive"):
        load_model(tmp_path)


def test_a_goal_outside_the_states_is_refused() -> None:
    with pytest.raises(InputError, match="goal state 9"):
        estimate(_data(_ring_rows()), goal=9)
