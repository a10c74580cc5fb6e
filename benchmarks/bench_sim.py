"""Speed benchmark of the Khepera simulator: prints one JSON line.

Keys: ``single_compiled_steps_per_s`` (one robot, K ticks in one compiled loop,
:meth:`Simulator.run`, random draws included), ``batch64_robot_steps_per_s`` (64 robots kept
moving, see below), ``python_api_steps_per_s`` (one robot, :meth:`Simulator.step` called from
a Python loop, a :class:`StepResult` per tick), plus ``batch64_schedule_robot_steps_per_s``
(64 robots on the plain schedule), ``batch64_python_api_robot_steps_per_s``,
``python_api_reactive_steps_per_s`` (the API driven by a wall-avoiding controller written in
Python, so the figure includes that controller), ``batch64_kernel_robot_steps_per_s`` (the
batch kernel alone, :func:`twolayer.sim.kernels.run_batch` on 30 blocks of 20 ticks of 64
robots from fresh random poses with pre-drawn random rows: the moving batch's work without
its Python and its random draws), the same rates by wall clock, the scenario and the bump
fraction of each. Each figure is the best of ``--repeats``, timed by the
process's CPU time (so that other processes sharing the core do not count against it); every
figure includes the drawing of the random blocks.

The scenario: the default office map, robots started in random states with noise on, driven
by a fixed schedule of wheel-speed pairs (forward-heavy, with curves, spins and reversals,
each held for 5..30 ticks). On that schedule alone most robots soon end up pressed against a
wall (over half the robot-ticks bump), and a bump that restores the old pose reuses the last
noise-free readings, which makes such ticks cheap. The headline batch figure is therefore the
*moving* batch: the same schedule run in chunks of 20 ticks (:meth:`BatchSimulator.run`),
after each chunk every robot that is stuck (its last tick bumped and it moved less than 5 mm
in the chunk) is put at a fresh random pose in a random state (:meth:`BatchSimulator.place`,
inside the timed loop, poses drawn beforehand). The process pins itself to one core (the
first one it may run on). Run::

    python benchmarks/bench_sim.py
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from twolayer.sim import kernels, load_map
from twolayer.sim.simulator import BatchSimulator, Simulator

PAIRS = np.array(
    [[10, 10]] * 6 + [[8, 10], [10, 8], [10, 4], [4, 10], [10, -10], [-10, 10], [-8, -8]]
)


def schedule(rng: np.random.Generator, ticks: int) -> tuple[np.ndarray, np.ndarray]:
    """Wheel commands (ticks,) each: random pairs of PAIRS held for 5..30 ticks."""
    picks = rng.integers(0, len(PAIRS), ticks // 5 + 1)
    holds = rng.integers(5, 31, picks.size)
    idx = np.repeat(picks, holds)[:ticks]
    while idx.size < ticks:
        idx = np.concatenate([idx, idx])[:ticks]
    return PAIRS[idx, 0].copy(), PAIRS[idx, 1].copy()


WALL: dict[str, float] = {}
"""Wall-clock rates of the same runs, by key (reported beside the CPU-time rates)."""


def best_rate(key: str, work: int, fn, repeats: int) -> float:  # type: ignore[no-untyped-def]
    """Best rate over the repeats, by the process's CPU time (robust to other processes
    sharing the core); the best wall-clock rate goes to WALL[key]."""
    best = 0.0
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        c1, w1 = time.process_time(), time.perf_counter()
        best = max(best, work / (c1 - c0))
        WALL[key] = max(WALL.get(key, 0.0), work / (w1 - w0))
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=200_000, help="ticks of the compiled loop")
    parser.add_argument("--api-ticks", type=int, default=100_000, help="ticks of the API loop")
    parser.add_argument("--batch-ticks", type=int, default=5_000, help="ticks of the batch")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})

    world = load_map("office")
    rng = np.random.default_rng(args.seed)
    lefts, rights = schedule(rng, args.ticks)

    def start(i: int) -> tuple[float, float, float]:
        return world.sample_pose(i % world.n_states, rng)

    sim = Simulator(world, rng=np.random.default_rng(args.seed), block_ticks=4096)
    sim.reset(start(0))
    sim.run(lefts[:100], rights[:100])  # compile or load the kernels
    bumps: list[float] = []

    def single() -> None:
        sim.reset(start(1))
        bumps.append(float(sim.run(lefts, rights).bumps.mean()))

    single_rate = best_rate("single", args.ticks, single, args.repeats)

    n_api = args.api_ticks
    api_pairs = list(zip(lefts[:n_api].tolist(), rights[:n_api].tolist(), strict=True))

    def api() -> None:
        sim.reset(start(2))
        step = sim.step
        for left, right in api_pairs:
            step(left, right)

    api_rate = best_rate("api", len(api_pairs), api, args.repeats)

    reactive_bumps: list[float] = []

    def reactive() -> None:
        """A wall-avoiding controller (turn away from the side that reads more): few bumps,
        so every tick senses afresh; one StepResult per tick, as with ``api``."""
        sim.reset(start(3))
        step = sim.step
        readings = sim.readings()
        n_bumps = 0
        for _ in range(n_api):
            left_side = readings[0] + readings[1] + readings[2]
            right_side = readings[3] + readings[4] + readings[5]
            if max(left_side, right_side) > 900.0:
                result = step(10, -10) if left_side > right_side else step(-10, 10)
            else:
                result = step(10, 10)
            readings = result.readings
            n_bumps += result.bump
        reactive_bumps.append(n_bumps / n_api)

    reactive_rate = best_rate("api_reactive", n_api, reactive, args.repeats)

    n = 64
    batch = BatchSimulator(world, n, rng=np.random.default_rng(args.seed + 1))
    k = args.batch_ticks
    offsets = rng.integers(0, args.ticks - k, n)
    batch_lefts = np.stack([lefts[o : o + k] for o in offsets], axis=1)
    batch_rights = np.stack([rights[o : o + k] for o in offsets], axis=1)
    poses = np.array([start(i) for i in range(n)])
    batch.reset(poses)
    batch.run(batch_lefts[:10], batch_rights[:10])

    def batched() -> None:
        batch.reset(poses)
        batch.run(batch_lefts, batch_rights)

    schedule_rate = best_rate("batch64_schedule", n * k, batched, args.repeats)
    schedule_bumps = batch.bump_count / (n * k)

    chunk = 20
    fresh = np.array([start(int(i)) for i in rng.integers(0, world.n_states, 4 * n * k // chunk)])
    moving_bumps: list[float] = []

    def moving() -> None:
        batch.reset(poses)
        used = 0
        total_bumps = 0
        for t0 in range(0, k, chunk):
            before = batch.poses
            last = batch.run(batch_lefts[t0 : t0 + chunk], batch_rights[t0 : t0 + chunk])
            moved = np.hypot(*(last.poses[:, :2] - before[:, :2]).T)
            stuck = np.flatnonzero(last.bumps & (moved < 5.0))
            if stuck.size:
                total_bumps += batch.bump_count
                batch.place(stuck, fresh[used : used + stuck.size])
                batch.bump_count = 0
                used = (used + stuck.size) % (fresh.shape[0] - n)
        moving_bumps.append((total_bumps + batch.bump_count) / (n * k))

    batch_rate = best_rate("batch64", n * k, moving, args.repeats)

    # The kernel alone in the moving batch's situation: blocks of 20 ticks from fresh random
    # poses, the random rows drawn beforehand (no Python between the ticks of a block).
    n_blocks = 30
    kernel_blocks = []
    for _ in range(n_blocks):
        batch.reset(np.array([start(int(i)) for i in rng.integers(0, world.n_states, n)]))
        o = rng.integers(0, args.ticks - chunk, n)
        kernel_blocks.append(
            (
                batch._states.copy(),
                np.ascontiguousarray(np.stack([lefts[j : j + chunk] for j in o], axis=1)),
                np.ascontiguousarray(np.stack([rights[j : j + chunk] for j in o], axis=1)),
                rng.random((chunk, n, kernels.UNIFORMS_PER_TICK)),
            )
        )

    def kernel_only() -> None:
        for states, block_lefts, block_rights, rand in kernel_blocks:
            kernels.run_batch(
                batch._field, batch._model, states.copy(), block_lefts, block_rights, rand
            )

    kernel_rate = best_rate("batch64_kernel", n * chunk * n_blocks, kernel_only, 3 * args.repeats)

    def batched_api() -> None:
        batch.reset(poses)
        for t in range(min(k, 1000)):
            batch.step(batch_lefts[t], batch_rights[t])

    batch_api_rate = best_rate("batch64_api", n * min(k, 1000), batched_api, args.repeats)

    print(
        json.dumps(
            {
                "single_compiled_steps_per_s": round(single_rate),
                "batch64_robot_steps_per_s": round(batch_rate),
                "batch64_bump_fraction": round(float(np.mean(moving_bumps)), 3),
                "batch64_kernel_robot_steps_per_s": round(kernel_rate),
                "batch64_schedule_robot_steps_per_s": round(schedule_rate),
                "batch64_schedule_bump_fraction": round(schedule_bumps, 3),
                "python_api_steps_per_s": round(api_rate),
                "batch64_python_api_robot_steps_per_s": round(batch_api_rate),
                "python_api_reactive_steps_per_s": round(reactive_rate),
                "reactive_bump_fraction": round(float(np.mean(reactive_bumps)), 3),
                "wall_clock_steps_per_s": {key: round(v) for key, v in WALL.items()},
                "map": world.name,
                "bump_fraction": round(float(np.mean(bumps)), 3),
                "ticks": args.ticks,
            }
        )
    )


if __name__ == "__main__":
    main()
