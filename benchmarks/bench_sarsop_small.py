"""Small SARSOP solves: solve-only CPU time to a target gap, in a warm process.

Each code under test runs in its own worker process: the one on this process's path, and
with ``--baseline SRC`` also the package under ``SRC`` (e.g. another checkout's ``src``).
A worker first solves each model once (loading or compiling the kernels), then times the
solves it is asked for; the solves of the two codes alternate, file by file, so that both
see the same load on a shared machine.

Prints one JSON line per file with ``file``, ``epsilon``, ``seconds`` (the best CPU seconds,
``time.process_time``, of ``--repeat`` solves), ``median_seconds``, ``trials``, ``backups``,
``lookaheads`` (fresh look-aheads, lower-bound-only ones included), ``refreshed``
(look-aheads brought up to date from a snapshot; both ``null`` from a solver that does not
count them), ``lower``, ``upper``, ``gap`` and ``converged``, and with ``--baseline`` the
same under ``baseline``. One BLAS thread, and the processes pinned to ``--cpu`` when given.

    python benchmarks/bench_sarsop_small.py --repeat 5 --cpu 1 --baseline ../main/src
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "data" / "pomdp"
FILES = ["tiger.95.POMDP", "shuttle.95.POMDP", "mini-hall2.POMDP", "4x3.95.POMDP"]


def _serve(epsilon: float) -> int:
    """The worker: for each line ``PATH`` on stdin, one timed solve (after an untimed first
    solve of each new file), answered as one JSON line."""
    from twolayer.pomdp.io import read_pomdp
    from twolayer.pomdp.solvers import make_solver

    models: dict[str, Any] = {}
    for line in sys.stdin:
        path = line.strip()
        if path not in models:
            models[path] = read_pomdp(Path(path))
            make_solver("sarsop", epsilon=epsilon).solve(models[path])
        start = time.process_time()
        sol = make_solver("sarsop", epsilon=epsilon).solve(models[path])
        seconds = time.process_time() - start
        extra = sol.stats.extra
        record = {
            "seconds": seconds,
            "trials": sol.stats.iterations,
            "backups": extra["backups"],
            "lookaheads": extra.get("lookaheads"),
            "refreshed": extra.get("refreshed"),
            "lower": sol.lower,
            "upper": sol.upper,
            "gap": extra["gap"],
            "converged": sol.stats.converged,
        }
        print(json.dumps(record), flush=True)
    return 0


class _Worker:
    """A worker process over the package found through ``src`` (``None``: this path)."""

    def __init__(self, src: Path | None, epsilon: float) -> None:
        env = dict(os.environ)
        if src is not None:
            env["PYTHONPATH"] = str(src.resolve())
        cmd = [sys.executable, __file__, "--worker", "--epsilon", repr(epsilon)]
        self.proc = subprocess.Popen(
            cmd, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )

    def solve(self, path: Path) -> dict[str, Any]:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(f"{path}\n")
        self.proc.stdin.flush()
        record: dict[str, Any] = json.loads(self.proc.stdout.readline())
        return record

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait()


def _summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The last run's counts and bounds, with the best and median seconds of all."""
    times = [r["seconds"] for r in runs]
    return {
        "seconds": round(min(times), 4),
        "median_seconds": round(statistics.median(times), 4),
        **{key: value for key, value in runs[-1].items() if key != "seconds"},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", nargs="+", default=FILES, help="files in --data")
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--epsilon", type=float, default=1e-3)
    parser.add_argument("--repeat", type=int, default=5, help="timed solves per file")
    parser.add_argument("--cpu", type=int, default=None, help="the one core to run on")
    parser.add_argument("--baseline", type=Path, default=None, help="src of the code to compare")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        return _serve(args.epsilon)
    if args.cpu is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {args.cpu})

    workers = {"current": _Worker(None, args.epsilon)}
    if args.baseline is not None:
        workers["baseline"] = _Worker(args.baseline, args.epsilon)
    for name in args.files:
        path = (args.data / name).resolve()
        runs: dict[str, list[dict[str, Any]]] = {key: [] for key in workers}
        for i in range(args.repeat):
            order = list(workers) if i % 2 == 0 else list(reversed(workers))
            for key in order:
                runs[key].append(workers[key].solve(path))
        record = {"file": name, "epsilon": args.epsilon, **_summary(runs["current"])}
        if "baseline" in runs:
            record["baseline"] = _summary(runs["baseline"])
        print(json.dumps(record), flush=True)
    for worker in workers.values():
        worker.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
