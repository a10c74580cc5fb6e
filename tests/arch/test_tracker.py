"""The belief tracker: a 3-state update checked by hand, the reward rule, compiled == NumPy."""

from __future__ import annotations

import numpy as np
import pytest

from twolayer.arch.config import TrackerConfig
from twolayer.arch.reference import tracker_step
from twolayer.arch.tracker import (
    EventModel,
    Tracker,
    expected_next,
    reward_of,
    sparse_events,
    tracker_arrays,
    tracker_step_nb,
)
from twolayer.errors import InputError

EXACT = TrackerConfig(rule="change", dwell_scale=1.0, obs_mix=0.0)


def _ring_model() -> EventModel:
    """3 states in a ring under action 0 (0 → 1 → 2 → 0), dwell 2 ticks (hazard 1/2).

    Pseudo-sensor 0 reads 1 with probability 0.8, 0.2, 0.5 in states 0, 1, 2; the other three
    are uninformative (0.5 everywhere). Action 1 stays put (dwell huge).
    """
    T = np.zeros((2, 3, 3))
    T[0] = [[0, 1, 0], [0, 0, 1], [1, 0, 0]]
    T[1] = [[0.1, 0.6, 0.3], [0.1, 0.1, 0.8], [0.5, 0.4, 0.1]]
    dwell = np.array([[2.0, 2.0, 2.0], [1e12, 1e12, 1e12]])
    p = np.full((4, 3), 0.5)
    p[0] = (0.8, 0.2, 0.5)
    return EventModel(T=T, dwell=dwell, sensor_p=p, goal=2)


def _readings(bit0: int) -> np.ndarray:
    r = np.zeros(8)
    r[0] = 1000.0 * bit0
    return r


def test_three_state_update_matches_the_hand_computation() -> None:
    tracker = Tracker(_ring_model(), EXACT)
    tracker.reset(np.array([1.0, 0.0, 0.0]))
    # tick 1: predict (1−½)·(1, 0, 0) + ½·(0, 1, 0) = (½, ½, 0); observe bit0 = 1:
    # × (0.8, 0.2, 0.5) → (0.4, 0.1, 0) → (0.8, 0.2, 0)
    step = tracker.update(0, _readings(1))
    assert step.belief == pytest.approx([0.8, 0.2, 0.0])
    assert step.most_likely == 0 and step.reward == 0
    # tick 2: predict ½·(0.8, 0.2, 0) + ½·(0, 0.8, 0.2) = (0.4, 0.5, 0.1); the observation
    # changed to bit0 = 0: × (0.2, 0.8, 0.5) → (0.08, 0.4, 0.05) / 0.53
    step = tracker.update(0, _readings(0))
    assert step.belief == pytest.approx(np.array([0.08, 0.4, 0.05]) / 0.53)
    # the most-likely state moved 0 → 1, the expected next state of 0 under action 0: +1
    assert step.most_likely == 1 and step.reward == 1
    # tick 3: the same observation is not multiplied in again under the "change" rule:
    b = np.array([0.08, 0.4, 0.05]) / 0.53
    pred = 0.5 * b + 0.5 * np.roll(b, 1)
    step = tracker.update(0, _readings(0))
    assert step.belief == pytest.approx(pred / pred.sum())


def test_every_rule_multiplies_a_repeated_observation_again() -> None:
    config = TrackerConfig(rule="every", dwell_scale=1.0)
    tracker = Tracker(_ring_model(), config)
    tracker.reset(np.array([0.5, 0.5, 0.0]))
    first = tracker.update(1, _readings(1)).belief  # action 1: (almost) no motion
    second = tracker.update(1, _readings(1)).belief
    assert first == pytest.approx([0.8, 0.2, 0.0], abs=1e-9)
    assert second == pytest.approx([0.64 / 0.68, 0.04 / 0.68, 0.0], abs=1e-9)


def test_event_rule_remultiplies_once_an_event_is_expected() -> None:
    config = TrackerConfig(rule="event", event_mass=0.9, dwell_scale=1.0)
    model = _ring_model()
    tracker = Tracker(model, config)
    tracker.reset(np.array([1.0, 0.0, 0.0]), _readings(1))
    ts_events = []
    for _ in range(2):  # ½ expected events per tick: the second tick reaches 0.9
        tracker.update(0, _readings(1))
        ts_events.append(float(tracker._ts[1]))
    assert ts_events[0] == pytest.approx(0.5)
    assert ts_events[1] == 0.0  # reset by the multiplication


def test_a_jump_to_an_unexpected_state_is_punished() -> None:
    tracker = Tracker(_ring_model(), EXACT)
    tracker.reset(np.array([0.5, 0.0, 0.5]))
    assert tracker.most_likely == 0
    # action 1 barely moves; bit0 = 0 favours state 2 over 0 (0.5 vs 0.2)
    step = tracker.update(1, _readings(0))
    assert step.most_likely == 2
    assert step.reward == -1  # the expected next state of 0 under action 1 is 1


def test_reward_rule() -> None:
    expected = np.array([[1, 2, 0]])
    assert reward_of(expected, 0, 0, 0) == 0
    assert reward_of(expected, 0, 0, 1) == 1
    assert reward_of(expected, 0, 0, 2) == -1
    assert reward_of(expected, 0, 2, 0) == 1


