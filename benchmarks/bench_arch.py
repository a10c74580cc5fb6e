"""Speed of the two-layer architecture; prints one JSON line.

The workload is the default profile's system of one seed, built as ``twolayer run`` builds
it (collection with ``--trials`` hand-coded runs per state and behaviour, default 10, on one
worker; the default planning solve; 10 training passes from fresh tables), in a temporary
folder, once per process.

``loop_ticks_per_s``: the whole controller loop (simulator + coder + particle tracker +
policy + Q(λ) learning: the RL low level with its trained tables, learning on, as in the
experiments' trials) on one core, over episodes from all 64 start states of the default map,
after a warm-up that compiles the kernels, by CPU time (the machine is shared);
``loop_ticks_per_s_fresh``: the same from fresh tables (the first pass of training: the
modules press against walls and the particles collide, which costs more per tick);
``loop_ticks_per_s_hand``: the hand-coded low level; ``loop_ticks_per_s_replan_every_tick``:
the trained RL system with the policy product on every tick. The policy is the planned one,
its vectors repeated (each copy lowered by 1e-6, so the choices stay the same) up to
``--vectors`` alpha vectors: the cost of the policy step grows with their number.
``loop_particle_updates_per_tick``: the particles the tracker steps (moves and weighs) per
tick in the first figure's workload, one run: the work behind its time, which does not
depend on the machine (the same seed gives the same number), so a time from another
machine can be compared through it (docs/notes/2026-12-25-loop-speed.md).
``solve_seconds`` (with ``solve_error_bound`` and ``solve_vectors``): the pipeline's default
planning solve of that model (``benchmarks/bench_arch_solve.py`` compares solvers).

Each figure is one function (``figure_*``); add a figure by adding a function and its key to
``FIGURES``.

Run: ``taskset -c 0 python benchmarks/bench_arch.py [--ticks N] [--vectors K]``
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import inspect
import json
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from twolayer.arch.config import ControllerConfig, Replan
from twolayer.arch.estimate import EstimatedModel
from twolayer.arch.loop import run_episode
from twolayer.arch.pipeline import (
    PipelineConfig,
    collect_stage,
    load_inputs,
    load_qtables,
    plan_stage,
    train_stage,
)
from twolayer.arch.plan import PlanResult
from twolayer.pomdp import AlphaVectorPolicy
from twolayer.rl import QTables
from twolayer.sim import load_map


@dataclasses.dataclass(frozen=True, eq=False)
class Built:
    """One seed's default system: model, planned policy, controller and trained tables."""

    model: EstimatedModel
    policy: AlphaVectorPolicy
    controller: ControllerConfig
    tables: QTables
    plan: PlanResult


@functools.cache
def built(trials: int, seed: int) -> Built:
    """The default profile's system of ``seed`` (collect on one worker, plan, train), built
    once per process in a temporary folder."""
    base = PipelineConfig.default(seed=seed)
    config = dataclasses.replace(
        base, collect=dataclasses.replace(base.collect, trials=trials, workers=1, seed=seed)
    )
    with tempfile.TemporaryDirectory(prefix="bench-arch-") as tmp:
        folder = Path(tmp)
        collect_stage(folder, config)
        result = plan_stage(folder, config)
        train_stage(folder, config)
        model, policy, ctl = load_inputs(folder, config)
        tables = load_qtables(folder)
    return Built(model, policy, ctl, tables, result)


_WORK: dict[tuple[Any, ...], tuple[int, int]] = {}
"""(ticks, particles stepped) of each workload :func:`loop_run` ran: the same on every run."""


def _work_key(**workload: Any) -> tuple[Any, ...]:
    """:func:`loop_run`'s arguments for ``workload``, its defaults filled in: the key of
    :data:`_WORK`."""
    bound = inspect.signature(loop_run).bind(**workload)
    bound.apply_defaults()
    return tuple(bound.arguments.values())


