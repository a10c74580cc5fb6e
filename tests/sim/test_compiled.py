"""The pipeline's kernels compiled ahead of time (``twolayer compile``) against numba's JIT.

The module is built once (``twolayer compile`` in a child process, into a folder of this
test module); collections and episodes run in child processes, so that each chooses its
kernels afresh: with the module they compile nothing with numba and give the JIT's runs and
episodes exactly; with the module missing, stale or unloadable, they use the JIT.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from twolayer.sim import _compiled

SRC = Path(__file__).resolve().parents[2] / "src"

_WORK = """
import json, sys
import numpy as np
from twolayer.arch.collect import CollectConfig, collect
from twolayer.arch.estimate import estimate
from twolayer.arch.pipeline import Controller, PipelineConfig
from twolayer.pomdp import AlphaVectorPolicy
from twolayer.rl.discretise import discretise_nb_entry
from twolayer.rl.qlearning import QTables
from twolayer.sim import _compiled, load_map
from twolayer.sim.faults import Faults

world = load_map("default")
ctl = PipelineConfig().controller
data = collect(
    world,
    CollectConfig(trials=2, timeout=150, states=(0, 7, 21), workers=1),
    hand_config=ctl.hand,
    coder_config=ctl.coder,
)
model = estimate(data, world.goal_state, coder=ctl.coder)
rng = np.random.default_rng(3)
policy = AlphaVectorPolicy(rng.random((4, world.n_states)), np.array([0, 1, 2, 1]))
tables = QTables.initial(ctl.q)
episodes = []
for low, q in (("rl", tables), ("hand", None)):
    controller = Controller(model.event_model(), policy, low, q, ctl)
    for start in (3, 40):
        pose = world.sample_pose(start, rng)
        ep = controller.episode(world, Faults(), pose, rng, max_ticks=400, learn=True, record=True)
        episodes.append({
            "head": [int(ep.ticks), bool(ep.reached_goal), int(ep.hits), int(ep.final_state)],
            "poses": [float(x).hex() for x in ep.poses.ravel()],
            "arrays": [np.asarray(a).tolist() for a in (
                ep.true_states, ep.most_likely, ep.behaviours, ep.actions, ep.rewards,
                ep.observations,
            )],
        })
# a strided array has another fingerprint than the exported one: the JIT answers
readings = np.linspace(0.0, 1000.0, 16)[::2]
edges = ctl.q.edge_array()
strided = int(discretise_nb_entry(readings, edges))
jitted = {
    name: len(_compiled.dispatcher(name).signatures) for name in _compiled.EXPORTS
}
print(json.dumps({
    "mode": _compiled.mode(),
    "runs": [a.tolist() for a in (data.action, data.start, data.end, data.ticks)],
    "bits": data.bit_ones.tolist(),
    "episodes": episodes,
    "strided": strided,
    "jitted": jitted,
}))
"""


def _env(cache: Path) -> dict[str, str]:
    return {**os.environ, "TWOLAYER_CACHE_DIR": str(cache), "PYTHONPATH": str(SRC)}


def _work(cache: Path) -> dict:
    res = subprocess.run(
        [sys.executable, "-c", _WORK], capture_output=True, text=True, env=_env(cache)
    )
    assert res.returncode == 0, res.stderr[-3000:]
    return {"stderr": res.stderr, **json.loads(res.stdout.strip().splitlines()[-1])}


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory, c_compiler: str) -> Path:
    cache = tmp_path_factory.mktemp("aot")
    res = subprocess.run(
        [sys.executable, "-m", "twolayer", "compile"],
        capture_output=True,
        text=True,
        env=_env(cache),
    )
    assert res.returncode == 0, res.stderr[-3000:]
    (module,) = (p for p in cache.glob("pipeline_*") if p.suffix != ".json")
    assert sorted(p.name for p in cache.glob("pipeline_*")) == sorted(
        [module.name, _compiled.fingerprints_path(module).name]
    )
    return cache


@pytest.fixture(scope="module")
def jit(tmp_path_factory: pytest.TempPathFactory) -> dict:
    return _work(tmp_path_factory.mktemp("empty"))


def _same_work(a: dict, b: dict) -> None:
    for key in ("runs", "bits", "episodes", "strided"):
        assert a[key] == b[key], key


@pytest.mark.slow
def test_the_module_gives_the_jit_runs_and_episodes_without_compiling(
    built: Path, jit: dict
) -> None:
    aot = _work(built)
    assert aot["mode"] == "aot"
    assert jit["mode"] == "jit"
    _same_work(aot, jit)
    assert sum(len(e["poses"]) for e in aot["episodes"]) > 0
    assert any(e["head"][0] > 50 for e in aot["episodes"])
    # numba compiled (or loaded) only the one call with a strided array
    assert {k: v for k, v in aot["jitted"].items() if v} == {"discretise_nb": 1}
    assert all(v >= 1 for v in jit["jitted"].values())


@pytest.mark.slow
def test_the_second_compile_is_up_to_date(built: Path) -> None:
    res = subprocess.run(
        [sys.executable, "-m", "twolayer", "compile"],
        capture_output=True,
        text=True,
        env=_env(built),
    )
    assert res.returncode == 0
    assert res.stdout.startswith("up to date: ")


@pytest.mark.slow
def test_a_stale_or_broken_module_falls_back_to_the_jit(
    built: Path, jit: dict, tmp_path: Path
) -> None:
    (module,) = (p for p in built.glob("pipeline_*") if p.suffix != ".json")
    prints = _compiled.fingerprints_path(module)
    stale = tmp_path / "stale"
    stale.mkdir()
    # named by other sources' hash: not looked at
    shutil.copy(module, stale / module.name.replace("pipeline_", "pipeline_0"))
    assert _work(stale)["mode"] == "jit"
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / module.name).write_bytes(b"not an extension module")
    shutil.copy(prints, broken / prints.name)
    found = _work(broken)
    assert found["mode"] == "jit"
    assert "cannot load the pipeline's kernels" in found["stderr"]
    _same_work(found, jit)
    unprinted = tmp_path / "unprinted"
    unprinted.mkdir()
    shutil.copy(module, unprinted / module.name)
    assert _work(unprinted)["mode"] == "jit"


def test_an_entry_without_a_module_calls_the_dispatcher() -> None:
    from twolayer.rl.discretise import discretise_nb, discretise_nb_entry

    readings = np.array([0.0, 100.0, 900.0, 50.0, 0.0, 0.0, 1000.0, 20.0])
    edges = np.array([200.0, 600.0])
    assert _compiled.mode() in (None, "jit")
    assert discretise_nb_entry(readings, edges) == discretise_nb(readings, edges)
    assert _compiled.mode() == "jit"
    with pytest.raises(RuntimeError, match="two entries"):
        _compiled.entry(discretise_nb)
    with pytest.raises(ValueError, match="not an exported kernel"):
        _compiled.entry(type("k", (), {"__name__": "elsewhere"})())
