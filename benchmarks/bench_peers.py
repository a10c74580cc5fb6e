"""twolayer against pomdp-solve and pomdpsol (APPL's SARSOP), side by side, by CPU time.

Each case runs both tools as separate processes, alternately (twolayer first on odd
repeats, the peer first on even ones), each pinned to the same core with one BLAS thread,
and prints one JSON line with the best CPU seconds (user + system, from ``wait4``) and
peak resident memory of each tool, their ratio ``ratio = twolayer / peer`` (below 1:
twolayer is faster or smaller) and, for the solves, the bounds each reached. A peer that
is not found is reported once with ``"skipped"`` and its cases then give twolayer's
figures alone.

Cases (``--cases``; default ``small help info exact``):

* ``small``: SARSOP to a 1e-3 gap on tiger.95, shuttle.95, mini-hall2, 4x3.95: the whole
  ``twolayer pomdp solve`` process against the whole ``pomdpsol`` process, plus twolayer's
  solve alone (``solve_cpu``: a second solve in a warm process, after the numba kernels
  are loaded);
* ``help``: ``twolayer --help`` and ``twolayer pomdp info tiger.95.POMDP`` (no peer), and
  the floor under any command that runs a numba kernel: the imports of numpy, scipy.sparse
  and numba alone, and a process that makes one call of one cached kernel;
* ``info``: peak memory of ``twolayer pomdp info`` on RockSample_7_8 and TagAvoid, against
  ``pomdpsol`` stopped after loading (``--timeout 0.001``);
* ``exact``: incremental pruning on tiger.95 for ``--horizon`` epochs, ``twolayer pomdp
  solve --method incprune`` against ``pomdp-solve -method incprune``;
* ``large``: RockSample_7_8 with ``--seconds`` (60) of SARSOP and the policy written:
  peak memory and bounds (about two minutes per repeat and tool).

The peers are built from their public sources outside this repository, e.g. in
/work/peers (never copied into it)::

    git clone https://github.com/AdaCompNUS/sarsop && cd sarsop/src
    make CYGWIN_CFLAGS=-fcommon        # gcc >= 10 needs -fcommon for its C parser
    git clone https://github.com/cassandra/pomdp-solve && cd pomdp-solve
    ./configure --prefix=$PWD/inst && make && make install

then give their paths, or put them on ``PATH``::

    python benchmarks/bench_peers.py --pomdpsol /work/peers/sarsop/src/pomdpsol \\
        --pomdp-solve /work/peers/pomdp-solve/inst/bin/pomdp-solve [--cases small ...] \\
        [--repeat 3] [--cpu 1]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

DATA = Path(__file__).resolve().parents[1] / "data" / "pomdp"
SMALL = ["tiger.95.POMDP", "shuttle.95.POMDP", "mini-hall2.POMDP", "4x3.95.POMDP"]
ENV = {
    **os.environ,
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
}
_SOLVE_ONLY = """
import json, sys, time, warnings
from twolayer.pomdp import make_solver
from twolayer.pomdp.io import read_pomdp
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    model = read_pomdp(sys.argv[1])
make_solver("sarsop", epsilon=1e-3).solve(model)
best = float("inf")
for _ in range(3):
    c = time.process_time()
    sol = make_solver("sarsop", epsilon=1e-3).solve(model)
    best = min(best, time.process_time() - c)
print(json.dumps({"solve_cpu": best, "lower": sol.lower, "upper": sol.upper}))
"""


def _measure(cmd: list[str], cwd: Path, cpu: int) -> dict[str, Any]:
    """Run ``cmd`` pinned to ``cpu``: its exit code, output, CPU seconds and peak memory (MB),
    both from the kernel's accounting of that one child (``os.wait4``)."""

    def pin() -> None:
        if hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, {cpu})

    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(cmd, cwd=cwd, env=ENV, stdout=out, stderr=err, preexec_fn=pin)
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        return {
            "code": proc.returncode,
            "out": out.read(),
            "err": err.read(),
            "cpu": usage.ru_utime + usage.ru_stime,
            "rss_mb": usage.ru_maxrss / 1024.0,
        }


