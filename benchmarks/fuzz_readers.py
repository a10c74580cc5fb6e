"""The file readers on many mutated files: the long budget of ``tests/test_fuzz_readers.py``.

Scenario: for each reader (``.POMDP``, ``.alpha``, ``.pg``, map TOML, the four ``.npz``
archives), ``--inputs / 8`` inputs drawn by the suite's strategy (shipped files truncated,
with bytes flipped, deleted or inserted, lines swapped), each written to a file and read.
Prints one JSON line per reader: inputs tried, how many loaded, how many raised InputError
(and how many of those named a line), and every other exception (a bug), with its type and
message and the number of inputs that raised it; then a total line.

    python benchmarks/fuzz_readers.py [--inputs 100000] [--seed 0]
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import tempfile
import time
from pathlib import Path

from hypothesis import HealthCheck, given, seed, settings

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_fuzz_readers import READERS, check, mutated


def _run(name: str, n: int, root_seed: int) -> dict[str, object]:
    counts: collections.Counter[str] = collections.Counter()
    bugs: collections.Counter[str] = collections.Counter()
    samples = READERS[name][2]()
    with tempfile.TemporaryDirectory() as folder:

        @seed(root_seed)
        @settings(
            max_examples=n,
            deadline=None,
            database=None,
            suppress_health_check=list(HealthCheck),
        )
        @given(mutated(samples))
        def one(data: bytes) -> None:
            counts["inputs"] += 1
            try:
                exc = check(name, data, Path(folder))
            except Exception as bug:  # every escape is a finding, counted, not raised
                bugs[f"{type(bug).__name__}: {str(bug)[:160]}"] += 1
                return
            if exc is None:
                counts["loaded"] += 1
            else:
                counts["input_errors"] += 1
                counts["with_line"] += exc.line is not None

        start = time.process_time()
        one()
    return {
        "reader": name,
        **{k: counts[k] for k in ("inputs", "loaded", "input_errors", "with_line")},
        "other_exceptions": sum(bugs.values()),
        "findings": dict(bugs.most_common()),
        "cpu_s": round(time.process_time() - start, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--inputs", type=int, default=100_000, help="inputs over all readers")
    parser.add_argument("--seed", type=int, default=0, help="hypothesis seed")
    args = parser.parse_args()
    per_reader = -(-args.inputs // len(READERS))
    total: collections.Counter[str] = collections.Counter()
    for name in READERS:
        row = _run(name, per_reader, args.seed)
        print(json.dumps(row), flush=True)
        for key in ("inputs", "loaded", "input_errors", "with_line", "other_exceptions"):
            total[key] += int(row[key])  # type: ignore[call-overload]
    print(json.dumps({"reader": "total", **total}), flush=True)


if __name__ == "__main__":
    main()
