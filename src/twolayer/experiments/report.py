"""The run's report: the RL vs hand-coded table, pictures of episodes, and the whole run.

* :func:`format_table` — the metrics of ``metrics.json`` as a text table;
* :func:`record_episodes` — a few recorded RL episodes (poses, true and most-likely states);
* :func:`save_trajectories` — ``trajectories.png``: the map with the episodes' paths (left)
  and, per episode, the true state and the tracker's most-likely state against the tick
  (right);
* :func:`save_episode_gif` — ``episode.gif`` of one episode via :mod:`twolayer.sim.render`;
* :func:`report_stage` and :func:`run_pipeline` — the report stage and every stage in order
  (see :mod:`twolayer.arch.pipeline` for the files and the seeds).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from twolayer.arch.loop import EpisodeResult
from twolayer.arch.pipeline import (
    FILES,
    STAGE_REPORT,
    Controller,
    PipelineConfig,
    collect_stage,
    load_inputs,
    load_qtables,
    plan_stage,
    record_stage,
    train_stage,
)
from twolayer.experiments.trial import evaluate_stage
from twolayer.outdir import atomic_output, lock_folder
from twolayer.sim import World, load_map
from twolayer.sim.faults import Faults

__all__ = [
    "format_table",
    "record_episodes",
    "report_stage",
    "run_pipeline",
    "save_episode_gif",
    "save_trajectories",
]

_ROWS = (
    ("failures during trial", "failures", "{:d}"),
    ("successes", "successes", "{:d}"),
    ("success rate", "success_rate", "{:.3f}"),
    ("average steps to goal", "avg_steps", "{:.1f}"),
    ("localisation accuracy", "localisation_accuracy", "{:.3f}"),
    ("rewards right", "reward_accuracy", "{:.3f}"),
)


def format_table(metrics: dict[str, Any]) -> str:
    """The RL vs hand-coded table of a ``metrics.json`` dict."""
    width = max(len(label) for label, _, _ in _ROWS)
    lines = [f"{'':{width}}  {'RL':>10}  {'hand-coded':>10}"]
    for label, key, fmt in _ROWS:
        if key not in metrics["rl"] or key not in metrics["hand"]:
            continue  # a metrics.json of an earlier version
        rl, hand = metrics["rl"][key], metrics["hand"][key]
        lines.append(f"{label:{width}}  {fmt.format(rl):>10}  {fmt.format(hand):>10}")
    solve = metrics.get("solve_seconds")
    solve_text = "" if solve is None else f" in {solve:.1f} s"
    lines.append(
        f"map {metrics.get('map')}, seed {metrics.get('seed')}, "
        f"solver {metrics.get('solver')}{solve_text}"
    )
    return "\n".join(lines)


def record_episodes(
    world: World,
    controller: Controller,
    *,
    n: int,
    seed: int | np.random.SeedSequence,
    faults: Faults | None = None,
    max_ticks: int = 5000,
) -> list[EpisodeResult]:
    """``n`` recorded episodes from start states spread over the map (every
    ``S // n``-th state, skipping the goal), each with its own stream of ``seed``."""
    root = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    n_s = world.n_states
    candidates = [s for s in range(n_s) if s != controller.event_model.goal]
    n = max(1, min(n, len(candidates)))
    step = len(candidates) / n
    starts = [candidates[int(k * step)] for k in range(n)]
    episodes = []
    for s, child in zip(starts, root.spawn(n), strict=True):
        rng = np.random.default_rng(child)
        pose = world.sample_pose(s, rng)
        episodes.append(
            controller.episode(
                world, faults, pose, rng, max_ticks=max_ticks, learn=True, record=True
            )
        )
    return episodes


def save_trajectories(world: World, episodes: list[EpisodeResult], path: str | Path) -> Path:
    """``trajectories.png`` (see the module docstring). Returns the path."""
    from matplotlib.figure import Figure

    from twolayer.sim.render import draw_world

    fig = Figure(figsize=(12.0, 6.0), dpi=110)
    ax_map = fig.add_subplot(1, 2, 1)
    draw_world(ax_map, world, show_states=False, goal_arrow=False)
    n = max(1, len(episodes))
    for k, ep in enumerate(episodes):
        poses = np.asarray(ep.poses)
        if len(poses) == 0:
            continue
        label = f"start {ep.start_state}: {ep.ticks} ticks" + ("" if ep.reached_goal else " ✗")
        line = ax_map.plot(poses[:, 0], poses[:, 1], lw=1.0, label=label)[0]
        ax_map.plot(poses[0, 0], poses[0, 1], "o", ms=4, c=line.get_color())
        ax = fig.add_subplot(n, 2, 2 * (k + 1))
        ticks = np.arange(1, len(poses) + 1)
        ax.step(ticks, np.asarray(ep.true_states), where="post", lw=1.0, c="k", label="true")
        ax.step(
            ticks,
            np.asarray(ep.most_likely),
            where="post",
            lw=0.8,
            c=line.get_color(),
            label="most likely",
        )
        ax.set_ylabel("state")
        ax.set_title(f"start {ep.start_state}, localisation {ep.localisation:.2f}", fontsize=8)
        if k == 0:
            ax.legend(loc="upper right", fontsize=7)
        if k == n - 1:
            ax.set_xlabel("tick")
    ax_map.set_title(f"{world.name or 'map'}: goal state {world.goal_state}")
    ax_map.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    path = Path(path)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


def save_episode_gif(
    world: World, episode: EpisodeResult, path: str | Path, *, frames: int = 100
) -> Path:
    """``episode.gif``: at most ``frames`` frames of ``episode`` (recorded). Returns the
    path."""
    from twolayer.sim.render import save_gif

    poses = np.asarray(episode.poses)
    if len(poses) == 0:
        poses = np.zeros((0, 3))
    every = max(1, -(-len(poses) // frames))
    path = Path(path)
    with atomic_output(path) as tmp:
        if len(poses):
            save_gif(world, poses, tmp, every=every, fps=15.0)
        else:
            tmp.write_bytes(b"")
    return path


def report_stage(out: Path, config: PipelineConfig, *, world: World | None = None) -> list[Path]:
    """Record ``config.evaluate.report_starts`` RL episodes (on a copy of the tables) and
    draw them: ``trajectories.png`` and ``episode.gif``. Returns the paths."""
    out = Path(out)
    world = world if world is not None else load_map(config.map)
    model, policy, ctl = load_inputs(out, config)
    tables = load_qtables(out, config).copy()
    controller = Controller(model.event_model(), policy, "rl", tables, ctl)
    episodes = record_episodes(
        world,
        controller,
        n=config.evaluate.report_starts,
        seed=np.random.SeedSequence(config.seed, spawn_key=(STAGE_REPORT,)),
        faults=config.evaluate.faults,
        max_ticks=config.evaluate.max_ticks,
    )
    paths = [
        save_trajectories(world, episodes, out / FILES["trajectories"]),
        save_episode_gif(world, episodes[0], out / FILES["gif"], frames=config.evaluate.gif_frames),
    ]
    inputs = tuple(FILES[k] for k in ("model", "dwell", "policy", "qtables"))
    record_stage(out, "report", config, inputs, (FILES["trajectories"], FILES["gif"]))
    return paths


def run_pipeline(
    out: str | Path,
    config: PipelineConfig,
    *,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Every stage in order into ``out`` (collect, plan, train, evaluate, report), as the
    folder's one writer (:func:`twolayer.outdir.lock_folder`, which also removes the
    temporary files a killed run left there); returns the metrics written to
    ``metrics.json``."""
    with lock_folder(out) as folder:
        return _run_stages(folder, config, progress=progress, log=log)


def _run_stages(
    out: Path,
    config: PipelineConfig,
    *,
    progress: bool,
    log: Callable[[str], None] | None,
) -> dict[str, Any]:
    def say(message: str) -> None:
        if log is not None:
            log(message)

    world = load_map(config.map)
    model = collect_stage(out, config, progress=progress, world=world)
    say(f"collect: {model.n_states}-state model in {FILES['model']} and {FILES['dwell']}")
    s = plan_stage(out, config).summary()
    bound = "n/a" if s["error_bound"] is None else f"{s['error_bound']:.3g}"
    say(
        f"plan: {s['solver']} (epsilon {s['epsilon']:g}), {s['vectors']} vectors in "
        f"{s['solve_seconds']:.1f} s, converged {s['converged']}, error bound {bound}"
    )
    train_stage(out, config, progress=progress, world=world)
    say(f"train: training passes {config.train.passes}, {FILES['qtables']}")
    metrics = evaluate_stage(out, config, progress=progress, world=world)
    say(f"evaluate: {FILES['metrics']}")
    report_stage(out, config, world=world)
    say(f"report: {FILES['trajectories']} and {FILES['gif']}")
    return metrics
