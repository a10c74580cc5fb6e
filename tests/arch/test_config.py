"""The controller's configuration: string knobs are StrEnums, checked once."""

from __future__ import annotations

import dataclasses

import pytest

from twolayer.arch.config import (
    CoderConfig,
    Combine,
    ControllerConfig,
    Replan,
    TrackerConfig,
    TrackerKind,
)
from twolayer.errors import InputError


def test_string_knobs_are_stored_as_their_enums_and_equal_the_strings() -> None:
    config = ControllerConfig(
        coder=CoderConfig(combine="mean"), tracker=TrackerConfig(kind="event"), replan="tick"
    )
    assert config.coder.combine is Combine.MEAN
    assert config.tracker.kind is TrackerKind.EVENT
    assert config.replan is Replan.TICK
    assert config.replan == "tick"
    assert config == ControllerConfig(
        coder=CoderConfig(combine=Combine.MEAN),
        tracker=TrackerConfig(kind=TrackerKind.EVENT),
        replan=Replan.TICK,
    )
    assert hash(config.coder) == hash(CoderConfig(combine=Combine.MEAN))


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: CoderConfig(combine="median"), "CoderConfig.combine"),
        (lambda: TrackerConfig(kind="kalman"), "TrackerConfig.kind"),
        (lambda: TrackerConfig(rule="sometimes"), "TrackerConfig.rule"),
        (lambda: ControllerConfig(replan="never"), "ControllerConfig.replan"),
    ],
)
def test_an_unknown_knob_value_is_an_input_error_naming_the_field_and_the_choices(
    make, field
) -> None:
    with pytest.raises(InputError, match=rf"^{field} must be one of '\w+', '\w+'"):
        make()


def test_every_field_of_the_configurations_and_models_has_its_docstring_under_it() -> None:
    import ast
    import inspect

    from twolayer.arch import config as module
    from twolayer.arch import estimate, observation_table, tracker
    from twolayer.rl import qlearning
    from twolayer.sim import faults, world

    for cls in (
        module.CoderConfig,
        module.HandCodedConfig,
        module.TrackerConfig,
        module.ControllerConfig,
        qlearning.QConfig,
        qlearning.QTables,
        estimate.EstimateConfig,
        estimate.EstimatedModel,
        tracker.EventModel,
        observation_table.ParticleMap,
        faults.Faults,
        world.World,
    ):
        body = ast.parse(inspect.getsource(cls)).body[0]
        assert isinstance(body, ast.ClassDef)
        documented = set()
        for stmt, after in zip(body.body, body.body[1:], strict=False):
            if (
                isinstance(stmt, ast.AnnAssign)
                and isinstance(stmt.target, ast.Name)
                and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)
            ):
                documented.add(stmt.target.id)
        names = {f.name for f in dataclasses.fields(cls)}
        assert names == documented, (cls.__name__, names - documented)
