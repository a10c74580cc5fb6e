"""Benchmark of the point-based solvers and baselines on the shared .POMDP files.

Prints one JSON line per (problem, method) with ``problem``, ``method``, ``seconds`` (solve
time, after a JIT warm-up), ``lower``, ``upper``, ``gap``, ``vectors``, ``iterations``,
``belief_points``, ``converged``, ``read_seconds`` and ``peak_rss_mb`` (the peak resident
memory of the process that read and solved that one problem). Every run is a fresh process
pinned to one core, with one BLAS thread. With ``--cpu-time`` the time limit and ``seconds``
count the process's CPU time (for a machine shared with other jobs).

    python benchmarks/bench_pomdp_pointbased.py --problems tiger.95 4x3.95 --methods sarsop \\
        --time-limit 60 [--option sweep_mode=policy ...]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import multiprocessing as mp  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "data" / "pomdp"
SMALL = ["tiger.95", "4x3.95", "cheese.95", "shuttle.95", "network", "mini-hall2", "4x4.95"]
TABLE = [
    "network",
    "tiger-grid",
    "hallway",
    "hallway2",
    "TagAvoid",
    "RockSample_5_7",
    "RockSample_7_8",
]


def _find(data: Path, problem: str) -> Path:
    for suffix in ("", ".POMDP", ".pomdp", ".POMDP.gz", ".pomdp.gz"):
        path = data / f"{problem}{suffix}"
        if path.is_file():
            return path
    raise SystemExit(f"no file for problem {problem!r} in {data}")


def _options(
    method: str, time_limit: float, epsilon: float | None, extra: list[str]
) -> dict[str, Any]:
    opts: dict[str, Any] = {"time_limit": time_limit}
    if epsilon is not None:
        opts["epsilon"] = epsilon
    for item in extra:
        key, _, text = item.partition("=")
        try:
            opts[key] = json.loads(text)
        except json.JSONDecodeError:
            opts[key] = text
    return opts


def _run_one(
    path: str, method: str, opts: dict[str, Any], cpu: int, cpu_time: bool, out: Any
) -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {cpu})
    if cpu_time:
        # On a shared machine: every clock of this process (the solver's deadline included)
        # counts its own CPU time, so the time limit buys the same work whatever the load.
        time.perf_counter = time.process_time
    import numpy as np

    from twolayer.pomdp.io import read_pomdp
    from twolayer.pomdp.model import POMDP
    from twolayer.pomdp.solvers import make_solver

    # Warm-up: load (or compile) the numba kernels on a two-state model.
    half = np.full((2, 2), 0.5)
    tiny = POMDP(
        np.array([np.eye(2), half]),
        np.array([[[0.8, 0.2], [0.2, 0.8]], half]),
        np.array([[-1.0, -1.0], [5.0, -5.0]]),
        0.9,
        np.array([0.5, 0.5]),
    )
    warm = {
        "sarsop": {"max_trials": 5, "epsilon": 1e-9},
        "pbvi": {"expansions": 1},
        "perseus": {"n_beliefs": 5},
    }
    make_solver(method, **warm.get(method, {})).solve(tiny)
    t0 = time.perf_counter()
    model = read_pomdp(path)
    read_seconds = time.perf_counter() - t0
    t0 = time.perf_counter()
    sol = make_solver(method, **opts).solve(model)
    seconds = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    gap = None if sol.lower is None or sol.upper is None else sol.upper - sol.lower
    out.put(
        {
            "seconds": round(seconds, 3),
            "lower": sol.lower,
            "upper": sol.upper,
            "gap": gap,
            "vectors": sol.stats.vectors,
            "iterations": sol.stats.iterations,
            "belief_points": sol.stats.extra.get("belief_points"),
            "converged": sol.stats.converged,
            "states": model.n_states,
            "read_seconds": round(read_seconds, 3),
            "peak_rss_mb": round(peak, 1),
        }
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", nargs="+", default=SMALL, help="file stems, or 'table'")
    parser.add_argument("--methods", nargs="+", default=["sarsop"])
    parser.add_argument("--time-limit", type=float, default=60.0)
    parser.add_argument("--epsilon", type=float, default=None)
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--cpu", type=int, default=0, help="the one core to run on")
    parser.add_argument(
        "--cpu-time",
        action="store_true",
        help="time limits and seconds count the process's CPU time, not wall time",
    )
    parser.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a solver option (VALUE read as JSON, else as a string); repeatable",
    )
    args = parser.parse_args(argv)
    problems = [p for name in args.problems for p in (TABLE if name == "table" else [name])]
    ctx = mp.get_context("spawn")
    for problem in problems:
        path = _find(args.data, problem)
        for method in args.methods:
            queue = ctx.Queue()
            opts = _options(method, args.time_limit, args.epsilon, args.option)
            proc = ctx.Process(
                target=_run_one, args=(str(path), method, opts, args.cpu, args.cpu_time, queue)
            )
            proc.start()
            proc.join()
            record: dict[str, Any] = {"problem": problem, "method": method, **opts}
            if proc.exitcode == 0 and not queue.empty():
                record.update(queue.get())
            else:
                record["error"] = f"exit code {proc.exitcode}"
            print(json.dumps(record), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
