"""The kernel warm-up compiles exactly the specialisations that the pipeline then calls, so
that no progress bar counts compile time (a fresh process, the quick budget)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

_SCRIPT = textwrap.dedent(
    """
    import json, sys
    from twolayer.arch import behaviour_run, loop
    from twolayer.arch.warmup import compile_kernels, kernels_cached
    from twolayer.arch.pipeline import PipelineConfig
    from twolayer.experiments.report import run_pipeline

    compile_kernels()
    kernels = (behaviour_run._behaviour_loop, loop._tick_loop)  # the entry points
    before = [len(k.signatures) for k in kernels]
    run_pipeline(sys.argv[1], PipelineConfig.quick(seed=2))
    after = [len(k.signatures) for k in kernels]
    print(json.dumps({"before": before, "after": after, "cached": kernels_cached()}))
    """
)


def test_the_pipeline_needs_no_kernel_that_the_warm_up_did_not_compile(tmp_path: Path) -> None:
    res = subprocess.run(
        [sys.executable, "-c", _SCRIPT, str(tmp_path / "out")],
        capture_output=True,
        text=True,
        check=False,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
    )
    assert res.returncode == 0, res.stderr[-2000:]
    found = json.loads(res.stdout.strip().splitlines()[-1])
    assert found["before"] == found["after"]
    assert min(found["before"]) >= 1
    assert found["cached"] in (True, None)
