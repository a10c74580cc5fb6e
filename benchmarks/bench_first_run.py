"""The first ``twolayer run`` (numba's cache empty) under three ways of compiling the kernels.

Scenario: the whole pipeline (collect, plan, train, evaluate, report) on the default map and
seed, each option in a fresh process with its own empty cache (``NUMBA_CACHE_DIR``), then
once more with that cache filled (a later run). Options:

* ``lazy``: each kernel compiles on its first call, inside the stage that needs it (the
  progress bars count the compile time as work);
* ``upfront``: :func:`twolayer.arch.warmup.compile_kernels` first, then the stages (what
  ``twolayer run`` does);
* ``background``: a second process compiles the episode kernels while this one compiles the
  collection kernel and collects; training waits for it.

Prints one JSON line per run: the option, first or later run, wall seconds and the CPU
seconds of the process and its children. The machine is shared: compare the options within
one invocation (``--repeat`` interleaves them).

    python benchmarks/bench_first_run.py [--quick] [--repeat N]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_RUN = """
import subprocess, sys
from pathlib import Path
from twolayer.arch.pipeline import PipelineConfig, collect_stage, plan_stage, train_stage
from twolayer.arch.warmup import compile_kernels
from twolayer.experiments.report import report_stage
from twolayer.experiments.trial import evaluate_stage
from twolayer.sim import load_map

option, out, quick = sys.argv[1], Path(sys.argv[2]), sys.argv[3] == "1"
cfg = (PipelineConfig.quick if quick else PipelineConfig.default)()
world = load_map(cfg.map)
helper = None
if option == "upfront":
    compile_kernels()
elif option == "background":
    code = "from twolayer.arch.warmup import compile_kernels; compile_kernels()"
    helper = subprocess.Popen([sys.executable, "-c", code])
    compile_kernels(collect_only=True)
collect_stage(out, cfg, world=world)
plan_stage(out, cfg)
if helper is not None:
    helper.wait()
train_stage(out, cfg, world=world)
evaluate_stage(out, cfg, world=world)
report_stage(out, cfg, world=world)
"""


def _one(option: str, cache: Path, quick: bool, later: bool) -> dict[str, object]:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    with tempfile.TemporaryDirectory() as out:
        before = os.times()
        start = time.perf_counter()
        subprocess.run(
            [sys.executable, "-c", _RUN, option, out, "1" if quick else "0"], env=env, check=True
        )
        wall = time.perf_counter() - start
        after = os.times()
    cpu = (after.children_user - before.children_user) + (
        after.children_system - before.children_system
    )
    return {
        "option": option,
        "run": "later" if later else "first",
        "quick": quick,
        "wall_s": round(wall, 1),
        "cpu_s": round(cpu, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the --quick budget")
    parser.add_argument("--repeat", type=int, default=1, help="rounds over the options")
    parser.add_argument("--options", default="lazy,upfront,background")
    args = parser.parse_args()
    for _ in range(args.repeat):
        for option in args.options.split(","):
            with tempfile.TemporaryDirectory() as cache:
                for later in (False, True):
                    print(json.dumps(_one(option, Path(cache), args.quick, later)), flush=True)


if __name__ == "__main__":
    main()
