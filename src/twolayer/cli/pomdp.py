"""``twolayer pomdp ...``: inspect, solve, simulate and convert POMDP files.

``info`` prints sizes, storage and the reader's report; ``solve`` runs a registered solver
and writes its policy (and ``PREFIX.pg`` when the solver gives a policy graph); ``simulate``
evaluates a policy by Monte-Carlo runs; ``convert`` translates a model between the
``.POMDP`` text format (``.POMDP``/``.pomdp``, optionally ``.gz``) and the ``.npz`` archive,
or a policy between ``.alpha`` (pomdp-solve), ``.policy`` (APPL's XML, pomdpsol's output)
and ``.npz`` (a ``.pg`` holds no vectors, so ``simulate`` and ``convert`` refuse one and ask
for the policy written with it). Formats are chosen by the file names' suffixes. Bad input is an
:class:`~twolayer.errors.InputError`, which :func:`twolayer.cli.main` prints on one line with
exit code 2.

``compile`` builds SARSOP's kernels ahead of time (:mod:`twolayer.pomdp.solvers._compiled`).

numpy, scipy and numba are imported inside the commands (``pomdp info`` of a small dense
model loads neither scipy nor numba, nor does a SARSOP solve once ``compile`` has run), so
that the command line starts quickly.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

from twolayer.cli._args import at_least, positive_number, seed
from twolayer.errors import InputError

if TYPE_CHECKING:
    from twolayer.pomdp import POMDP

__all__ = ["METHODS", "register"]

METHODS = ("enum", "witness", "incprune", "pbvi", "perseus", "sarsop", "qmdp", "fib")
"""The solver names ``--method`` accepts (each registered in :mod:`twolayer.pomdp.solvers`)."""

_TEXT_SUFFIXES = (".pomdp", ".pomdp.gz")
_POLICY_SUFFIXES = (".alpha", ".policy", ".npz")
"""As :data:`twolayer.pomdp.io.POLICY_SUFFIXES` (repeated so that ``--help`` imports no
numpy; a test holds them equal)."""


def _read(path: str) -> tuple[POMDP, list[warnings.WarningMessage]]:
    """The model at ``path`` and the warnings the reader gave."""
    from twolayer.pomdp.io import read_pomdp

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
    import numpy as np

    from twolayer.pomdp.io import ProbabilityNormalisedWarning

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


def _writable(path: Path) -> None:
    """Refuse, before any work, an output whose folder does not exist or is not a folder."""
    parent = path.parent
    if not parent.is_dir():
        why = "is not a folder" if parent.exists() else "does not exist"
        raise InputError(f"cannot write {path}: {parent} {why}")
    if path.is_dir():
        raise InputError(f"cannot write {path}: it is a folder")


def _policy_outputs(args: argparse.Namespace, n_states: int) -> tuple[Path, Path]:
    """The policy file and the ``.pg`` file that ``solve`` writes."""
    from twolayer.pomdp.io import default_policy_suffix, policy_suffix

    out = args.output if args.output is not None else _default_prefix(args.file)
    suffix = policy_suffix(out)
    if suffix is None:
        return Path(out + default_policy_suffix(n_states)), Path(out + ".pg")
    return Path(out), Path(out[: -len(suffix)] + ".pg")


def _solve(args: argparse.Namespace) -> int:
    from twolayer.pomdp import make_solver
    from twolayer.pomdp.io import write_pg, write_policy

    model = _read_reporting(args.file)
    solver = make_solver(
        args.method,
        horizon=args.horizon,
        epsilon=args.epsilon,
        time_limit=args.time_limit,
        initial=args.initial,
        monotone=args.monotone,
    )
    policy_path, graph_path = _policy_outputs(args, model.n_states)
    _writable(policy_path)
    solution = solver.solve(model)
    written = [str(policy_path)]
    began = time.perf_counter()
    write_policy(solution.policy, policy_path, model=Path(args.file).name)
    if solution.graph is not None:
        written.append(str(graph_path))
        write_pg(solution.graph, graph_path)
    write_seconds = time.perf_counter() - began
    stats = solution.stats
    result = {
        "vectors": len(solution.policy),
        "value": solution.policy.value(model.start),
        "lower": solution.lower,
        "upper": solution.upper,
        "seconds": stats.seconds,
        "write_seconds": write_seconds,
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
    print(f"wrote         {', '.join(written)} ({write_seconds:.2f} s)")
    return 0


def _simulate(args: argparse.Namespace) -> int:
    import numpy as np

    from twolayer.pomdp.evaluate import evaluate
    from twolayer.pomdp.io import read_policy

    model = _read_reporting(args.file)
    policy = read_policy(args.policy)
    if policy.n_states != model.n_states:
        raise InputError(
            f"{args.policy}: the policy's vectors have {policy.n_states} entries, "
            f"the model {args.file} has {model.n_states} states"
        )
    if int(policy.actions.max()) >= model.n_actions:
        raise InputError(
            f"{args.policy}: the policy uses action {int(policy.actions.max())}, "
            f"the model {args.file} has actions 0..{model.n_actions - 1}"
        )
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


def _is_policy_file(path: str) -> bool:
    from twolayer.pomdp.io.npz import is_policy_npz

    lower = path.lower()
    if lower.endswith((".alpha", ".policy", ".pg")):  # read_policy refuses a .pg, saying why
        return True
    return lower.endswith(".npz") and Path(path).is_file() and is_policy_npz(path)


def _convert(args: argparse.Namespace) -> int:
    from twolayer.pomdp.io import read_policy, save_npz, write_policy, write_pomdp

    out = args.output
    lower = out.lower()
    _writable(Path(out))
    if _is_policy_file(args.input):
        if not lower.endswith(_POLICY_SUFFIXES):
            raise InputError(
                f"{out}: unknown policy format; use {', '.join(_POLICY_SUFFIXES)} (any case)"
            )
        policy = read_policy(args.input)
        write_policy(policy, out, model=args.model or "")
        print(f"wrote {out} ({len(policy)} vectors over {policy.n_states} states)")
        return 0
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


def _compile(args: argparse.Namespace) -> int:
    from twolayer.cli._compile import compile_ahead
    from twolayer.pomdp.solvers import _compiled

    path = _compiled.module_path()
    return compile_ahead(
        path,
        path.is_file() and not args.force,
        "SARSOP's kernels ahead of time (about 40 s of CPU)",
        _compiled.build,
        "solves",
    )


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
        help="solve a model and write its policy (and PREFIX.pg)",
        description="Solve FILE with a registered solver; write the policy and, when the "
        "solver yields a policy graph, PREFIX.pg. The policy's format follows the suffix of "
        "-o: .alpha (pomdp-solve), .policy (APPL/pomdpsol XML) or .npz (binary); a PREFIX "
        "without one gets .alpha up to 2000 states and .npz above. Only the options given are "
        "passed on.",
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
        "-o",
        "--output",
        metavar="PREFIX",
        help="output file (.alpha, .policy, .npz) or prefix (default: FILE's stem, here)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_solve)

    p = sub.add_parser(
        "simulate",
        help="Monte-Carlo return of a policy (.alpha, .policy or .npz)",
        description="Simulate runs from the start belief, acting by the alpha vectors and "
        "tracking the belief; print the mean discounted return with its 95 %% CI.",
    )
    p.add_argument("file", metavar="FILE")
    p.add_argument("policy", metavar="POLICY", help=".alpha, .policy or .npz policy")
    p.add_argument("--runs", type=_positive_int, default=1000, help="runs (default 1000)")
    p.add_argument("--seed", type=seed, default=0, help="random seed (default 0)")
    p.add_argument(
        "--steps",
        type=_positive_int,
        help="steps per run (default: until the discounted tail is below 1e-3)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_simulate)

    p = sub.add_parser(
        "convert",
        help="convert a model (.POMDP, .npz) or a policy (.alpha, .policy, .npz)",
        description="Read IN and write OUT in the format its extension names. A model "
        "(.POMDP, .POMDP.gz or .npz) goes to .npz (the arrays, dense or sparse as loaded) or "
        ".POMDP / .POMDP.gz; a policy (.alpha, .policy, or a policy .npz) goes to .alpha, "
        ".policy (APPL's XML, read by pomdpsim) or .npz.",
    )
    p.add_argument("input", metavar="IN")
    p.add_argument("output", metavar="OUT")
    p.add_argument(
        "--model", metavar="NAME", help="model file name recorded in a .policy (default: none)"
    )
    p.set_defaults(func=_convert)

    p = sub.add_parser(
        "compile",
        help="compile SARSOP's kernels ahead of time (solves then skip numba's start-up)",
        description="Build the extension module of the kernels that a SARSOP solve calls "
        "(numba.pycc; needs a C compiler, about 40 s of CPU) into $TWOLAYER_CACHE_DIR "
        "(default ~/.cache/twolayer), named by the hash of the kernels' sources. Later "
        "processes load it instead of importing numba and loading its cached kernels; "
        "after a change to those sources it is not used until it is built again.",
    )
    p.add_argument("--force", action="store_true", help="build even if it is up to date")
    p.set_defaults(func=_compile)
