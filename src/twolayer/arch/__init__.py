"""The two-layer architecture: the POMDP planner over RL (or hand-coded) behaviours.

The core (docs/architecture-2layer.md): the observation coder (:mod:`twolayer.arch.coder`),
the hand-coded behaviours (:mod:`twolayer.arch.behaviours`), the belief tracker and its reward
to the active behaviour (:mod:`twolayer.arch.tracker`), the compiled controller loop
(:mod:`twolayer.arch.loop`) and their configuration (:mod:`twolayer.arch.config`). The
pipeline stages (collection, estimation, planning, training, evaluation) build on these.
Submodules are imported on first use, so that ``import twolayer.arch`` compiles nothing.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from twolayer.sim import _kernel_cache as _kernel_cache  # before any kernel is defined

if TYPE_CHECKING:
    from twolayer.arch.behaviour_run import BehaviourRun, run_behaviour
    from twolayer.arch.behaviours import Behaviour, hand_command
    from twolayer.arch.coder import bits, encode
    from twolayer.arch.config import (
        CoderConfig,
        ControllerConfig,
        HandCodedConfig,
        ObservationRule,
        QConfig,
        TrackerConfig,
    )
    from twolayer.arch.loop import ControllerRecord, EpisodeResult, controller_records, run_episode
    from twolayer.arch.tracker import EventModel, Tracker, TrackerStep, expected_next

_LAZY = {
    "Behaviour": "twolayer.arch.behaviours",
    "hand_command": "twolayer.arch.behaviours",
    "bits": "twolayer.arch.coder",
    "encode": "twolayer.arch.coder",
    "CoderConfig": "twolayer.arch.config",
    "ControllerConfig": "twolayer.arch.config",
    "HandCodedConfig": "twolayer.arch.config",
    "ObservationRule": "twolayer.arch.config",
    "QConfig": "twolayer.arch.config",
    "TrackerConfig": "twolayer.arch.config",
    "BehaviourRun": "twolayer.arch.behaviour_run",
    "ControllerRecord": "twolayer.arch.loop",
    "EpisodeResult": "twolayer.arch.loop",
    "controller_records": "twolayer.arch.loop",
    "run_behaviour": "twolayer.arch.behaviour_run",
    "run_episode": "twolayer.arch.loop",
    "EventModel": "twolayer.arch.tracker",
    "Tracker": "twolayer.arch.tracker",
    "TrackerStep": "twolayer.arch.tracker",
    "expected_next": "twolayer.arch.tracker",
}

__all__ = [
    "Behaviour",
    "BehaviourRun",
    "CoderConfig",
    "ControllerConfig",
    "ControllerRecord",
    "EpisodeResult",
    "EventModel",
    "HandCodedConfig",
    "ObservationRule",
    "QConfig",
    "Tracker",
    "TrackerConfig",
    "TrackerStep",
    "bits",
    "controller_records",
    "encode",
    "expected_next",
    "hand_command",
    "run_behaviour",
    "run_episode",
]


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
