"""Speed of ``twolayer reproduce``; prints one JSON line.

Runs ``reproduce`` (``all`` = Fig. 3 both modes + Fig. 4 mild, severe and control, by
default with 10 seeds; ``--quick`` its reduced budget) into a fresh folder and reports:

* ``full_seconds`` — wall seconds of the whole command (sweep and outputs);
* ``parent_cpu_seconds`` — the parent's CPU (scheduling, the store, figures, report);
* ``task_cpu_seconds`` — the CPU of all tasks as the workers measured it; with
  ``workers``, ``task_cpu_seconds / workers`` is the wall time a free machine needs;
* ``parts`` — per experiment and system (and ``build``, the per-seed architecture:
  collect → plan → train): tasks, trials, CPU seconds in total and per task, the largest
  task (the critical path's lower bound).

``--from DIR`` summarises an existing folder's database instead of running (e.g. the
latest full reproduction). The machine may be shared: wall seconds then overstate the
cost, CPU seconds do not.

Run: ``python benchmarks/bench_experiments.py [--quick] [--seeds N] [--workers K]
[--experiments all] [--out DIR] [--from DIR]``
"""

from __future__ import annotations

import argparse
import json
import sqlite3
import tempfile
import time
from pathlib import Path
from typing import Any

from twolayer.experiments.reproduce import reproduce
from twolayer.experiments.store import DB_NAME


def summary(folder: Path) -> dict[str, Any]:
    """Per (experiment, system) and for the builds: tasks, trials and CPU seconds."""
    with sqlite3.connect(folder / DB_NAME) as conn:
        rows = conn.execute(
            "SELECT kind, experiment, system, COUNT(*), SUM(trials), SUM(cpu_seconds), "
            "MAX(cpu_seconds), SUM(wall_seconds) FROM tasks GROUP BY kind, experiment, system"
        ).fetchall()
    out: dict[str, Any] = {}
    total = 0.0
    for kind, experiment, system, n, trials, cpu, largest, wall in rows:
        name = "build" if kind == "build" else f"{experiment}/{system}"
        total += cpu
        out[name] = {
            "tasks": n,
            "trials": trials,
            "cpu_seconds": round(cpu, 2),
            "cpu_seconds_per_task": round(cpu / n, 3),
            "cpu_seconds_per_trial": round(cpu / max(trials, 1), 3),
            "largest_task_cpu_seconds": round(largest, 2),
            "task_wall_seconds": round(wall, 2),
        }
    return {"task_cpu_seconds": round(total, 2), "parts": out}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seeds", type=int, default=None, help="default 10 (--quick: 2)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--experiments", nargs="+", default=["all"])
    ap.add_argument("--out", type=Path, help="keep the run's folder here")
    ap.add_argument("--from", dest="source", type=Path, help="summarise this folder only")
    args = ap.parse_args()
    if args.source is not None:
        print(json.dumps({"folder": str(args.source), **summary(args.source)}))
        return
    seeds = args.seeds if args.seeds is not None else (2 if args.quick else 10)
    with tempfile.TemporaryDirectory(prefix="bench-experiments-") as tmp:
        out = args.out if args.out is not None else Path(tmp)
        cpu0, wall0 = time.process_time(), time.perf_counter()
        reproduce(out, args.experiments, seeds=seeds, workers=args.workers, quick=args.quick)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        result = {
            "quick": args.quick,
            "seeds": seeds,
            "workers": args.workers,
            "experiments": args.experiments,
            "full_seconds": round(wall, 2),
            "parent_cpu_seconds": round(cpu, 2),
            **summary(out),
        }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
