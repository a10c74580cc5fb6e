"""The whole ``twolayer`` process: CPU time of a small SARSOP solve, ``--help`` and ``info``.

Each measurement is one fresh process, ``python -m twolayer pomdp solve FILE --method sarsop
-o OUT`` (to the default 1e-3 gap), timed by the CPU time (user + system) the child used,
as ``/usr/bin/time -f "%U %S"`` reports it. Per file, the solve runs with SARSOP's kernels
compiled ahead of time (``aot``: ``TWOLAYER_CACHE_DIR`` holds the module of
``twolayer pomdp compile``) and with numba's JIT (``jit``: an empty ``TWOLAYER_CACHE_DIR``,
numba's own cache warm), and with ``--baseline SRC`` also with the package under ``SRC``
(another checkout's ``src``, whose kernels are the JIT's); the variants alternate run by
run, so that all see the same load on a shared machine. ``twolayer --help`` and ``twolayer
pomdp info data/pomdp/tiger.95.POMDP`` are timed the same way.

The module is looked for in ``--cache-dir`` (default: the user's cache folder, see
``twolayer pomdp compile``) and built there first when missing. Before the timed rounds
every variant runs once untimed (numba's cache filled). Prints one JSON line per command:
``command``, ``file``, and per variant the best and the median CPU seconds of ``--repeat``
runs (``aot``, ``aot_median``, ``jit``, ...). One BLAS thread; ``--cpu N`` pins the
children to core N.

    python benchmarks/bench_process.py --repeat 9 --cpu 1 --baseline ../main/src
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
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data" / "pomdp"
FILES = ["tiger.95.POMDP", "shuttle.95.POMDP", "mini-hall2.POMDP", "4x3.95.POMDP"]


def _cpu(argv: list[str], env: dict[str, str], cpu: int | None) -> float:
    """CPU seconds (user + system) of one child process running ``argv``."""

    def pin() -> None:
        if cpu is not None:
            os.sched_setaffinity(0, {cpu})

    proc = subprocess.Popen(
        argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, preexec_fn=pin
    )
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode() if proc.stderr else ""
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(argv)}: exit {proc.returncode}\n{err}")
    return usage.ru_utime + usage.ru_stime


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="timed runs per variant")
    parser.add_argument("--cpu", type=int, help="pin the children to this core")
    parser.add_argument("--cache-dir", type=Path, help="where the compiled module is")
    parser.add_argument("--baseline", type=Path, help="another package source folder (JIT)")
    parser.add_argument("--files", nargs="+", default=FILES, help="files of data/pomdp")
    args = parser.parse_args()

    src = ROOT / "src"
    sys.path.insert(0, str(src))
    from twolayer.pomdp.solvers import _compiled

    cache = args.cache_dir or _compiled.cache_dir()
    if not _compiled.module_path(cache).is_file():
        print(f"building the compiled module in {cache}", file=sys.stderr)
        _compiled.build(cache)
    empty = Path(tempfile.mkdtemp(prefix="bench-process-"))
    base = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    variants = {
        "aot": {**base, "PYTHONPATH": str(src), "TWOLAYER_CACHE_DIR": str(cache)},
        "jit": {**base, "PYTHONPATH": str(src), "TWOLAYER_CACHE_DIR": str(empty)},
    }
    if args.baseline is not None:
        variants["baseline"] = {
            **base,
            "PYTHONPATH": str(args.baseline.resolve()),
            "TWOLAYER_CACHE_DIR": str(empty),
        }
    out = empty / "policy.alpha"
    py = [sys.executable, "-m", "twolayer"]
    commands: list[tuple[str, str | None, list[str]]] = [
        ("--help", None, [*py, "--help"]),
        ("pomdp info", "tiger.95.POMDP", [*py, "pomdp", "info", str(DATA / "tiger.95.POMDP")]),
    ]
    for name in args.files:
        solve = [*py, "pomdp", "solve", str(DATA / name), "--method", "sarsop", "-o", str(out)]
        commands.append(("pomdp solve --method sarsop", name, solve))
    for _, _, argv in commands:  # untimed: numba's cache filled for every variant
        for env in variants.values():
            _cpu(argv, env, args.cpu)
    for command, name, argv in commands:
        times: dict[str, list[float]] = {v: [] for v in variants}
        for _ in range(args.repeat):
            for variant, env in variants.items():
                times[variant].append(_cpu(argv, env, args.cpu))
        record: dict[str, object] = {"command": command, "file": name}
        for variant, values in times.items():
            record[variant] = round(min(values), 4)
            record[f"{variant}_median"] = round(statistics.median(values), 4)
        print(json.dumps(record), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
