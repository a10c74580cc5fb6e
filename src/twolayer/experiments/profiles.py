"""Profiles: named configurations of the system that the experiments run.

A profile is a pair of :class:`~twolayer.arch.pipeline.PipelineConfig` factories
``(map, seed) -> PipelineConfig``, one for the full budget and one for ``--quick``, and the
trial budget of each. ``default`` (the package's best measured system) and ``paper`` (the
system as published) are those of :func:`twolayer.arch.pipeline.profile_config`. A new
profile is one :func:`register_profile` call; ``twolayer reproduce --profile NAME`` selects
it, and the profile's name and the hash of its whole configuration go into the result
database, so a database written with another profile or configuration is refused.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

from twolayer.arch.pipeline import PipelineConfig, profile_config
from twolayer.errors import InputError
from twolayer.experiments.trial import TrialConfig

__all__ = ["PROFILES", "Profile", "get_profile", "register_profile"]

Factory = Callable[[str, int], PipelineConfig]


@dataclass(frozen=True)
class Profile:
    """A named configuration of the system under test.

    Attributes:
        name: the ``--profile`` name.
        full, quick: the pipeline configuration of a map and a seed, full and quick budget.
        trial, quick_trial: the budget of one experiment trial (the paper: 5000 ticks per
            attempt, then a restart at the same pose; here up to 3 restarts).
        description: one line for ``--help`` and the report.
    """

    name: str
    full: Factory
    quick: Factory
    trial: TrialConfig = field(default_factory=lambda: TrialConfig(max_ticks=5000, max_restarts=3))
    quick_trial: TrialConfig = field(
        default_factory=lambda: TrialConfig(max_ticks=1500, max_restarts=0)
    )
    description: str = ""

    def pipeline(self, map: str, seed: int, *, quick: bool) -> PipelineConfig:
        """The configuration of one seed's architecture: the factory's, with the seed in
        every stage and the collection in the calling process (the sweep spreads seeds
        over the workers instead; the collected data do not depend on it)."""
        cfg = (self.quick if quick else self.full)(map, seed)
        collect = dataclasses.replace(cfg.collect, seed=seed, workers=1)
        return dataclasses.replace(cfg, seed=seed, collect=collect)

    def trial_config(self, *, quick: bool) -> TrialConfig:
        return self.quick_trial if quick else self.trial


PROFILES: dict[str, Profile] = {}


def register_profile(profile: Profile) -> Profile:
    """Add ``profile`` to :data:`PROFILES` (a name is registered once)."""
    if profile.name in PROFILES:
        raise InputError(f"profile {profile.name!r} is already registered")
    PROFILES[profile.name] = profile
    return profile


def get_profile(name: str) -> Profile:
    try:
        return PROFILES[name]
    except KeyError:
        raise InputError(
            f"unknown profile {name!r} (expected one of {', '.join(sorted(PROFILES))})"
        ) from None


def _pipeline_profile(name: str, description: str) -> Profile:
    """The profile of :func:`twolayer.arch.pipeline.profile_config`'s ``name``."""
    return Profile(
        name,
        full=lambda map, seed: profile_config(name, map, seed),
        quick=lambda map, seed: profile_config(name, map, seed, quick=True),
        description=description,
    )


register_profile(
    _pipeline_profile("default", "the package's best measured system (PipelineConfig.default)")
)
register_profile(
    _pipeline_profile(
        "adaptive",
        "the default system whose top layer re-estimates its event model from the tracker's "
        "events and re-plans every 5 trials of a sequence (twolayer.arch.adapt)",
    )
)
register_profile(
    Profile(
        "paper",
        full=lambda map, seed: PipelineConfig.paper(map=map, seed=seed),
        quick=lambda map, seed: PipelineConfig.paper(map=map, seed=seed, quick=True),
        description=(
            "the system as Pyeatt & Howe publish it: belief over the learned model, one-step "
            "Q-learning from fresh tables, incremental pruning with a high threshold "
            "(PipelineConfig.paper)"
        ),
    )
)
