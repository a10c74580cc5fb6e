"""``twolayer run`` and its stage commands ``collect``, ``plan``, ``train``, ``evaluate``.

``twolayer run [--map MAP] [--seed S] [-o DIR] [--quick]`` estimates the model, solves the
POMDP, trains the RL behaviours, evaluates them against the hand-coded ones, prints the
table and writes DIR (``model.POMDP``, ``dwell.npz``, ``policy.alpha``, ``qtables.npz``,
``metrics.json``, ``trajectories.png``, ``episode.gif``). Each stage command reads and writes
the same files of DIR, so one part can be swapped for a user's own (a ``.POMDP`` model, an
``.alpha`` policy, Q-tables). See docs/pipeline.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

from twolayer.cli._args import at_least, number, seed, whole
from twolayer.errors import InputError
from twolayer.outdir import check_folder, lock_folder

__all__ = ["register"]


_count = at_least(0)
_positive = at_least(1)
_float = number


def _workers(text: str) -> int:
    value = whole(text)
    if value == 0 or value < -1:
        raise argparse.ArgumentTypeError(f"expected >= 1 or -1 (all cores), got {value}")
    return value


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--map", default="default", help="preset name or map file (default: default)")
    p.add_argument("--seed", type=seed, default=0, help="root seed of every stage (default: 0)")
    p.add_argument(
        "-o",
        "--out",
        type=Path,
        default=Path("twolayer-run"),
        help="output folder (default: twolayer-run)",
    )
    p.add_argument("--quick", action="store_true", help="a smoke-test budget for every stage")
    p.add_argument(
        "--profile",
        choices=("default", "paper"),
        default="default",
        help="the system: default (the best measured) or paper (as Pyeatt & Howe publish it)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def _collect_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("collection")
    g.add_argument("--trials", type=_positive, help="runs per state and action (default: 10)")
    g.add_argument("--timeout", type=_positive, help="ticks before a run stops (default: 400)")
    g.add_argument("--workers", type=_workers, help="worker processes (-1: all cores)")
    g.add_argument("--threshold", type=_float, help="coder threshold [raw IR units]")
    g.add_argument("--combine", choices=("max", "mean"), help="how a pair is combined")


def _plan_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("planning")
    g.add_argument(
        "--solver",
        help="POMDP solver: incprune (default), witness, enum, pbvi, perseus, sarsop, qmdp, fib",
    )
    g.add_argument("--epsilon", type=_float, help="the solver's epsilon")
    g.add_argument("--time-limit", type=_float, help="seconds for the solver")


def _train_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("training")
    g.add_argument("--passes", type=_count, help="passes over the 64 starts (default: 10)")
    g.add_argument("--train-ticks", type=_positive, help="ticks per training attempt")


def _evaluate_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("evaluation")
    g.add_argument("--max-ticks", type=_positive, help="ticks per attempt (default: 5000)")
    g.add_argument("--max-restarts", type=_count, help="restarts per start (default: 3)")
    g.add_argument("--impairment", type=_float, default=0.0, help="sensor impairment f, 0..0.5")
    g.add_argument(
        "--impairment-mode", choices=("scale", "range"), default="scale", help="how f acts"
    )
    g.add_argument(
        "--actuator-delta",
        type=_count,
        default=0,
        help="intermittent right-motor failure delta (1 mild, 2 severe)",
    )
    g.add_argument("--no-figures", action="store_true", help="skip the PNG and the GIF")


def _compile_ahead(args: argparse.Namespace) -> int:
    from twolayer.arch import warmup
    from twolayer.cli._compile import compile_ahead
    from twolayer.sim import _compiled

    path = _compiled.module_path()
    return compile_ahead(
        path,
        path.is_file() and _compiled.fingerprints_path(path).is_file() and not args.force,
        "the pipeline's kernels ahead of time (about 55 s of CPU, 20 s when numba's cache "
        "holds them)",
        warmup.build,
        "runs",
    )


def register(groups: argparse._SubParsersAction) -> None:
    """Add ``run``, ``collect``, ``plan``, ``train``, ``evaluate`` and ``compile``."""
    specs = (
        ("run", "the whole pipeline, then the RL vs hand-coded table", _run, "cpte"),
        ("collect", "collect data and estimate the model (model.POMDP, dwell.npz)", _collect, "c"),
        ("plan", "solve model.POMDP (policy.alpha)", _plan, "p"),
        ("train", "train the RL behaviours (qtables.npz)", _train, "t"),
        ("evaluate", "RL vs hand-coded trials (metrics.json, figures)", _evaluate, "e"),
    )
    options = {
        "c": _collect_options,
        "p": _plan_options,
        "t": _train_options,
        "e": _evaluate_options,
    }
    for name, help_text, func, which in specs:
        p = groups.add_parser(name, help=help_text, description=help_text)
        _common(p)
        for key in which:
            options[key](p)
        p.set_defaults(func=func)
    p = groups.add_parser(
        "compile",
        help="compile the pipeline's kernels ahead of time (runs then skip numba's JIT)",
        description="Build the extension module of the simulator, collection, particle "
        "filter and controller kernels that a run calls (numba.pycc; needs a C compiler, "
        "about 55 s of CPU) into $TWOLAYER_CACHE_DIR (default ~/.cache/twolayer), named "
        "by the hash of the kernels' sources. Later runs call it instead of compiling "
        "those kernels or loading them from numba's cache; after a change to those sources "
        "it is not used until it is built again. SARSOP's kernels: twolayer pomdp compile.",
    )
    p.add_argument("--force", action="store_true", help="build even if it is up to date")
    p.set_defaults(func=_compile_ahead)


def _given(args: argparse.Namespace, name: str) -> Any:
    return getattr(args, name, None)


def config_from_args(args: argparse.Namespace) -> Any:
    """The :class:`~twolayer.arch.pipeline.PipelineConfig` of the command line."""
    from twolayer.arch.collect import available_cores
    from twolayer.arch.config import CoderConfig
    from twolayer.arch.pipeline import profile_config
    from twolayer.arch.plan import PlanConfig
    from twolayer.sim.faults import Faults

    cfg = profile_config(
        getattr(args, "profile", "default"), args.map, args.seed, quick=bool(args.quick)
    )
    workers = _given(args, "workers")
    cores = available_cores()
    if workers is not None and workers > cores:
        _log(f"twolayer: --workers {workers} is more than the {cores} cores here: using {cores}")
        args.workers = cores
    collect = cfg.collect
    for name in ("trials", "timeout", "workers"):
        if _given(args, name) is not None:
            collect = dataclasses.replace(collect, **{name: _given(args, name)})
    ctl = cfg.controller
    coder = {}
    if _given(args, "threshold") is not None:
        coder["threshold"] = args.threshold
    if _given(args, "combine") is not None:
        coder["combine"] = args.combine
    if coder:
        ctl = dataclasses.replace(ctl, coder=dataclasses.replace(ctl.coder, **coder))
    plan = cfg.plan
    if _given(args, "solver") is not None and args.solver != plan.solver:
        plan = PlanConfig(solver=args.solver, time_limit=plan.time_limit)
    if _given(args, "epsilon") is not None:
        plan = dataclasses.replace(plan, epsilon=args.epsilon)
    if _given(args, "time_limit") is not None:
        plan = dataclasses.replace(plan, time_limit=args.time_limit)
    train = cfg.train
    if _given(args, "passes") is not None:
        train = dataclasses.replace(train, passes=args.passes)
    if _given(args, "train_ticks") is not None:
        train = dataclasses.replace(train, max_ticks=args.train_ticks)
    ev = cfg.evaluate
    if _given(args, "max_ticks") is not None:
        ev = dataclasses.replace(ev, max_ticks=args.max_ticks)
    if _given(args, "max_restarts") is not None:
        ev = dataclasses.replace(ev, max_restarts=args.max_restarts)
    if hasattr(args, "impairment"):
        faults = Faults(
            impairment=args.impairment,
            impairment_mode=args.impairment_mode,
            actuator_delta=(0, args.actuator_delta),
        )
        ev = dataclasses.replace(ev, faults=faults)
    assert isinstance(ctl.coder, CoderConfig)
    return dataclasses.replace(
        cfg, collect=collect, controller=ctl, plan=plan, train=train, evaluate=ev
    )


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _need(out: Path, *names: str) -> None:
    missing = [n for n in names if not (out / n).is_file()]
    if missing:
        raise InputError(
            f"{out / missing[0]} is missing: run the earlier stage first "
            "(twolayer collect, plan, train) or put your own file there"
        )


FIRST_COMPILE = (
    "twolayer: compiling the simulator and controller kernels: the first run only "
    "(about 35 s of CPU), later runs load them from numba's cache"
)


def _compile(*, collect_only: bool) -> None:
    """Compile (or load) the loop kernels before any progress bar starts, saying so in one
    line when they are compiled."""
    from twolayer.arch.warmup import compile_kernels, kernels_cached

    if kernels_cached(collect_only=collect_only) is False:
        _log(FIRST_COMPILE)
    compile_kernels(collect_only=collect_only)


def _locked(stage: Any, kernels: str | None = "all") -> Any:
    """``stage(args, cfg)`` as the one writer of ``args.out`` (checked before any work),
    after compiling the ``kernels`` it needs (``"all"``, ``"collect"`` or None)."""

    def run(args: argparse.Namespace) -> int:
        check_folder(args.out)
        cfg = config_from_args(args)
        with lock_folder(args.out):
            if kernels is not None:
                from twolayer.sim import read_map

                read_map(cfg.map)  # a bad map is reported before the kernels compile
                _compile(collect_only=kernels == "collect")
            return int(stage(args, cfg))

    return run


def _run_all(args: argparse.Namespace, cfg: Any) -> int:
    from twolayer.experiments.report import format_table, run_pipeline

    metrics = run_pipeline(args.out, cfg, progress=not args.no_progress, log=_log)
    print(format_table(metrics))
    print(f"results in {args.out}")
    return 0


_run = _locked(_run_all)


def _collect_stage(args: argparse.Namespace, cfg: Any) -> int:
    from twolayer.arch.pipeline import collect_stage

    model = collect_stage(args.out, cfg, progress=not args.no_progress)
    print(
        f"{model.n_states}-state model from {cfg.collect.trials} trials: "
        f"{args.out / 'model.POMDP'}, {args.out / 'dwell.npz'}"
    )
    return 0


_collect = _locked(_collect_stage, "collect")


def _plan_stage(args: argparse.Namespace, cfg: Any) -> int:
    from twolayer.arch.pipeline import plan_stage

    _need(args.out, "model.POMDP", "dwell.npz")
    s = plan_stage(args.out, cfg).summary()
    bound = "n/a" if s["error_bound"] is None else f"{s['error_bound']:.4g}"
    print(
        f"{s['solver']}: {s['vectors']} vectors, {s['iterations']} iterations in "
        f"{s['solve_seconds']:.2f} s, converged {s['converged']}, error bound {bound}; "
        f"{args.out / 'policy.alpha'}"
    )
    return 0


_plan = _locked(_plan_stage, None)


def _train_stage(args: argparse.Namespace, cfg: Any) -> int:
    from twolayer.arch.pipeline import train_stage

    _need(args.out, "model.POMDP", "dwell.npz", "policy.alpha")
    train_stage(args.out, cfg, progress=not args.no_progress)
    print(f"training passes {cfg.train.passes}: {args.out / 'qtables.npz'}")
    return 0


_train = _locked(_train_stage)


def _evaluate_stage(args: argparse.Namespace, cfg: Any) -> int:
    from twolayer.experiments.report import format_table, report_stage
    from twolayer.experiments.trial import evaluate_stage

    _need(args.out, "model.POMDP", "dwell.npz", "policy.alpha", "qtables.npz")
    metrics = evaluate_stage(args.out, cfg, progress=not args.no_progress)
    if not args.no_figures:
        report_stage(args.out, cfg)
    print(format_table(metrics))
    return 0


_evaluate = _locked(_evaluate_stage)
