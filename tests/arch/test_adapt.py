"""The top layer's re-estimation: the collection's counts pooled with the tracker's events,
and the adapter's schedule."""

from __future__ import annotations

import numpy as np
import pytest

from twolayer.arch.adapt import AdaptConfig, EventCounts, ModelAdapter, reestimate
from twolayer.arch.collect import RunData
from twolayer.arch.estimate import EstimateConfig, estimate
from twolayer.arch.plan import PlanConfig
from twolayer.errors import InputError

N_S = 4


def _model(config: EstimateConfig):
    """Four states in a ring: forward s → s+1 in 10 ticks, left times out, right s → s−1."""
    rows = []
    for s in range(N_S):
        for _ in range(5):
            rows += [(0, s, (s + 1) % N_S, 10, False), (1, s, s, 100, True)]
            rows += [(2, s, (s + 3) % N_S, 4, False)]
    arr = np.array([r[:4] for r in rows], dtype=np.int64)
    data = RunData(
        action=arr[:, 0],
        start=arr[:, 1],
        end=arr[:, 2],
        ticks=arr[:, 3],
        timed_out=np.array([r[4] for r in rows]),
        bit_ones=np.full((N_S, 4), 3, dtype=np.int64),
        bit_ticks=np.full(N_S, 10, dtype=np.int64),
        n_states=N_S,
        timeout=100,
    )
    return estimate(data, goal=3, config=config)


def test_without_events_the_model_is_the_collections() -> None:
    cfg = EstimateConfig()
    model = _model(cfg)
    again = reestimate(model, EventCounts.zeros(3, N_S), cfg)
    np.testing.assert_allclose(again.event_T, model.event_T)
    np.testing.assert_allclose(again.dwell, model.dwell)
    np.testing.assert_allclose(again.pomdp.R, model.pomdp.R)
    np.testing.assert_array_equal(again.sensor_p, model.sensor_p)


def test_events_are_pooled_with_the_collections_counts() -> None:
    cfg = EstimateConfig(transition_prior=0.4, dwell_prior=1.0)
    model = _model(cfg)
    events = EventCounts.zeros(3, N_S)
    # forward from state 1 now ends in state 0 fifteen times, after 30 ticks each
    events.counts[0, 1, 0] = 15
    events.runs[0, 1] = 15
    events.ticks[0, 1] = 15 * 30
    new = reestimate(model, events, cfg)
    # five collected runs 1 -> 2 and fifteen tracked 1 -> 0, prior 0.4 over four successors
    np.testing.assert_allclose(new.event_T[0, 1], np.array([15.1, 0.1, 5.1, 0.1]) / 20.4)
    assert new.event_model().expected[0, 1] == 0
    assert model.event_model().expected[0, 1] == 2
    # the dwell: (5·10 + 15·30 + κ·mean) / (20 + κ), the action's mean over all its runs
    mean = (4 * 5 * 10 + 15 * 30) / (4 * 5 + 15)
    assert new.dwell[0, 1] == pytest.approx((50 + 450 + mean) / 21)
    # the other rows keep their counts
    np.testing.assert_allclose(new.event_T[0, 2], model.event_T[0, 2])
    np.testing.assert_array_equal(new.counts[0, 1], [15, 0, 5, 0])
    # the planning POMDP is built from the new transitions (absorbing goal as before)
    assert new.pomdp.T[0, 1, 0] == pytest.approx(new.event_T[0, 1, 0])
    np.testing.assert_allclose(new.pomdp.T[:, 3, 3], 1.0)


def test_counts_of_another_shape_are_refused() -> None:
    model = _model(EstimateConfig())
    with pytest.raises(InputError, match="event counts"):
        reestimate(model, EventCounts.zeros(3, N_S + 1), EstimateConfig())
    with pytest.raises(InputError, match="do not fit"):
        EventCounts(np.zeros((3, 4, 4)), np.zeros((3, 4)), np.zeros((3, 5)))
    with pytest.raises(InputError, match="support"):
        EventCounts.zeros(3, 4, np.ones((3, 4, 5), dtype=bool))


def test_the_adapter_needs_the_collections_counts() -> None:
    import dataclasses

    model = _model(EstimateConfig())
    bare = dataclasses.replace(model, counts=np.zeros_like(model.counts))
    with pytest.raises(InputError, match="transition counts"):
        ModelAdapter(bare, EstimateConfig(), PlanConfig(), every=2)


def test_the_adapter_re_plans_every_k_trials_from_the_pooled_counts() -> None:
    cfg = EstimateConfig()
    model = _model(cfg)
    adapter = ModelAdapter(model, cfg, PlanConfig(solver="qmdp"), every=5)
    assert [k for k in range(16) if adapter.due(k)] == [5, 10, 15]
    events = adapter.fresh_counts()
    assert events.shape == (3, N_S) and events.events == 0 and events.n_dropped == 0
    # only what the collection saw is counted: forward 1 -> 2, not 1 -> 0
    np.testing.assert_array_equal(events.support, model.counts > 0)
    assert events.support[0, 1, 2] and not events.support[0, 1, 0]
    events.counts[0, 1, 0] = 15
    events.runs[0, 1] = 15
    events.ticks[0, 1] = 450
    new, policy = adapter.replan(events)
    assert policy.n_states == N_S
    np.testing.assert_allclose(new.event_T, reestimate(model, events, cfg).event_T)


def test_adapt_config_checks_its_period() -> None:
    assert not AdaptConfig().on
    assert AdaptConfig(every=3).on
    for bad in (-1, 1.5):
        with pytest.raises(InputError, match="every"):
            AdaptConfig(every=bad)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="every"):
        ModelAdapter(_model(EstimateConfig()), EstimateConfig(), PlanConfig(), every=0)
