"""Speed of the two-layer architecture; prints one JSON line.

``loop_ticks_per_s``: the whole controller loop (simulator + coder + particle tracker +
policy + Q-learning: the RL low level, learning on, its tables starting from the hand-coded
behaviours as training does) on one core, over episodes from all 64 start states of the
default map, after a warm-up that compiles the kernels, by CPU time (the machine is shared);
``loop_ticks_per_s_hand``: the same with the hand-coded low level. The event model is
estimated as the pipeline does (``--trials`` hand-coded runs per state and behaviour, default
10, one worker) and the policy is the QMDP vectors of its planning POMDP, padded to
``--vectors`` alpha vectors (the cost of the policy step grows with their number).
``solve_seconds`` (with ``solve_error_bound`` and ``solve_vectors``): the pipeline's default
planning solve of that model's planning POMDP (``benchmarks/bench_arch_solve.py`` compares
solvers).

Each figure is one function (``figure_*``); add a figure by adding a function and its key to
``FIGURES``.

Run: ``taskset -c 0 python benchmarks/bench_arch.py [--ticks N] [--vectors K]``
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from collections.abc import Callable

import numpy as np

from twolayer.arch.behaviours import hand_prior_tables
from twolayer.arch.collect import CollectConfig, collect
from twolayer.arch.config import ControllerConfig
from twolayer.arch.estimate import EstimatedModel, estimate
from twolayer.arch.loop import run_episode
from twolayer.arch.plan import PlanConfig, plan
from twolayer.pomdp import POMDP
from twolayer.pomdp.solvers import make_solver
from twolayer.rl import QTables
from twolayer.sim import load_map


@functools.cache
def estimated(trials: int, seed: int) -> EstimatedModel:
    """The default map's model of ``trials`` collection trials with the default controller
    (as ``twolayer collect`` estimates it), collected once per process."""
    world = load_map("default")
    config = ControllerConfig()
    data = collect(
        world,
        CollectConfig(trials=trials, workers=1, seed=seed),
        hand_config=config.hand,
        coder_config=config.coder,
    )
    return estimate(data, world.goal_state, coder=config.coder)


def qmdp_policy(pomdp: POMDP) -> tuple[np.ndarray, np.ndarray]:
    """QMDP alpha vectors of a planning POMDP."""
    sol = make_solver("qmdp").solve(pomdp)
    return np.asarray(sol.policy.vectors), np.asarray(sol.policy.actions)


def figure_loop_ticks_per_s(
    ticks: int = 200_000,
    n_vectors: int = 64,
    seed: int = 0,
    replan: str = "event",
    low_level: str = "rl",
    trials: int = 10,
) -> float:
    """Ticks per second of the full controller loop (see the module docstring); ``replan``
    as in :class:`ControllerConfig` (``"tick"``: the policy product on every tick)."""
    world = load_map("default")
    config = ControllerConfig(replan=replan)
    est = estimated(trials, seed)
    model = est.event_model()
    vectors, actions = qmdp_policy(est.pomdp)
    rng = np.random.default_rng(seed)
    reps = max(1, -(-n_vectors // len(vectors)))
    vectors = np.tile(vectors, (reps, 1))[:n_vectors] - 1e-6 * np.arange(n_vectors)[:, None]
    actions = np.tile(actions, reps)[:n_vectors]
    tables: QTables | None = None
    if low_level == "rl":
        tables = hand_prior_tables(config.hand, config.q)
    warm = world.sample_pose(0, rng)
    run_episode(world, None, model, vectors, actions, low_level, tables, config,
                start_pose=warm, rng=rng, max_ticks=50)  # fmt: skip
    done = 0
    elapsed = 0.0
    start = 0
    while done < ticks:
        pose = world.sample_pose(start % world.n_states, rng)
        t0 = time.process_time()
        r = run_episode(world, None, model, vectors, actions, low_level, tables, config,
                        start_pose=pose, rng=rng, max_ticks=min(5000, ticks - done))  # fmt: skip
        elapsed += time.process_time() - t0
        done += r.ticks
        start += 1
    return done / elapsed


def solve_figures(trials: int = 10, seed: int = 0) -> dict[str, float]:
    """The pipeline's default planning solve (incremental pruning) of the planning POMDP
    estimated from ``trials`` collection trials: seconds and the solver's error bound."""
    result = plan(estimated(trials, seed).pomdp, PlanConfig())
    stats = result.solution.stats
    return {
        "solve_seconds": float(stats.seconds),
        "solve_error_bound": float(stats.error_bound) if stats.error_bound is not None else -1.0,
        "solve_vectors": float(stats.vectors),
    }


def best_of(repeats: int, measure: Callable[[], float]) -> float:
    """The highest of ``repeats`` measurements of a rate (each over the same episodes): the
    least disturbed by other work on a shared machine."""
    return max(measure() for _ in range(max(1, repeats)))


FIGURES: dict[str, Callable[[argparse.Namespace], float]] = {
    "loop_ticks_per_s": lambda a: best_of(
        a.repeats, lambda: figure_loop_ticks_per_s(a.ticks, a.vectors, a.seed, trials=a.trials)
    ),
    "loop_ticks_per_s_hand": lambda a: best_of(
        a.repeats,
        lambda: figure_loop_ticks_per_s(
            a.ticks, a.vectors, a.seed, low_level="hand", trials=a.trials
        ),
    ),
    "loop_ticks_per_s_replan_every_tick": lambda a: best_of(
        a.repeats,
        lambda: figure_loop_ticks_per_s(a.ticks, a.vectors, a.seed, "tick", trials=a.trials),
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
