"""``twolayer pomdp ...``: inspect, solve, simulate and convert POMDP files.

``info`` prints sizes, storage and the reader's report; ``solve`` runs a registered solver
and writes ``PREFIX.alpha`` (and ``PREFIX.pg`` when the solver gives a policy graph);
``simulate`` evaluates a ``.alpha`` policy by Monte-Carlo runs; ``convert`` translates between
the ``.POMDP`` text format (``.POMDP``/``.pomdp``, optionally ``.gz``) and the ``.npz`` archive,
chosen by the output's extension. Bad input is an :class:`~twolayer.errors.InputError`, which
:func:`twolayer.cli.main` prints on one line with exit code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from twolayer.cli._args import at_least, positive_number
from twolayer.errors import InputError
from twolayer.pomdp import POMDP, make_solver
from twolayer.pomdp.evaluate import evaluate
from twolayer.pomdp.io import (
    ProbabilityNormalisedWarning,
    read_alpha,
    read_pomdp,
    save_npz,
    write_alpha,
    write_pg,
    write_pomdp,
)

__all__ = ["METHODS", "register"]

METHODS = ("enum", "witness", "incprune", "pbvi", "perseus", "sarsop", "qmdp", "fib")
"""The solver names ``--method`` accepts (each registered in :mod:`twolayer.pomdp.solvers`)."""

_TEXT_SUFFIXES = (".pomdp", ".pomdp.gz")


def _read(path: str) -> tuple[POMDP, list[warnings.WarningMessage]]:
    """The model at ``path`` and the warnings the reader gave."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = read_pomdp(path)
    return model, list(caught)


def _read_reporting(path: str) -> POMDP:
    """The model at ``path``; reader warnings go to stderr, one line each."""
    model, caught = _read(path)
    for w in caught:
        print(f"twolayer: warning: {w.message}", file=sys.stderr)
    return model


def _default_prefix(path: str) -> str:
    name = Path(path).name
    lower = name.lower()
    for suffix in (".gz", ".pomdp", ".npz"):
        if lower.endswith(suffix):
            name, lower = name[: -len(suffix)], lower[: -len(suffix)]
    return name or "policy"


def _info(args: argparse.Namespace) -> int:
    model, caught = _read(args.file)
    normalised: list[str] = []
    other: list[str] = []
    for w in caught:
        if isinstance(w.message, ProbabilityNormalisedWarning):
            normalised.extend(row.describe() for row in w.message.rows)
        else:
            other.append(str(w.message))
    if model.is_sparse:
        nnz_t = sum(int(m.nnz) for m in model.T)
        nnz_o = sum(int(m.nnz) for m in model.O)
    else:
        nnz_t = int(np.count_nonzero(model.T))
        nnz_o = int(np.count_nonzero(model.O))
    report: dict[str, Any] = {
        "file": args.file,
        "states": model.n_states,
        "actions": model.n_actions,
        "observations": model.n_observations,
        "discount": model.discount,
        "storage": "sparse" if model.is_sparse else "dense",
        "transition_nonzeros": nnz_t,
        "observation_nonzeros": nnz_o,
        "start_support": int(np.count_nonzero(model.start)),
        "reward_min": float(model.R.min()),
        "reward_max": float(model.R.max()),
        "normalised_rows": normalised,
        "warnings": other,
    }
    if args.json:
        print(json.dumps(report))
        return 0
    print(f"file          {args.file}")
    print(
        f"sizes         {model.n_states} states, {model.n_actions} actions, "
        f"{model.n_observations} observations"
    )
    print(f"discount      {model.discount!r}")
    print(f"storage       {report['storage']} ({nnz_t} T and {nnz_o} O non-zeros)")
    print(f"start         {report['start_support']} states with positive probability")
    print(f"rewards       {report['reward_min']!r} .. {report['reward_max']!r}")
    print(f"normalised    {len(normalised)} rows")
    for row in normalised[:20]:
        print(f"  {row}")
    if len(normalised) > 20:
        print(f"  ... and {len(normalised) - 20} more")
    for text in other:
        print(f"warning       {text}")
    return 0


def _solve(args: argparse.Namespace) -> int:
    model = _read_reporting(args.file)
    solver = make_solver(
        args.method,
        horizon=args.horizon,
        epsilon=args.epsilon,
        time_limit=args.time_limit,
        initial=args.initial,
        monotone=args.monotone,
    )
    solution = solver.solve(model)
    prefix = args.output if args.output is not None else _default_prefix(args.file)
    written = [f"{prefix}.alpha"]
    write_alpha(solution.policy, written[0])
    if solution.graph is not None:
        written.append(f"{prefix}.pg")
        write_pg(solution.graph, written[1])
    stats = solution.stats
    result = {
        "vectors": len(solution.policy),
        "value": solution.policy.value(model.start),
        "lower": solution.lower,
        "upper": solution.upper,
        "seconds": stats.seconds,
        "lps": stats.lps,
        "iterations": stats.iterations,
    }
    if args.json:
        print(json.dumps(result))
        return 0

    def show(x: float | None) -> str:
        return "unknown" if x is None else f"{x:.6g}"

    print(f"vectors       {result['vectors']}")
    print(f"V(b0)         {result['value']:.6g}")
    print(f"bounds        lower {show(solution.lower)}, upper {show(solution.upper)}")
    print(f"time          {stats.seconds:.3f} s, {stats.lps} LPs, {stats.iterations} iterations")
    print(f"wrote         {', '.join(written)}")
    return 0


