"""The pipeline's stages on the default map with a quick budget: files, the estimated
model's agreement with the map, determinism, and swapping in a user's own files."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from twolayer.arch.estimate import load_model
from twolayer.arch.pipeline import (
    FILES,
    PipelineConfig,
    collect_stage,
    plan_stage,
    train_stage,
)
from twolayer.errors import InputError
from twolayer.experiments.trial import evaluate_stage
from twolayer.pomdp import make_solver
from twolayer.pomdp.io import read_pomdp, write_alpha
from twolayer.sim import COMPASS_ANGLES, load_map

CONFIG = PipelineConfig.quick(seed=11)


@pytest.fixture(scope="module")
def world():
    return load_map("default")


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory, world) -> Path:
    out = tmp_path_factory.mktemp("pipeline")
    collect_stage(out, CONFIG, world=world)
    plan_stage(out, CONFIG)
    train_stage(out, CONFIG, world=world)
    evaluate_stage(out, CONFIG, world=world)
    return out


def test_every_stage_writes_its_files(folder: Path) -> None:
    for role, name in FILES.items():
        if role in ("trajectories", "gif"):
            continue  # the report stage: tests/cli/test_run_cli.py
        assert (folder / name).is_file(), name
        assert (folder / name).stat().st_size > 0, name
    assert not [p.name for p in folder.iterdir() if p.name.startswith(".")]
    metrics = json.loads((folder / "metrics.json").read_text())
    for key in ("rl", "hand"):
        m = metrics[key]
        assert set(m) >= {"failures", "successes", "avg_steps", "localisation_accuracy"}
        assert 0 <= m["successes"] <= 64
        assert 0.0 <= m["localisation_accuracy"] <= 1.0
        assert m["avg_steps"] > 0
        # the particle tracker steps at least its smallest count every few ticks
        tracker = CONFIG.controller.tracker
        assert m["particles_per_tick"] >= tracker.particles_min / tracker.update_ticks
        assert m["particles_per_tick"] <= 3 * tracker.particles
    assert metrics["seed"] == 11 and metrics["map"] == "default"
    assert metrics["solver"] == "incprune"
    assert metrics["solve_seconds"] > 0


def test_estimated_model_is_a_valid_pomdp_file(folder: Path) -> None:
    model = read_pomdp(folder / "model.POMDP")
    assert (model.n_states, model.n_actions, model.n_observations) == (64, 3, 16)
    T = np.asarray(model.to_dense().T)
    others = np.arange(64) != 13
    assert np.all(T[:, others] > 0.0)
    np.testing.assert_allclose(T.sum(axis=2), 1.0, atol=1e-9)
    np.testing.assert_array_equal(T[:, 13, 13], 1.0)


def _blocked_ahead(world, state: int) -> bool:
    """Whether a wall lies within one cell ahead of the centre of ``state``'s cell."""
    p, h = divmod(state, 4)
    cx, cy = world.cell_centre(p)
    angle = COMPASS_ANGLES[h]
    for f in np.linspace(0.2, 1.0, 9):
        d = f * world.cell_mm
        x, y = cx + d * math.cos(angle), cy + d * math.sin(angle)
        if world.position_of(x, y) < 0 or not world.is_free(x, y, 10.0):
            return True
    return False


def test_estimated_transitions_agree_with_the_map(folder: Path, world) -> None:
    model = load_model(folder)
    T = model.event_T
    same_position = np.equal.outer(np.arange(64) // 4, np.arange(64) // 4)
    blocked = [s for s in range(64) if _blocked_ahead(world, s)]
    free = [s for s in range(64) if s not in blocked]
    assert len(blocked) >= 16 and len(free) >= 16
    # forward from a cell facing a wall rarely changes the position ...
    leave_blocked = np.mean([T[0, s][~same_position[s]].sum() for s in blocked])
    leave_free = np.mean([T[0, s][~same_position[s]].sum() for s in free])
    assert leave_blocked < 0.35
    # ... and much less often than facing open space
    assert leave_free > leave_blocked + 0.3
    # turning left from heading N leads to heading W (and right to E), in the same cell
    for a, target in ((1, 3), (2, 1)):
        best = [int(np.argmax(T[a, 4 * p])) for p in range(16)]
        assert np.mean([b == 4 * p + target for p, b in enumerate(best)]) >= 0.9


def test_rerunning_a_stage_gives_the_same_numbers(folder: Path, world, tmp_path: Path) -> None:
    for name in ("model.POMDP", "dwell.npz", "policy.alpha", "plan.json", "qtables.npz"):
        shutil.copy(folder / name, tmp_path / name)
    again = evaluate_stage(tmp_path, CONFIG, world=world)
    first = json.loads((folder / "metrics.json").read_text())
    assert again["rl"] == first["rl"]
    assert again["hand"] == first["hand"]


def test_a_users_own_policy_can_replace_the_planner(folder: Path, world, tmp_path: Path) -> None:
    for name in ("model.POMDP", "dwell.npz", "qtables.npz"):
        shutil.copy(folder / name, tmp_path / name)
    own = make_solver("qmdp").solve(read_pomdp(tmp_path / "model.POMDP")).policy
    write_alpha(own, tmp_path / "policy.alpha")
    metrics = evaluate_stage(tmp_path, CONFIG, world=world)
    assert metrics["solver"] == "unknown" and metrics["solve_seconds"] is None
    assert metrics["hand"]["starts"] == 64


def test_a_stage_without_its_inputs_says_which_file_is_missing(tmp_path: Path) -> None:
    with pytest.raises((InputError, FileNotFoundError), match=r"model\.POMDP"):
        plan_stage(tmp_path, CONFIG)
