"""Trial sequences: learning carries the RL tables from one trial to the next; the
hand-coded system is stateless; a sweep task works on a copy of the trained tables."""

from __future__ import annotations

import numpy as np
import pytest

from twolayer.arch.pipeline import FILES, Controller
from twolayer.experiments.engine import (
    Architecture,
    build_architecture,
    load_architecture,
    run_task,
    seed_folder,
    world_digest,
)
from twolayer.experiments.sweep import Condition, Step, Task, trial_seed
from twolayer.experiments.trial import run_sequence, run_trial
from twolayer.sim.faults import Faults

from .conftest import TINY_TRIAL, tiny_pipeline

FAULTS = [Faults(), Faults.right_motor(2), Faults.right_motor(2)]
SEEDS = [trial_seed(5, k) for k in range(len(FAULTS))]


def _built(out, world):
    """Seed 5's tiny architecture built into ``out``'s seed folder: (folder, config)."""
    cfg = tiny_pipeline(5)
    result = build_architecture(cfg, world, world_digest(world))
    folder = seed_folder(out, 5)
    folder.mkdir(parents=True)
    for role, data in result.files.items():
        (folder / FILES[role]).write_bytes(data)
    assert len(result.train) == cfg.train.passes
    return folder, cfg


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory, world):
    out = tmp_path_factory.mktemp("arch")
    return out, *_built(out, world)


@pytest.fixture(scope="module")
def arch(built) -> Architecture:
    out, _, cfg = built
    return load_architecture(out, cfg)


def _controller(arch: Architecture, system: str, tables=None) -> Controller:
    return Controller(arch.event_model, arch.policy, system, tables, arch.controller)


def test_the_tables_after_trial_k_are_the_input_of_trial_k_plus_1(arch, world) -> None:
    assert arch.q_tables is not None
    start = arch.q_tables.copy()
    after: list[np.ndarray] = []
    controller = _controller(arch, "rl", start.copy())
    seq = run_sequence(
        world,
        controller,
        FAULTS,
        TINY_TRIAL,
        seeds=SEEDS,
        on_trial=lambda k, r: after.append(controller.q_tables.q.copy()),  # type: ignore[union-attr]
    )
    inputs = [start.q, *after[:-1]]
    for k, (q_in, q_out) in enumerate(zip(inputs, after, strict=True)):
        alone = start.copy()
        alone.q[...] = q_in
        single = run_trial(
            world,
            _controller(arch, "rl", alone),
            TINY_TRIAL,
            seed=trial_seed(5, k),
            faults=FAULTS[k],
        )
        assert single.metrics == seq[k].metrics, k
        np.testing.assert_array_equal(alone.q, q_out)
    assert any(not np.array_equal(a, b) for a, b in zip(inputs, after, strict=True))


def test_the_hand_coded_system_is_unaffected_by_the_trials_before(arch, world) -> None:
    seq = run_sequence(world, _controller(arch, "hand"), FAULTS, TINY_TRIAL, seeds=SEEDS)
    for k in range(len(FAULTS)):
        alone = run_trial(
            world, _controller(arch, "hand"), TINY_TRIAL, seed=trial_seed(5, k), faults=FAULTS[k]
        )
        assert alone.metrics == seq[k].metrics


def test_a_sweep_task_learns_on_a_copy_of_the_trained_tables(arch, world) -> None:
    assert arch.q_tables is not None
    before = arch.q_tables.q.copy()
    cond = Condition("fig4", "severe", tuple(Step(float(k), f) for k, f in enumerate(FAULTS)))
    task = Task(cond, "rl", 5, (0, 1, 2))
    first = run_task(task, arch, world, world_digest(world), TINY_TRIAL)
    np.testing.assert_array_equal(arch.q_tables.q, before)
    again = run_task(task, arch, world, world_digest(world), TINY_TRIAL)
    assert first.rows == again.rows
    seq = run_sequence(
        world, _controller(arch, "rl", arch.q_tables.copy()), FAULTS, TINY_TRIAL, seeds=SEEDS
    )
    assert [m for _, _, m in first.rows] == [r.metrics.as_dict() for r in seq]


def test_a_sequence_needs_one_seed_per_trial(arch, world) -> None:
    from twolayer.errors import InputError

    with pytest.raises(InputError, match="3 fault settings for 2 trial seeds"):
        run_sequence(world, _controller(arch, "hand"), FAULTS, TINY_TRIAL, seeds=SEEDS[:2])


@pytest.fixture(scope="module")
def adapting(arch, built):
    """The tiny architecture with a top layer that re-estimates after every trial."""
    import dataclasses

    from twolayer.arch.adapt import ModelAdapter
    from twolayer.arch.pipeline import load_inputs

    _, folder, cfg = built
    model = load_inputs(folder, cfg)[0]
    adapter = ModelAdapter(model, cfg.estimate, cfg.plan, every=1)
    return dataclasses.replace(arch, adapter=adapter), model


@pytest.mark.parametrize("system", ["hand", "rl"])
def test_an_adapting_sequence_re_plans_from_the_events_of_its_trials(
    adapting, world, system
) -> None:
    import dataclasses

    arch, model = adapting
    adapter = arch.adapter
    tables = arch.q_tables.copy() if system == "rl" else None
    seq = run_sequence(
        world, _controller(arch, system, tables), FAULTS, TINY_TRIAL, seeds=SEEDS, adapter=adapter
    )
    # the same by hand: trial k runs on the model re-estimated from trials 0..k-1's events
    tables = arch.q_tables.copy() if system == "rl" else None
    controller = dataclasses.replace(
        _controller(arch, system, tables), event_counts=adapter.fresh_counts()
    )
    models = []
    for k in range(len(FAULTS)):
        if k > 0:
            new, policy = adapter.replan(controller.event_counts)
            models.append(new)
            controller = dataclasses.replace(
                controller, event_model=new.event_model(), policy=policy
            )
        alone = run_trial(world, controller, TINY_TRIAL, seed=trial_seed(5, k), faults=FAULTS[k])
        assert alone.metrics == seq[k].metrics, k
    assert controller.event_counts.events > 20
    # the tracker's events moved the model away from the collection's
    assert not np.allclose(models[-1].event_T, model.event_T)
    assert np.all(models[-1].counts >= model.counts)
    # a sweep task of the adapting architecture is that sequence
    cond = Condition("fig4", "severe", tuple(Step(float(k), f) for k, f in enumerate(FAULTS)))
    task = run_task(Task(cond, system, 5, (0, 1, 2)), arch, world, world_digest(world), TINY_TRIAL)
    assert [m for _, _, m in task.rows] == [r.metrics.as_dict() for r in seq]


def test_an_adapting_architecture_runs_the_hand_coded_trials_as_sequences(adapting, world):
    from twolayer.errors import InputError
    from twolayer.experiments.sweep import tasks_of

    arch, _ = adapting
    cond = Condition("fig4", "severe", tuple(Step(float(k), f) for k, f in enumerate(FAULTS)))
    assert [t.steps for t in tasks_of([cond], [5]) if t.system == "hand"] == [(0,), (1,), (2,)]
    both = tasks_of([cond], [5], hand_sequences=True)
    assert [(t.system, t.steps) for t in both] == [("rl", (0, 1, 2)), ("hand", (0, 1, 2))]
    with pytest.raises(InputError, match="whole sequences"):
        run_task(Task(cond, "hand", 5, (1,)), arch, world, world_digest(world), TINY_TRIAL)