def loop_run(
    ticks: int = 200_000,
    n_vectors: int = 64,
    seed: int = 0,
    replan: str = "event",
    low_level: str = "rl",
    trials: int = 10,
    fresh: bool = False,
) -> tuple[int, float, int]:
    """The loop's workload (see the module docstring): (ticks run, CPU seconds, particles the
    tracker stepped); ``replan`` as in :class:`ControllerConfig` (``"tick"``: the policy
    product on every tick)."""
    world = load_map("default")
    system = built(trials, seed)
    config = dataclasses.replace(system.controller, replan=Replan(replan))
    model = system.model.event_model()
    vectors = np.asarray(system.policy.vectors)
    actions = np.asarray(system.policy.actions)
    rng = np.random.default_rng(seed)
    reps = max(1, -(-n_vectors // len(vectors)))
    vectors = (
        np.repeat(vectors, reps, axis=0)[:n_vectors] - 1e-6 * (np.arange(n_vectors) % reps)[:, None]
    )
    actions = np.repeat(actions, reps)[:n_vectors]
    tables: QTables | None = None
    if low_level == "rl":
        tables = QTables.initial(config.q) if fresh else system.tables.copy()
    warm = world.sample_pose(0, rng)
    run_episode(world, None, model, vectors, actions, low_level, tables, config,
                start_pose=warm, rng=rng, max_ticks=50)  # fmt: skip
    done = 0
    elapsed = 0.0
    updates = 0
    start = 0
    while done < ticks:
        pose = world.sample_pose(start % world.n_states, rng)
        t0 = time.process_time()
        r = run_episode(world, None, model, vectors, actions, low_level, tables, config,
                        start_pose=pose, rng=rng, max_ticks=min(5000, ticks - done))  # fmt: skip
        elapsed += time.process_time() - t0
        done += r.ticks
        updates += r.particle_updates
        start += 1
    key = _work_key(
        ticks=ticks, n_vectors=n_vectors, seed=seed, replan=replan, low_level=low_level,
        trials=trials, fresh=fresh,
    )  # fmt: skip
    _WORK[key] = (done, updates)
    return done, elapsed, updates


def figure_loop_ticks_per_s(**workload: Any) -> float:
    """Ticks per second of the full controller loop (:func:`loop_run`'s workload, by its
    keywords)."""
    done, elapsed, _ = loop_run(**workload)
    return done / elapsed


def figure_loop_particle_updates_per_tick(
    ticks: int = 200_000, n_vectors: int = 64, seed: int = 0, trials: int = 10
) -> float:
    """Particles the tracker steps per tick in the trained RL loop: the work behind
    ``loop_ticks_per_s``, the same on every machine for a seed (taken from that figure's
    run when it ran, else run once)."""
    workload: dict[str, Any] = {
        "ticks": ticks,
        "n_vectors": n_vectors,
        "seed": seed,
        "trials": trials,
    }
    key = _work_key(**workload)
    if key not in _WORK:
        loop_run(**workload)
    done, updates = _WORK[key]
    return updates / done


def solve_figures(trials: int = 10, seed: int = 0) -> dict[str, float]:
    """The pipeline's default planning solve of the built system's model: seconds, the
    solver's error bound and the vectors."""
    stats = built(trials, seed).plan.solution.stats
    return {
        "solve_seconds": float(stats.seconds),
        "solve_error_bound": float(stats.error_bound) if stats.error_bound is not None else -1.0,
        "solve_vectors": float(stats.vectors),
    }


def _workload(args: argparse.Namespace) -> dict[str, Any]:
    """The command line's workload, as :func:`loop_run`'s keywords."""
    return {
        "ticks": args.ticks,
        "n_vectors": args.vectors,
        "seed": args.seed,
        "trials": args.trials,
    }


def best_of(repeats: int, measure: Callable[[], float]) -> float:
    """The highest of ``repeats`` measurements of a rate (each over the same episodes): the
    least disturbed by other work on a shared machine."""
    return max(measure() for _ in range(max(1, repeats)))


FIGURES: dict[str, Callable[[argparse.Namespace], float]] = {
    "loop_ticks_per_s": lambda a: best_of(
        a.repeats, lambda: figure_loop_ticks_per_s(**_workload(a))
    ),
    "loop_ticks_per_s_fresh": lambda a: best_of(
        a.repeats, lambda: figure_loop_ticks_per_s(**_workload(a), fresh=True)
    ),
    "loop_ticks_per_s_hand": lambda a: best_of(
        a.repeats, lambda: figure_loop_ticks_per_s(**_workload(a), low_level="hand")
    ),
    "loop_ticks_per_s_replan_every_tick": lambda a: best_of(
        a.repeats, lambda: figure_loop_ticks_per_s(**_workload(a), replan="tick")
    ),
    "loop_particle_updates_per_tick": lambda a: figure_loop_particle_updates_per_tick(
        **_workload(a)
    ),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=200_000)
    parser.add_argument("--vectors", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    args = parser.parse_args()
    out = {key: round(fn(args), 1) for key, fn in FIGURES.items()}
    out.update({k: round(v, 2) for k, v in solve_figures(args.trials, args.seed).items()})
    print(json.dumps(out))


if __name__ == "__main__":
    main()
