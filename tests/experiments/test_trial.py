"""Trials: restarts, the metrics' definitions and the start poses' streams."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from twolayer.arch.pipeline import StartOutcome, run_starts
from twolayer.errors import InputError
from twolayer.experiments.trial import TrialConfig, TrialMetrics, run_trial
from twolayer.sim import load_map


@dataclass
class _Episode:
    ticks: int
    reached_goal: bool
    hits: int
    rewarded: int = 0
    rewarded_right: int = 0
    particle_updates: int = 0


@dataclass
class _Scripted:
    """A controller whose attempts follow a script per start state: a list of (ticks,
    reached, hits); it records every call."""

    script: dict[int, list[tuple[int, bool, int]]]
    calls: list[tuple[int, tuple[float, float, float], int, bool]] = field(default_factory=list)

    def episode(self, world, faults, pose, rng, *, max_ticks, learn, record=False):
        start = world.state_of(*pose)
        done = sum(1 for c in self.calls if c[0] == start)
        self.calls.append((start, pose, max_ticks, learn))
        ticks, reached, hits = self.script[start][done]
        rng.random()  # an attempt consumes the start's stream
        n = min(ticks, max_ticks)
        return _Episode(n, reached, hits, particle_updates=3 * n + 1)


@pytest.fixture(scope="module")
def world():
    return load_map("default")


def test_failed_attempts_restart_at_the_same_pose_up_to_the_cap(world) -> None:
    ctl = _Scripted(
        {
            4: [(100, True, 50)],
            9: [(5000, False, 0), (300, True, 300)],
            20: [(5000, False, 10)] * 4,
        }
    )
    result = run_trial(world, ctl, TrialConfig(starts=(4, 9, 20), max_restarts=3), seed=2)  # type: ignore[arg-type]
    by_start = {o.start: o for o in result.outcomes}
    assert (by_start[4].attempts, by_start[4].reached, by_start[4].ticks) == (1, True, 100)
    assert (by_start[9].attempts, by_start[9].failed_attempts) == (2, 1)
    assert by_start[9].ticks == 5300 and by_start[9].reached
    assert (by_start[20].attempts, by_start[20].failed_attempts) == (4, 4)
    assert not by_start[20].reached
    poses_20 = {c[1] for c in ctl.calls if c[0] == 20}
    assert len(poses_20) == 1
    assert all(c[2] == 5000 and c[3] for c in ctl.calls)
    m = result.metrics
    assert m.failures == 5
    assert m.successes == 2 and m.starts == 3
    assert m.success_rate == pytest.approx(2 / 3)
    assert m.avg_steps == pytest.approx((100 + 5300 + 20000) / 3)
    assert m.localisation_accuracy == pytest.approx((50 + 300 + 40) / (100 + 5300 + 20000))
    # the tracker's work is summed over a start's attempts, then taken per tick
    assert [by_start[s].particle_updates for s in (4, 9, 20)] == [301, 15902, 60004]
    assert m.particles_per_tick == pytest.approx((301 + 15902 + 60004) / 25400)


def test_metrics_of_hand_made_outcomes() -> None:
    pose = (0.0, 0.0, 0.0)
    outcomes = [
        StartOutcome(0, pose, 1, 0, True, 200, 180),
        StartOutcome(1, pose, 2, 1, True, 5400, 2000),
        StartOutcome(2, pose, 4, 4, False, 20000, 0, 30, 12, 2_000_000),
        StartOutcome(3, pose, 1, 0, True, 0, 0),
    ]
    m = TrialMetrics.of(outcomes)
    assert (m.failures, m.successes, m.starts) == (5, 3, 4)
    assert m.avg_steps == pytest.approx(25600 / 4)
    assert m.success_rate == 0.75
    assert m.localisation_accuracy == pytest.approx(2180 / 25600)
    assert (m.rewards, m.reward_accuracy) == (30, pytest.approx(12 / 30))
    assert m.particles_per_tick == pytest.approx(2_000_000 / 25600)
    assert set(m.as_dict()) == {
        "failures",
        "successes",
        "starts",
        "avg_steps",
        "success_rate",
        "localisation_accuracy",
        "reward_accuracy",
        "rewards",
        "particles_per_tick",
    }


def test_start_poses_lie_in_their_state_and_depend_only_on_the_seed(world) -> None:
    script = {s: [(10, True, 10)] for s in range(world.n_states)}
    a, b, c = _Scripted(script), _Scripted(script), _Scripted(script)
    run_starts(world, a, seed=7, starts=(3, 30, 50))  # type: ignore[arg-type]
    run_starts(world, b, seed=7, starts=(50,))  # type: ignore[arg-type]
    run_starts(world, c, seed=8, starts=(3, 30, 50))  # type: ignore[arg-type]
    assert [world.state_of(*call[1]) for call in a.calls] == [3, 30, 50]
    # the pose of a start does not depend on which other starts ran
    assert a.calls[2][1] == b.calls[0][1]
    assert a.calls[0][1] != c.calls[0][1]


def test_all_states_are_started_by_default(world) -> None:
    script = {s: [(1, True, 1)] for s in range(world.n_states)}
    ctl = _Scripted(script)
    result = run_trial(world, ctl, seed=0)  # type: ignore[arg-type]
    assert [o.start for o in result.outcomes] == list(range(64))
    assert result.metrics.starts == 64
    np.testing.assert_array_equal(result.ticks, np.ones(64))


def test_bad_trial_settings_are_refused(world) -> None:
    with pytest.raises(InputError, match="max_ticks"):
        TrialConfig(max_ticks=0)
    with pytest.raises(InputError, match="max_restarts"):
        TrialConfig(max_restarts=-1)
    with pytest.raises(InputError, match="start state 70"):
        run_trial(world, _Scripted({}), TrialConfig(starts=(70,)))  # type: ignore[arg-type]
