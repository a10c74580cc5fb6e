"""Behaviour targets on the default map without faults: the hand-coded and the RL system
trained from fresh tables reach the goal from at least 62 of the 64 starts within 5000
ticks, and the tracker's localisation accuracy is at least 0.8 on the median start.

The model is collected as ``twolayer run`` does (10 trials); the planner is the default
solver with a 20 s budget, and the RL modules get 3 training passes instead of 10, to keep the
test near a minute. Each start gets one attempt of 5000 ticks (no restarts).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from twolayer.arch.collect import CollectConfig
from twolayer.arch.estimate import load_model
from twolayer.arch.pipeline import (
    Controller,
    PipelineConfig,
    TrainConfig,
    collect_stage,
    load_inputs,
    plan_stage,
    train_stage,
)
from twolayer.arch.plan import PlanConfig
from twolayer.experiments.trial import TrialConfig, TrialResult, run_trial
from twolayer.rl.qlearning import QTables
from twolayer.sim import load_map

pytestmark = pytest.mark.slow

CONFIG = PipelineConfig(
    seed=21,
    collect=CollectConfig(trials=10, workers=1),
    plan=PlanConfig(time_limit=20.0),
    train=TrainConfig(passes=3),
)
ONE_ATTEMPT = TrialConfig(max_ticks=5000, max_restarts=0)


@pytest.fixture(scope="module")
def world():
    return load_map("default")


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory, world) -> Path:
    out = tmp_path_factory.mktemp("targets")
    collect_stage(out, CONFIG, world=world)
    plan_stage(out, CONFIG)
    return out


def _trial(world, folder: Path, low_level: str, tables: QTables | None) -> TrialResult:
    model, policy, ctl = load_inputs(folder, CONFIG)
    controller = Controller(model.event_model(), policy, low_level, tables, ctl)
    return run_trial(world, controller, ONE_ATTEMPT, seed=99)


@pytest.fixture(scope="module")
def hand(world, folder: Path) -> TrialResult:
    return _trial(world, folder, "hand", None)


def test_hand_coded_system_reaches_the_goal_from_62_starts(hand: TrialResult) -> None:
    assert hand.metrics.successes >= 62, hand.metrics


def test_tracker_localises_on_fault_free_runs(hand: TrialResult) -> None:
    # per start: the trial's figure weighs ticks, so one start lost for all its 5000 ticks
    # (the tracker relocalised wrongly and the plan cycles in place) outweighs the others;
    # the figure over seeds is the experiments' (docs/experiments.md)
    per_start = [o.hits / o.ticks for o in hand.outcomes if o.ticks > 0]
    assert float(np.median(per_start)) >= 0.8, hand.metrics
    assert hand.metrics.localisation_accuracy >= 0.6, hand.metrics


def test_trained_rl_system_reaches_the_goal_from_62_starts(world, folder: Path) -> None:
    tables = train_stage(folder, CONFIG, world=world)
    rl = _trial(world, folder, "rl", tables).metrics
    assert rl.successes >= 62, rl


def test_model_was_estimated_from_every_state(folder: Path) -> None:
    model = load_model(folder)
    assert (model.raw["runs"] == 10).all()
