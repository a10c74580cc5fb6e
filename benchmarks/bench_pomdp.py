"""Speed benchmark of the POMDP solvers on the shared .POMDP files: one JSON line per run.

Exact part: enumeration, witness and incremental pruning, infinite horizon with their default
stopping rule (Bellman residual below ``stop_delta`` = 1e-9, the precision of pomdp-solve's
default ``-stop_delta``). The process pins itself to one core (``--cpu``, default 0)::

    python benchmarks/bench_pomdp.py --problems tiger.95 shuttle.95 --methods incprune \\
        --time-limit 300

Each line has ``problem``, ``method``, ``seconds``, ``vectors``, ``value`` (V(b0)), ``lps``,
``iterations``, ``converged``, ``residual``, ``error_bound`` and ``epsilon``.

The stretch target (within 1e-3 of the optimum) is checked with ``--certify``: the SARSOP-style
solver is run to a bound gap of 1e-4 first, and its upper bound U at b0 (V* <= U) gives each
line ``certify_upper``, ``certified_gap`` = U - V(b0) (an upper bound on V* - V(b0), as every
value of the exact solvers is achievable) and ``seconds_to_1e-3`` (the end of the first epoch
whose V(b0) is within 1e-3 of U, or null). The monotone iteration of docs/solvers-exact.md::

    python benchmarks/bench_pomdp.py --problems 4x3.95 --methods incprune --epsilon 3e-4 \
        --initial blind --monotone --time-limit 300 --certify
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core: no helper threads for BLAS or numba

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

from twolayer.pomdp import make_solver  # noqa: E402
from twolayer.pomdp.io import read_pomdp  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "data" / "pomdp"
"""The benchmark files shipped in ``data/pomdp`` (provenance in its SOURCES.md)."""

EXACT_PROBLEMS = (
    "tiger.95",
    "4x4.95",
    "paint.95",
    "cheese.95",
    "mini-hall2",
    "stand-tiger.95",
    "shuttle.95",
    "4x3.95",
    "network",
)
"""The problems with pomdp-solve reference times (docs/solvers-exact.md)."""

EXACT_METHODS = ("incprune", "witness")


def _find(problem: str) -> Path:
    for suffix in (".POMDP", ".pomdp", ".POMDP.gz", ".pomdp.gz"):
        path = DATA / f"{problem}{suffix}"
        if path.is_file():
            return path
    raise SystemExit(f"no model file for {problem!r} in {DATA}")


CERTIFY_GAP = 1e-4
"""The SARSOP bound gap at which ``--certify`` takes its upper bound."""
TARGET = 1e-3
"""The stretch target: V(b0) within this much of the optimum."""


def run(
    problem: str,
    method: str,
    time_limit: float | None,
    epsilon: float,
    *,
    initial: str | None = None,
    monotone: bool | None = None,
    certify: bool = False,
) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = read_pomdp(_find(problem))
    options: dict[str, object] = {
        "time_limit": time_limit,
        "initial": initial,
        "monotone": monotone,
    }
    if epsilon > 0:
        options["epsilon"] = epsilon
    solver = make_solver(method, **options)
    start = time.process_time()
    solution = solver.solve(model)
    cpu = time.process_time() - start
    stats = solution.stats
    extra: dict[str, object] = {}
    if certify:
        bound = make_solver("sarsop", epsilon=CERTIFY_GAP, time_limit=300.0).solve(model)
        assert bound.upper is not None
        value = solution.policy.value(model.start)
        reached = [
            t
            for t, v in zip(stats.extra["epoch_seconds"], stats.extra["epoch_values"], strict=True)
            if bound.upper - v <= TARGET
        ]
        extra = {
            "certify_upper": bound.upper,
            "certified_gap": bound.upper - value,
            "seconds_to_1e-3": round(reached[0], 3) if reached else None,
        }
    return {
        "problem": problem,
        "method": method,
        "seconds": round(stats.seconds, 3),
        "cpu_seconds": round(cpu, 3),
        "vectors": stats.vectors,
        "value": solution.policy.value(model.start),
        "lps": stats.lps,
        "iterations": stats.iterations,
        "converged": stats.converged,
        "residual": stats.residual,
        "error_bound": stats.error_bound,
        "epsilon": stats.epsilon,
        "initial": initial or "zero",
        "monotone": bool(monotone),
        **extra,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", nargs="+", default=list(EXACT_PROBLEMS))
    parser.add_argument("--methods", nargs="+", default=list(EXACT_METHODS))
    parser.add_argument("--time-limit", type=float, default=300.0, help="seconds per run")
    parser.add_argument("--epsilon", type=float, default=0.0, help="epsilon-pruning tolerance")
    parser.add_argument("--cpu", type=int, default=0, help="the one core to run on")
    parser.add_argument("--initial", choices=("zero", "blind"), help="exact solvers' V_0")
    parser.add_argument(
        "--monotone", action="store_const", const=True, help="monotone iteration (with blind)"
    )
    parser.add_argument(
        "--certify", action="store_true", help="certify V(b0) against SARSOP's upper bound"
    )
    args = parser.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {args.cpu})
    for problem in args.problems:
        for method in args.methods:
            record = run(
                problem,
                method,
                args.time_limit,
                args.epsilon,
                initial=args.initial,
                monotone=args.monotone,
                certify=args.certify,
            )
            print(json.dumps(record), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
