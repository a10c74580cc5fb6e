"""Compiling the pipeline's numba kernels before the work that needs them.

The loop kernels (:func:`twolayer.arch.behaviour_run.run_behaviour` for the collection,
:func:`~twolayer.arch.loop.run_episode` for training, evaluation and the report) are compiled
on their first call and then kept in numba's on-disk cache (``cache=True``). Without a cache
the first call takes 10-30 s per kernel, which a progress bar would count as the first item's
time (an hour-long estimate). :func:`kernels_cached` tells the caller whether that is ahead, so
that it can say so in one line; :func:`compile_kernels` makes those first calls on a
one-state, one-tick problem, with the argument types of the real ones, so that every
progress bar afterwards measures only the work. docs/pipeline.md gives the measured first and
later run times and the options tried.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["compile_kernels", "kernels_cached"]


def _dispatchers(collect_only: bool) -> list[Any]:
    from twolayer.arch import behaviour_run, loop

    collection = behaviour_run._behaviour_loop
    return [collection] if collect_only else [collection, loop._tick_loop]


def kernels_cached(*, collect_only: bool = False) -> bool | None:
    """Whether numba's cache holds the loop kernels of the current source (only the
    collection's with ``collect_only``; None: unknown, e.g. a numba version whose cache is
    laid out differently)."""
    try:
        # numba's cache index of a dispatcher: empty when missing or stale for this source.
        return all(bool(d._cache._cache_file._load_index()) for d in _dispatchers(collect_only))
    except (AttributeError, OSError, EOFError, ValueError):
        return None


def compile_kernels(*, collect_only: bool = False) -> None:
    """Call every loop kernel once (compiling it, or loading it from the cache): a
    one-tick collection run from state 0 of the empty map, then (unless ``collect_only``)
    one-tick episodes of the hand-coded and the RL controller, recorded and not."""
    from twolayer.arch.collect import CollectConfig, collect
    from twolayer.arch.estimate import estimate
    from twolayer.arch.pipeline import Controller, PipelineConfig
    from twolayer.pomdp import AlphaVectorPolicy
    from twolayer.rl.qlearning import QTables
    from twolayer.sim import load_map
    from twolayer.sim.faults import Faults

    world = load_map("empty")
    ctl = PipelineConfig().controller
    data = collect(
        world,
        CollectConfig(trials=1, timeout=1, states=(0,)),
        hand_config=ctl.hand,
        coder_config=ctl.coder,
    )
    if collect_only:
        return
    model = estimate(data, world.goal_state, coder=ctl.coder)
    # Two vectors: the loop copies them into a writable array, as it does for real policies
    # (one vector would reach the kernel read-only: another specialisation).
    policy = AlphaVectorPolicy(np.zeros((2, world.n_states)), np.zeros(2, dtype=np.int64))
    tables = QTables.initial(ctl.q)
    rng = np.random.default_rng(0)
    pose = world.sample_pose(0, rng)
    for low, q in (("rl", tables), ("hand", None)):
        controller = Controller(model.event_model(), policy, low, q, ctl)
        for record in (False, True):
            controller.episode(world, Faults(), pose, rng, max_ticks=1, learn=True, record=record)