def _simulate(args: argparse.Namespace) -> int:
    model = _read_reporting(args.file)
    policy = read_alpha(args.policy)
    ev = evaluate(
        model, policy, runs=args.runs, steps=args.steps, rng=np.random.default_rng(args.seed)
    )
    if args.json:
        print(
            json.dumps(
                {
                    "mean": ev.mean,
                    "ci95": ev.ci95,
                    "std": ev.std,
                    "runs": ev.runs,
                    "steps": ev.steps,
                    "truncation": None if np.isnan(ev.truncation) else ev.truncation,
                    "seed": args.seed,
                }
            )
        )
        return 0
    print(f"return        {ev.mean:.6g} +/- {ev.ci95:.3g} (95 % CI), std {ev.std:.6g}")
    print(f"runs          {ev.runs} of {ev.steps} steps, seed {args.seed}")
    if not np.isnan(ev.truncation):
        print(f"truncation    reward after the last step is at most {ev.truncation:.3g}")
    return 0


def _convert(args: argparse.Namespace) -> int:
    out = args.output
    lower = out.lower()
    if lower.endswith(".npz"):
        model = _read_reporting(args.input)
        save_npz(model, out)
    elif lower.endswith(_TEXT_SUFFIXES):
        model = _read_reporting(args.input)
        write_pomdp(model, out)
    else:
        raise InputError(f"{out}: unknown output format; use .npz, .POMDP or .POMDP.gz (any case)")
    kind = "sparse" if model.is_sparse else "dense"
    print(f"wrote {out} ({model.n_states} states, {kind})")
    return 0


_positive_int = at_least(1)
_positive_float = positive_number


def register(groups: argparse._SubParsersAction) -> None:
    parser = groups.add_parser(
        "pomdp",
        help="read, solve and simulate POMDP files",
        description="Inspect, solve, simulate and convert POMDP models (Cassandra's .POMDP "
        "format, plain or .gz, or the .npz archive).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser("info", help="sizes, storage and the reader's report of a model")
    p.add_argument("file", metavar="FILE", help=".POMDP, .POMDP.gz or .npz model")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_info)

    p = sub.add_parser(
        "solve",
        help="solve a model and write PREFIX.alpha (and PREFIX.pg)",
        description="Solve FILE with a registered solver; write PREFIX.alpha and, when the "
        "solver yields a policy graph, PREFIX.pg. Only the options given are passed on.",
    )
    p.add_argument("file", metavar="FILE")
    p.add_argument("--method", required=True, choices=METHODS, help="the solver")
    p.add_argument("--horizon", type=_positive_int, help="number of epochs / backups")
    p.add_argument("--epsilon", type=_positive_float, help="convergence / pruning tolerance")
    p.add_argument("--time-limit", type=_positive_float, metavar="S", help="seconds")
    p.add_argument(
        "--initial",
        choices=("zero", "blind"),
        help="exact solvers: start value iteration from 0 (default) or the blind policies",
    )
    p.add_argument(
        "--monotone",
        action="store_const",
        const=True,
        help="exact solvers (with --initial blind): keep each input, never lose value",
    )
    p.add_argument(
        "-o", "--output", metavar="PREFIX", help="output prefix (default: FILE's stem, here)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_solve)

    p = sub.add_parser(
        "simulate",
        help="Monte-Carlo return of a .alpha policy",
        description="Simulate runs from the start belief, acting by the alpha vectors and "
        "tracking the belief; print the mean discounted return with its 95 %% CI.",
    )
    p.add_argument("file", metavar="FILE")
    p.add_argument("policy", metavar="POLICY.alpha")
    p.add_argument("--runs", type=_positive_int, default=1000, help="runs (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--steps",
        type=_positive_int,
        help="steps per run (default: until the discounted tail is below 1e-3)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_simulate)

    p = sub.add_parser(
        "convert",
        help="convert between .POMDP text and .npz",
        description="Read IN (.POMDP, .POMDP.gz or .npz) and write OUT in the format its "
        "extension names: .npz (the arrays, dense or sparse as loaded) or .POMDP / .POMDP.gz.",
    )
    p.add_argument("input", metavar="IN")
    p.add_argument("output", metavar="OUT")
    p.set_defaults(func=_convert)
