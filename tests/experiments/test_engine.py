"""The sweep engine: the same numbers on one worker, on two joblib workers and on a Dask
LocalCluster of two worker processes; a resumed sweep runs only the missing tasks."""

from __future__ import annotations

from pathlib import Path

import pytest

from twolayer.experiments.engine import DaskExecutor, LocalExecutor, run_sweep, seed_folder
from twolayer.experiments.store import DB_NAME, open_store
from twolayer.experiments.sweep import Condition, Step, tasks_of
from twolayer.sim.faults import Faults

from .conftest import TINY_TRIAL, tiny_pipeline

CONDITIONS = [
    Condition("fig4", "severe", (Step(0.0, Faults()), Step(1.0, Faults.right_motor(2)))),
    Condition("fig3", "range", (Step(0.0, Faults()), Step(0.5, Faults.impaired(0.5, "range")))),
]
TASKS = tasks_of(CONDITIONS, [0, 1])
CONF = {"profile": "test", "hash": "tiny"}


def _sweep(out: Path, world, executor, tasks=TASKS):
    with open_store(out / DB_NAME, CONF) as store:
        summary = run_sweep(
            out,
            store,
            tasks,
            pipeline=tiny_pipeline,
            trial=TINY_TRIAL,
            world=world,
            executor=executor,
        )
        table = [
            (r.experiment, r.system, r.seed, r.condition, r.step, r.level, r.metrics)
            for r in store.trials()
        ]
    return summary, table


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory: pytest.TempPathFactory, world):
    return _sweep(tmp_path_factory.mktemp("one"), world, LocalExecutor(1))[1]


def test_the_sweep_stores_every_trial_of_every_task_and_the_learning_curve(one_worker) -> None:
    trials = [t for t in one_worker if t[0] != "train"]
    assert len(trials) == 2 * 2 * 2 * 2
    assert {(t[0], t[1]) for t in trials} == {
        (e, s) for e in ("fig3", "fig4") for s in ("rl", "hand")
    }
    train = [t for t in one_worker if t[0] == "train"]
    assert [(t[2], t[4]) for t in train] == [(0, 0), (1, 0)]
    assert all(t[6]["starts"] == len(TINY_TRIAL.starts or ()) for t in trials)


@pytest.mark.slow
def test_two_joblib_workers_give_the_numbers_of_one(tmp_path: Path, world, one_worker) -> None:
    assert _sweep(tmp_path, world, LocalExecutor(2))[1] == one_worker


@pytest.mark.slow
def test_a_dask_local_cluster_gives_the_numbers_of_joblib(
    tmp_path: Path, world, one_worker
) -> None:
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        executor = DaskExecutor(cluster.scheduler_address)
        try:
            assert executor.workers == 2
            table = _sweep(tmp_path, world, executor)[1]
        finally:
            executor.close()
    assert table == one_worker


def test_a_resumed_sweep_runs_only_the_missing_tasks(tmp_path: Path, world, one_worker) -> None:
    first = [t for t in TASKS if t.seed == 0 and t.system == "hand"]
    summary, _ = _sweep(tmp_path, world, LocalExecutor(1), first)
    assert (summary.ran, summary.builds) == (len(first), 1)
    summary, table = _sweep(tmp_path, world, LocalExecutor(1))
    assert (summary.skipped, summary.ran) == (len(first), len(TASKS) - len(first))
    assert summary.builds == 1
    assert table == one_worker
    assert (seed_folder(tmp_path, 1) / "qtables.npz").is_file()