def test_expected_next_state_ignores_staying_put() -> None:
    T = np.array([[[0.7, 0.1, 0.2], [0.0, 1.0, 0.0], [0.4, 0.4, 0.2]]])
    assert expected_next(T, 0, 0) == 2
    assert expected_next(T, 0, 1) == 0  # all zero off the diagonal: the lowest index
    assert expected_next(T, 0, 2) == 0
    model = EventModel(T=T, dwell=np.ones((1, 3)), sensor_p=np.full((4, 3), 0.5), goal=0)
    assert model.expected.tolist() == [[2, 0, 0]]


@pytest.mark.parametrize("prune", [0.0, 1e-4])
@pytest.mark.parametrize("rule", ["every", "change", "event"])
def test_compiled_tick_equals_the_numpy_reference(rule: str, prune: float) -> None:
    rng = np.random.default_rng(0)
    n_s = 12
    T = rng.dirichlet(np.full(n_s, 0.3), size=(3, n_s))
    dwell = rng.uniform(1, 30, size=(3, n_s))
    p = rng.uniform(0.01, 0.99, size=(4, n_s))
    model = EventModel(T=T, dwell=dwell, sensor_p=p, goal=3)
    config = TrackerConfig(
        rule=rule, event_mass=0.7, dwell_scale=1.5, obs_mix=0.1, obs_weight=0.5, prune=prune
    )
    hazard, lik = tracker_arrays(model, config)
    b_ref = rng.dirichlet(np.ones(n_s))
    b_nb = b_ref.copy()
    ts_ref = np.array([-1.0, 0.0, float(np.argmax(b_ref)), 0.0])
    ts_nb = ts_ref.copy()
    scratch = np.empty(n_s)
    for _ in range(300):
        a, o = int(rng.integers(3)), int(rng.integers(16)) if rng.random() < 0.3 else 5
        b_ref, r_ref = tracker_step(b_ref, model, a, o, config, ts_ref)
        r_nb = tracker_step_nb(
            b_nb, scratch, model.T, hazard, lik, model.expected, a, o,
            config.rule_code, config.event_mass, config.prune, ts_nb, *sparse_events(model.T),
        )  # fmt: skip
        assert r_nb == r_ref
        assert np.allclose(b_nb, b_ref, rtol=1e-9, atol=1e-12)
        assert np.allclose(ts_nb, ts_ref)


def test_dwell_scale_slows_the_predicted_events() -> None:
    model = _ring_model()
    fast = Tracker(model, TrackerConfig(rule="change", dwell_scale=1.0))
    slow = Tracker(model, TrackerConfig(rule="change", dwell_scale=2.0))
    for t in (fast, slow):
        t.reset(np.array([1.0, 0.0, 0.0]))
    assert fast.update(0, _readings(1)).belief[0] < slow.update(0, _readings(1)).belief[0]


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("T", np.full((1, 2, 2), 0.4), r"T\[0, 0\] sums to"),
        ("dwell", np.array([[1.0, 0.0]]), r"dwell\[0, 1\]"),
        ("sensor_p", np.full((4, 2), 1.5), r"sensor_p\[0, 0\]"),
        ("goal", 5, "goal"),
    ],
)
def test_inconsistent_event_models_are_input_errors_naming_the_entry(field, value, match) -> None:
    kwargs = {
        "T": np.full((1, 2, 2), 0.5),
        "dwell": np.ones((1, 2)),
        "sensor_p": np.full((4, 2), 0.5),
        "goal": 0,
    }
    kwargs[field] = value
    with pytest.raises(InputError, match=match):
        EventModel(**kwargs)


def test_tempered_likelihood_is_the_mixed_likelihood_to_the_power_kappa() -> None:
    model = _ring_model()
    _, plain = tracker_arrays(model, TrackerConfig(obs_mix=0.2))
    _, tempered = tracker_arrays(model, TrackerConfig(obs_mix=0.2, obs_weight=0.25))
    assert np.allclose(tempered, plain**0.25)
    assert np.allclose(plain, 0.8 * model.likelihood + 0.2 / 16)


def test_a_joint_observation_model_replaces_the_product_of_the_sensors() -> None:
    base = _ring_model()
    joint = np.full((16, 3), 0.5 / 15)
    joint[0] = 0.5  # observation 0 has probability 0.5 in every state
    joint[1, 1] = 0.5 - 14 * 0.5 / 15  # state 1 puts the rest on observation 1
    joint[2, 1] = 0.5 / 15 - 0.5 / 15
    joint[:, 1] /= joint[:, 1].sum()
    model = EventModel(T=base.T, dwell=base.dwell, sensor_p=base.sensor_p, goal=2, joint=joint)
    assert np.array_equal(model.likelihood, joint)
    tracker = Tracker(model, EXACT)
    tracker.reset(np.full(3, 1 / 3), _readings(1))  # observation 1
    assert tracker.most_likely == 1


def test_a_joint_model_whose_column_does_not_sum_to_one_is_rejected() -> None:
    base = _ring_model()
    with pytest.raises(InputError, match=r"joint\[:, 0\] sums to"):
        EventModel(T=base.T, dwell=base.dwell, sensor_p=base.sensor_p, goal=2,
                   joint=np.full((16, 3), 0.1))  # fmt: skip
