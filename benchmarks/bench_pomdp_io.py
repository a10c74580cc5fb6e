"""Load time of the shared benchmark .POMDP files.

Prints one JSON line per file (``file``, ``seconds``: best wall-clock time of ``--repeat``
loads, ``cpu_seconds``: the process CPU time of that load, less sensitive to a busy machine,
``states``, ``storage``), then a line for the whole set (``file``: ``"ALL"``, the sums of the
per-file best times). Run on one core:

    python benchmarks/bench_pomdp_io.py [--repeat 3] [--only hallway2.POMDP ...]

With ``--policies SECONDS`` it times writing policies instead: each file is solved by SARSOP
for SECONDS of CPU time, then its policy is written in every format (``.alpha``,
``.policy``, ``.npz``) and read back; one JSON line per file and format with ``vectors``,
``write_seconds`` / ``read_seconds`` (CPU), ``megabytes`` and ``default`` (whether it is the
format ``pomdp solve`` writes for that model).
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

from twolayer.errors import InputError
from twolayer.pomdp.io import (
    POLICY_SUFFIXES,
    default_policy_suffix,
    read_policy,
    read_pomdp,
    write_policy,
)

DATA = Path(__file__).resolve().parents[1] / "data" / "pomdp"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="loads per file (best counts)")
    parser.add_argument("--only", nargs="*", help="file names to time (default: all)")
    parser.add_argument(
        "--policies", type=float, metavar="SECONDS", help="time policy files instead (see above)"
    )
    args = parser.parse_args()
    if not DATA.is_dir():
        raise SystemExit(f"missing data folder {DATA}")
    files = sorted(p for p in DATA.iterdir() if p.name.lower().endswith((".pomdp", ".pomdp.gz")))
    if args.only:
        files = [p for p in files if p.name in set(args.only)]
    if args.policies is not None:
        _policies(files, args.policies)
        return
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


def _policies(files: list[Path], seconds: float) -> None:
    import tempfile

    from twolayer.pomdp import make_solver

    # The solver's deadline counts this process's CPU time (the machine is shared).
    time.perf_counter = time.process_time
    for path in files:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = read_pomdp(path)
        policy = make_solver("sarsop", time_limit=seconds).solve(model).policy
        with tempfile.TemporaryDirectory() as tmp:
            for suffix in POLICY_SUFFIXES:
                out = Path(tmp) / f"p{suffix}"
                c0 = time.process_time()
                write_policy(policy, out, model=path.name)
                c1 = time.process_time()
                back = read_policy(out)
                c2 = time.process_time()
                assert back.vectors.shape == policy.vectors.shape
                record = {
                    "file": path.name,
                    "format": suffix,
                    "default": suffix == default_policy_suffix(model.n_states),
                    "states": model.n_states,
                    "vectors": len(policy),
                    "write_seconds": round(c1 - c0, 3),
                    "read_seconds": round(c2 - c1, 3),
                    "megabytes": round(out.stat().st_size / 1e6, 2),
                }
                print(json.dumps(record), flush=True)


if __name__ == "__main__":
    main()
