"""Per-epoch cost of exact incremental pruning, beside pomdp-solve's: one JSON line per run.

Plain value iteration (``evaluate=False``: no policy-graph acceleration) from ``V_0 = 0``,
exact pruning, one core, CPU seconds. For each problem the line gives the epochs run, the
CPU seconds, seconds per epoch, LPs per second (twolayer only: pomdp-solve does not report
its LP count) and the vectors after each epoch. Runs alternate between the two programs and
each figure is the best of ``--repeats`` runs, because the machine's speed varies from minute
to minute (and other work may share it: say so when quoting the figures)::

    python benchmarks/bench_exact_epochs.py --pomdp-solve /path/to/pomdp-solve --repeats 3

``--epochs`` caps the epochs per problem as ``problem=N`` (default: tiger.95 and cheese.95
until the stopping rule, 4x3.95 9 epochs, as pomdp-solve needs 76 s for the tenth); a capped
run is pomdp-solve's ``-horizon N`` and twolayer's ``max_iterations=N``, the same backups.

pomdp-solve 5.5 is built from its public sources outside this repository, e.g.
``git clone https://github.com/cassandra/pomdp-solve; cd pomdp-solve; ./configure
--prefix=$HOME/peers; make; make install``; it is looked up on ``PATH`` when
``--pomdp-solve`` is not given, and skipped with a message when absent. Its CPU time is the
child's user + system time; the vectors per epoch come from its ``Epoch:`` lines.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core: no helper threads for BLAS or numba

import argparse  # noqa: E402
import json  # noqa: E402
import re  # noqa: E402
import resource  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

from twolayer.pomdp import make_solver  # noqa: E402
from twolayer.pomdp.io import read_pomdp  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "data" / "pomdp"
"""The benchmark files shipped in ``data/pomdp`` (provenance in its SOURCES.md)."""

DEFAULT_EPOCHS: dict[str, int | None] = {"tiger.95": None, "cheese.95": None, "4x3.95": 9}
"""Problems and their epoch caps (None: until the stopping rule)."""

_EPOCH_LINE = re.compile(r"Epoch: (\d+)\.\.\.(\d+) vectors")


def _twolayer(path: Path, epochs: int | None) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = read_pomdp(path)
    solver = make_solver("incprune", evaluate=False, max_iterations=epochs)
    start = time.process_time()
    solution = solver.solve(model)
    cpu = time.process_time() - start
    stats = solution.stats
    return {
        "epochs": stats.iterations,
        "cpu_seconds": cpu,
        "lps": stats.lps,
        "lp_fallbacks": stats.extra.get("lp_fallbacks"),
        "epoch_vectors": list(stats.epoch_vectors),
        "value": solution.policy.value(model.start),
    }


def _pomdp_solve(binary: str, path: Path, epochs: int | None) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        command = [binary, "-pomdp", str(path), "-method", "incprune", "-o", f"{tmp}/out"]
        if epochs is not None:
            command += ["-horizon", str(epochs)]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        done = subprocess.run(command, capture_output=True, text=True, check=True, cwd=tmp)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    sizes = [int(m.group(2)) for m in _EPOCH_LINE.finditer(done.stdout)]
    return {"epochs": len(sizes), "cpu_seconds": cpu, "lps": None, "epoch_vectors": sizes}


def _line(problem: str, program: str, runs: list[dict]) -> dict:
    best = min(runs, key=lambda r: r["cpu_seconds"])
    cpu = best["cpu_seconds"]
    return {
        "problem": problem,
        "program": program,
        "epochs": best["epochs"],
        "cpu_seconds": round(cpu, 4),
        "seconds_per_epoch": round(cpu / max(1, best["epochs"]), 6),
        "lps": best["lps"],
        "lps_per_second": None if best["lps"] is None else round(best["lps"] / cpu),
        "repeats": len(runs),
        **{k: v for k, v in best.items() if k not in ("epochs", "cpu_seconds", "lps")},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", nargs="+", default=list(DEFAULT_EPOCHS))
    parser.add_argument("--epochs", nargs="*", default=[], help="caps as problem=N")
    parser.add_argument("--pomdp-solve", help="the pomdp-solve binary (default: on PATH)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per program; best kept")
    parser.add_argument("--cpu", type=int, default=0, help="the one core to run on")
    args = parser.parse_args(argv)
    caps = dict(DEFAULT_EPOCHS)
    for item in args.epochs:
        name, _, value = item.partition("=")
        caps[name] = None if value in ("", "none") else int(value)
    binary = args.pomdp_solve or shutil.which("pomdp-solve")
    if binary is None:
        print("pomdp-solve not found (give --pomdp-solve PATH): twolayer only", file=sys.stderr)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {args.cpu})
    _twolayer(DATA / "tiger.95.POMDP", 2)  # loads the compiled kernels outside the timing
    for problem in args.problems:
        path = next(DATA.glob(f"{problem}.[Pp][Oo][Mm][Dd][Pp]"))
        epochs = caps.get(problem)
        ours: list[dict] = []
        theirs: list[dict] = []
        for _ in range(args.repeats):
            ours.append(_twolayer(path, epochs))
            if binary is not None:
                theirs.append(_pomdp_solve(binary, path, epochs))
        print(json.dumps(_line(problem, "twolayer", ours)), flush=True)
        if theirs:
            print(json.dumps(_line(problem, "pomdp-solve", theirs)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
