"""``twolayer reproduce`` and ``twolayer report``: the paper's §5 (and beyond) as sweeps.

``twolayer reproduce fig3|fig4|all|beyond|sensors|motor-left|threshold ... [--seeds N]
[--first-seed S] [--workers K] [--scheduler ADDR] [--quick] [--map MAP] [--profile NAME]
-o DIR`` runs or resumes the sweep into DIR (``results.sqlite``, the per-seed architectures
under ``seeds/``), then writes ``trials.csv``, the figures and ``report.md``.
``twolayer report DIR`` writes them again from the database alone. See docs/experiments.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from twolayer.cli._args import at_least

__all__ = ["register"]

_NAMES = ("fig3", "fig4", "all", "beyond", "sensors", "motor-left", "threshold")


def _workers(text: str) -> int:
    value = at_least(-1)(text)
    if value == 0:
        raise argparse.ArgumentTypeError("expected >= 1 or -1 (all cores), got 0")
    return value


def register(groups: argparse._SubParsersAction) -> None:
    """Add ``reproduce`` and ``report``."""
    text = "run (or resume) the paper's experiments, then their figures and report"
    p = groups.add_parser("reproduce", help=text, description=text)
    p.add_argument(
        "experiments",
        nargs="+",
        metavar="EXPERIMENT",
        help=f"one or more of {', '.join(_NAMES)} (all = fig3 + fig4; beyond = the other three)",
    )
    p.add_argument("--seeds", type=int, default=None, help="seeds (default: 10; --quick: 2)")
    p.add_argument("--first-seed", type=int, default=0, help="the first seed (default: 0)")
    p.add_argument(
        "--workers", type=_workers, default=1, help="local worker processes (-1: all cores)"
    )
    p.add_argument("--scheduler", metavar="ADDR", help="a Dask scheduler (tcp://host:8786)")
    p.add_argument("--quick", action="store_true", help="a reduced budget (under 2 minutes)")
    p.add_argument("--map", default="default", help="preset name or map file (default: default)")
    p.add_argument(
        "--profile",
        default="default",
        help="the system: default (the best measured), paper (as published) or adaptive "
        "(default, its model re-estimated and re-planned every 5 trials); default: default",
    )
    p.add_argument(
        "--smooth", type=at_least(0), default=0, help="moving mean over N points in the figures"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("-o", "--out", type=Path, required=True, help="output folder")
    p.set_defaults(func=_reproduce)

    text = "redraw the figures and the report of a reproduce folder from its database"
    r = groups.add_parser("report", help=text, description=text)
    r.add_argument("folder", type=Path, help="the output folder of twolayer reproduce")
    r.add_argument(
        "--smooth", type=at_least(0), default=0, help="moving mean over N points in the figures"
    )
    r.set_defaults(func=_report)


def _reproduce(args: argparse.Namespace) -> int:
    from twolayer.experiments.reproduce import reproduce

    seeds = args.seeds if args.seeds is not None else (2 if args.quick else 10)
    summary = reproduce(
        args.out,
        args.experiments,
        seeds=seeds,
        first_seed=args.first_seed,
        workers=args.workers,
        scheduler=args.scheduler,
        quick=args.quick,
        map=args.map,
        profile=args.profile,
        progress=not args.no_progress,
        argv=sys.argv[1:],
        smooth_window=args.smooth,
        log=lambda m: print(m, file=sys.stderr, flush=True),
    )
    print(
        f"{summary.ran} tasks run, {summary.skipped} already stored; "
        f"results in {args.out} (report.md, trials.csv, results.sqlite)"
    )
    return 0


def _report(args: argparse.Namespace) -> int:
    from twolayer.experiments.reproduce import write_outputs

    paths = write_outputs(args.folder, smooth_window=args.smooth)
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0
