"""Shared pieces of the sweep tests: the default map and a tiny budget for every stage."""

from __future__ import annotations

import dataclasses

import pytest

from twolayer.arch.pipeline import PipelineConfig, TrainConfig
from twolayer.experiments.profiles import get_profile
from twolayer.experiments.trial import TrialConfig
from twolayer.sim import load_map

TINY_TRIAL = TrialConfig(max_ticks=300, max_restarts=1, starts=tuple(range(0, 64, 9)))
"""Seven starts, 300 ticks per attempt, one restart."""


def tiny_pipeline(seed: int) -> PipelineConfig:
    """The quick profile's architecture with a shorter training pass (400 ticks)."""
    cfg = get_profile("default").pipeline("default", seed, quick=True)
    return dataclasses.replace(cfg, train=TrainConfig(passes=1, max_ticks=400))


@pytest.fixture(scope="session")
def world():
    return load_map("default")
