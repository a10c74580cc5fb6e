"""The report: the table and the pictures of recorded episodes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from twolayer.arch.loop import EpisodeResult
from twolayer.experiments.report import format_table, save_episode_gif, save_trajectories
from twolayer.sim import load_map

METRICS = {
    "rl": {
        "failures": 1,
        "successes": 63,
        "success_rate": 63 / 64,
        "avg_steps": 812.25,
        "localisation_accuracy": 0.8125,
        "reward_accuracy": 0.75,
    },
    "hand": {
        "failures": 4,
        "successes": 62,
        "success_rate": 62 / 64,
        "avg_steps": 1034.5,
        "localisation_accuracy": 0.79,
        "reward_accuracy": 0.5,
    },
    "map": "default",
    "seed": 3,
    "solver": "incprune",
    "solve_seconds": 41.25,
}


def test_table_shows_both_controllers_side_by_side() -> None:
    lines = format_table(METRICS).splitlines()
    assert lines[0].split() == ["RL", "hand-coded"]
    rows = {line[:22].strip(): line[22:].split() for line in lines[1:-1]}
    assert rows["failures during trial"] == ["1", "4"]
    assert rows["successes"] == ["63", "62"]
    assert rows["average steps to goal"] == ["812.2", "1034.5"]
    assert rows["localisation accuracy"] == ["0.812", "0.790"]
    assert lines[-1] == "map default, seed 3, solver incprune in 41.2 s"


@pytest.fixture(scope="module")
def episode() -> EpisodeResult:
    world = load_map("default")
    n = 90
    x0, y0, _ = world.state_pose(33)
    poses = np.column_stack([x0 + np.arange(n) * 2.0, np.full(n, y0), np.zeros(n)])
    true = np.array([world.state_of(*p) for p in poses])
    ml = true.copy()
    ml[:20] = 5
    return EpisodeResult(
        ticks=n,
        reached_goal=False,
        hits=int(np.sum(ml == true)),
        start_state=33,
        final_state=int(true[-1]),
        poses=poses,
        true_states=true,
        most_likely=ml,
        behaviours=np.zeros(n, dtype=np.int64),
        actions=np.zeros(n, dtype=np.int64),
        rewards=np.zeros(n, dtype=np.int64),
        observations=np.zeros(n, dtype=np.int64),
    )


def test_trajectories_png_is_written(episode: EpisodeResult, tmp_path: Path) -> None:
    path = save_trajectories(load_map("default"), [episode, episode], tmp_path / "t.png")
    with Image.open(path) as img:
        assert img.format == "PNG"
        assert img.size[0] > img.size[1] > 300


def test_gif_keeps_to_its_frame_budget(episode: EpisodeResult, tmp_path: Path) -> None:
    path = save_episode_gif(load_map("default"), episode, tmp_path / "e.gif", frames=10)
    with Image.open(path) as img:
        assert img.format == "GIF"
        assert 1 < img.n_frames <= 10