def _pomdpsol_bounds(out: str) -> tuple[float | None, float | None]:
    """The final LBound and UBound of a pomdpsol run (its last table row)."""
    rows = [line.split() for line in out.splitlines() if re.match(r"^\s*[\d.]+\s+\d+\s+\d+", line)]
    if not rows:
        return None, None
    return float(rows[-1][3]), float(rows[-1][4])


def _best(runs: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in runs if r["code"] == 0]
    if not ok:
        return {"error": runs[-1]["err"].strip().splitlines()[-1:] or runs[-1]["code"]}
    best = min(ok, key=lambda r: r["cpu"])
    return {"cpu": round(best["cpu"], 4), "rss_mb": round(max(r["rss_mb"] for r in ok), 1)}


def _pair(
    case: str,
    problem: str,
    ours: list[str],
    peer_name: str,
    theirs: list[str] | None,
    args: argparse.Namespace,
    work: Path,
    extra: Any = None,
) -> dict[str, Any]:
    """Interleaved repeats of both commands; the JSON record of the case."""
    mine: list[dict[str, Any]] = []
    peer: list[dict[str, Any]] = []
    for r in range(args.repeat):
        order = [(ours, mine), (theirs, peer)]
        if r % 2:
            order.reverse()
        for cmd, into in order:
            if cmd is not None:
                into.append(_measure(cmd, work, args.cpu))
    record: dict[str, Any] = {"case": case, "problem": problem}
    record.update({f"twolayer_{k}": v for k, v in _best(mine).items()})
    if theirs is None:
        record["peer"] = None
    else:
        record["peer"] = peer_name
        record.update({f"peer_{k}": v for k, v in _best(peer).items()})
        for key in ("cpu", "rss_mb"):
            a, b = record.get(f"twolayer_{key}"), record.get(f"peer_{key}")
            if isinstance(a, float) and isinstance(b, float):
                record[f"ratio_{key}"] = round(a / max(b, 1e-3), 2)
    if extra is not None:
        extra(record, mine, peer)
    return record


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pomdpsol", help="path of pomdpsol (default: found on PATH)")
    parser.add_argument("--pomdp-solve", help="path of pomdp-solve (default: found on PATH)")
    parser.add_argument(
        "--cases",
        nargs="+",
        default=["small", "help", "info", "exact"],
        choices=["small", "help", "info", "exact", "large"],
    )
    parser.add_argument("--repeat", type=int, default=3, help="runs per tool (best counts)")
    parser.add_argument("--cpu", type=int, default=0, help="the core every run is pinned to")
    parser.add_argument("--horizon", type=int, default=100, help="epochs of the exact case")
    parser.add_argument("--seconds", type=float, default=60.0, help="SARSOP time, large case")
    parser.add_argument("--data", type=Path, default=DATA)
    args = parser.parse_args(argv)

    sol = args.pomdpsol or shutil.which("pomdpsol")
    psolve = args.pomdp_solve or shutil.which("pomdp-solve")
    for name, path in (("pomdpsol", sol), ("pomdp-solve", psolve)):
        if path is None or not Path(path).is_file():
            print(json.dumps({"peer": name, "skipped": f"not found ({path or 'not on PATH'})"}))
    sol = sol if sol and Path(sol).is_file() else None
    psolve = psolve if psolve and Path(psolve).is_file() else None
    tl = [sys.executable, "-m", "twolayer"]

    with tempfile.TemporaryDirectory(prefix="bench-peers-") as tmp:
        work = Path(tmp)
        # One untimed solve, so that no timed run compiles the numba kernels into the cache.
        tiger = str(args.data / "tiger.95.POMDP")
        _measure([*tl, "pomdp", "solve", tiger, "--method", "sarsop", "-o", "warm"], work, args.cpu)
        if "help" in args.cases:
            py = [sys.executable, "-c"]
            one_kernel = (
                "import numpy as np; from twolayer.pomdp.io import read_pomdp; "
                "from twolayer.pomdp.solvers._pointbased import prepare, blind_lower_bound; "
                f"blind_lower_bound(prepare(read_pomdp({str(args.data / 'tiger.95.POMDP')!r})))"
            )
            for problem, cmd in (
                ("--help", [*tl, "--help"]),
                ("pomdp info tiger.95", [*tl, "pomdp", "info", str(args.data / "tiger.95.POMDP")]),
                ("import numpy", [*py, "import numpy"]),
                ("import scipy.sparse", [*py, "import scipy.sparse"]),
                ("import numba", [*py, "import numba"]),
                ("one cached kernel call", [*py, one_kernel]),
            ):
                print(json.dumps(_pair("help", problem, cmd, "", None, args, work)), flush=True)
        if "small" in args.cases:
            for name in SMALL:
                path = str(args.data / name)
                ours = [*tl, "pomdp", "solve", path, "--method", "sarsop", "--epsilon", "1e-3"]
                ours += ["-o", "tl", "--json"]
                theirs = (
                    None if sol is None else [sol, path, "--precision", "1e-3", "-o", "p.policy"]
                )

                def bounds(record: dict[str, Any], mine: list, peer: list) -> None:
                    if mine and mine[-1]["code"] == 0:
                        last = json.loads(mine[-1]["out"].strip().splitlines()[-1])
                        record["twolayer_bounds"] = [last["lower"], last["upper"]]
                    if peer and peer[-1]["code"] == 0:
                        record["peer_bounds"] = list(_pomdpsol_bounds(peer[-1]["out"]))

                rec = _pair("small", name, ours, "pomdpsol", theirs, args, work, bounds)
                solo = _measure([sys.executable, "-c", _SOLVE_ONLY, path], work, args.cpu)
                if solo["code"] == 0:
                    rec["twolayer_solve_cpu"] = round(json.loads(solo["out"])["solve_cpu"], 4)
                print(json.dumps(rec), flush=True)
        if "info" in args.cases:
            for name in ("RockSample_7_8.pomdp.gz", "TagAvoid.pomdp"):
                path = str(args.data / name)
                if name.endswith(".gz"):
                    # pomdpsol reads plain text only.
                    import gzip

                    plain = work / name[:-3]
                    plain.write_bytes(gzip.decompress(Path(path).read_bytes()))
                    peer_path = str(plain)
                else:
                    peer_path = path
                ours = [*tl, "pomdp", "info", path]
                theirs = (
                    None
                    if sol is None
                    else [sol, peer_path, "--timeout", "0.001", "-o", "i.policy"]
                )
                print(
                    json.dumps(_pair("info", name, ours, "pomdpsol", theirs, args, work)),
                    flush=True,
                )
        if "exact" in args.cases:
            path = str(args.data / "tiger.95.POMDP")
            h = str(args.horizon)
            ours = [*tl, "pomdp", "solve", path, "--method", "incprune", "--horizon", h, "-o", "e"]
            theirs = None
            if psolve is not None:
                theirs = [psolve, "-pomdp", path, "-method", "incprune", "-horizon", h, "-o", "ps"]
            rec = _pair(
                "exact", f"tiger.95.POMDP horizon {h}", ours, "pomdp-solve", theirs, args, work
            )
            print(json.dumps(rec), flush=True)
        if "large" in args.cases:
            name = "RockSample_7_8.pomdp.gz"
            path = str(args.data / name)
            plain = work / name[:-3]
            import gzip

            plain.write_bytes(gzip.decompress(Path(path).read_bytes()))
            s = str(args.seconds)
            ours = [*tl, "pomdp", "solve", path, "--method", "sarsop", "--time-limit", s]
            ours += ["-o", "rs", "--json"]
            theirs = None if sol is None else [sol, str(plain), "--timeout", s, "-o", "rs.policy"]

            def large_bounds(record: dict[str, Any], mine: list, peer: list) -> None:
                if mine and mine[-1]["code"] == 0:
                    last = json.loads(mine[-1]["out"].strip().splitlines()[-1])
                    record["twolayer_bounds"] = [last["lower"], last["upper"]]
                if peer and peer[-1]["code"] == 0:
                    record["peer_bounds"] = list(_pomdpsol_bounds(peer[-1]["out"]))

            rec = _pair("large", name, ours, "pomdpsol", theirs, args, work, large_bounds)
            print(json.dumps(rec), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
