"""Load time of the shared benchmark .POMDP files.

Prints one JSON line per file (``file``, ``seconds``: best wall-clock time of ``--repeat``
loads, ``cpu_seconds``: the process CPU time of that load, less sensitive to a busy machine,
``states``, ``storage``), then a line for the whole set (``file``: ``"ALL"``, the sums of the
per-file best times). Run on one core:

    python benchmarks/bench_pomdp_io.py [--repeat 3] [--only hallway2.POMDP ...]
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

from twolayer.errors import InputError
from twolayer.pomdp.io import read_pomdp

DATA = Path(__file__).resolve().parents[1] / "data" / "pomdp"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="loads per file (best counts)")
    parser.add_argument("--only", nargs="*", help="file names to time (default: all)")
    args = parser.parse_args()
    if not DATA.is_dir():
        raise SystemExit(f"missing data folder {DATA}")
    files = sorted(p for p in DATA.iterdir() if p.name.lower().endswith((".pomdp", ".pomdp.gz")))
    if args.only:
        files = [p for p in files if p.name in set(args.only)]
    total = total_cpu = 0.0
    for path in files:
        best, best_cpu = float("inf"), float("inf")
        record: dict[str, object] = {"file": path.name}
        for _ in range(max(1, args.repeat)):
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    model = read_pomdp(path)
                record.update(
                    states=model.n_states, storage="sparse" if model.is_sparse else "dense"
                )
            except InputError as exc:
                record.update(error=str(exc))
            best = min(best, time.perf_counter() - t0)
            best_cpu = min(best_cpu, time.process_time() - c0)
        record["seconds"] = round(best, 4)
        record["cpu_seconds"] = round(best_cpu, 4)
        total += best
        total_cpu += best_cpu
        print(json.dumps(record), flush=True)
    print(
        json.dumps(
            {
                "file": "ALL",
                "files": len(files),
                "seconds": round(total, 3),
                "cpu_seconds": round(total_cpu, 3),
            }
        )
    )


if __name__ == "__main__":
    main()
