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

:func:`build` (``twolayer compile``) compiles the kernels that the pipeline calls from Python
ahead of time instead, into one module that later processes load in place of numba's JIT
(:mod:`twolayer.sim._compiled`).
"""

from __future__ import annotations

import os
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from twolayer.sim import _compiled

__all__ = ["build", "compile_kernels", "kernels_cached"]


def _dispatchers(collect_only: bool) -> list[Any]:
    from twolayer.arch import behaviour_run, loop

    collection = behaviour_run._behaviour_loop
    return [collection] if collect_only else [collection, loop._tick_loop]


def kernels_cached(*, collect_only: bool = False) -> bool | None:
    """Whether numba's cache holds the loop kernels of the current source (only the
    collection's with ``collect_only``; None: unknown, e.g. a numba version whose cache is
    laid out differently). True as well when the module compiled ahead of time for the
    current sources is there (then they are not compiled)."""
    if _compiled.ready():
        return True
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


def build(directory: Path | None = None) -> Path:
    """Compile the kernels that the pipeline calls from Python (:data:`~twolayer.sim.
    _compiled.EXPORTS`) ahead of time, with ``numba.pycc`` (which needs a C compiler), into
    :func:`~twolayer.sim._compiled.module_path` of ``directory`` (default: the cache folder,
    :func:`twolayer.stamps.cache_dir`); returns the path.

    The argument types are those of :func:`compile_kernels`'s calls (the JIT's, so the types
    of a ``twolayer run``), taken with numba's JIT in this process; the module and the JSON
    file of the arguments' fingerprints are built in a temporary folder and moved into
    place, the fingerprints first, so a process that finds the module finds them too.
    """
    _compiled.use_jit()
    _compiled._state.capture = {}
    try:
        compile_kernels()
        captured = _compiled._state.capture
    finally:
        _compiled._state.capture = None
    missing = [n for n in _compiled.EXPORTS if n not in captured]
    if missing:
        raise RuntimeError(f"the warm-up did not call {', '.join(missing)}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from numba.pycc import CC
    target = _compiled.module_path(directory)
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent, prefix=".build-") as tmp:
        cc = CC(_compiled.module_name())
        cc.output_dir = tmp
        for name in _compiled.EXPORTS:
            types, _ = captured[name]
            dispatcher = _compiled.dispatcher(name)
            cc.export(name, dispatcher.overloads[types].signature)(dispatcher.py_func)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cc.compile()
        prints = Path(tmp) / "fingerprints.json"
        prints.write_text(
            _compiled.fingerprints({n: f for n, (_, f) in captured.items()}), encoding="utf-8"
        )
        os.replace(prints, _compiled.fingerprints_path(target))
        os.replace(Path(tmp) / Path(cc.output_file).name, target)
    return target
