"""The result store: the schema follows TrialMetrics, new metrics need no migration, a
finished task is stored whole or not at all, and a foreign database is refused untouched."""

from __future__ import annotations

import dataclasses
import sqlite3
from pathlib import Path

import pytest

from twolayer.errors import InputError
from twolayer.experiments.reproduce import csv_columns, write_csv
from twolayer.experiments.store import (
    TaskRecord,
    TrialRow,
    metric_columns,
    open_store,
)
from twolayer.experiments.trial import TrialMetrics

CONF = {"profile": "default", "hash": "a" * 64}
METRICS = TrialMetrics(2, 60, 64, 812.5, 60 / 64, 0.8).as_dict()


def _task(key: str, n: int = 1) -> TaskRecord:
    return TaskRecord(key, "trials", "fig3", "rl", 0, "scale", n, 1.5, 2.0)


def test_the_metric_columns_are_the_fields_of_trial_metrics(tmp_path: Path) -> None:
    names = [f.name for f in dataclasses.fields(TrialMetrics)]
    assert [n for n, _ in metric_columns()] == names
    kinds = dict(metric_columns())
    assert kinds["failures"] == "INTEGER" and kinds["avg_steps"] == "REAL"
    with open_store(tmp_path / "r.sqlite", CONF) as st:
        cols = [r[1] for r in st.conn.execute("PRAGMA table_info(trials)")]
    assert set(names) <= set(cols)


def test_a_new_metric_becomes_a_column_and_reaches_the_csv(tmp_path: Path) -> None:
    path = tmp_path / "r.sqlite"
    with open_store(path, CONF) as st:
        st.record(_task("a"), [TrialRow("fig3", "rl", 0, "scale", 0, 0.0, METRICS, "a")])
        extra = {**METRICS, "right_rewards": 0.75}
        st.record(_task("b"), [TrialRow("fig3", "rl", 0, "scale", 1, 0.01, extra, "b")])
    with open_store(path, CONF) as st:
        rows = st.trials()
        (value,) = st.conn.execute("SELECT right_rewards FROM trials WHERE step = 1").fetchone()
        (old,) = st.conn.execute("SELECT right_rewards FROM trials WHERE step = 0").fetchone()
    assert value == 0.75 and old is None
    assert rows[1].metrics["right_rewards"] == 0.75
    assert "right_rewards" not in rows[0].metrics
    cols = csv_columns(rows)
    assert cols[:6] == ["experiment", "system", "seed", "condition", "level", "step"]
    assert cols.index("right_rewards") > cols.index("localisation_accuracy")
    text = write_csv(rows, tmp_path / "t.csv").read_text().splitlines()
    assert text[0].split(",") == cols
    assert text[2].split(",")[cols.index("right_rewards")] == "0.75"
    assert text[1].split(",")[cols.index("right_rewards")] == ""


def test_a_task_is_stored_whole_or_not_at_all(tmp_path: Path) -> None:
    path = tmp_path / "r.sqlite"
    good = TrialRow("fig3", "rl", 0, "scale", 0, 0.0, METRICS, "t")
    bad = TrialRow("fig3", "rl", 0, "scale", 1, 0.01, {**METRICS, "failures": None}, "t")
    with open_store(path, CONF) as st:
        st.conn.execute(
            "CREATE TRIGGER no_null BEFORE INSERT ON trials WHEN NEW.failures IS "
            "NULL BEGIN SELECT RAISE(ABORT, 'null failures'); END"
        )
        with pytest.raises(sqlite3.IntegrityError):
            st.record(_task("t", 2), [good, bad])
        assert st.trials() == [] and st.done() == set()
        st.record(_task("t", 1), [good])
        assert st.done() == {"t"} and len(st.trials()) == 1


def test_a_database_of_another_configuration_is_refused_untouched(tmp_path: Path) -> None:
    path = tmp_path / "r.sqlite"
    with open_store(path, CONF) as st:
        st.record(_task("a"), [TrialRow("fig3", "rl", 0, "scale", 0, 0.0, METRICS, "a")])
    before = path.read_bytes()
    other = {"profile": "paper", "hash": "b" * 64}
    with pytest.raises(InputError, match=r"another configuration.*'paper'"):
        open_store(path, other)
    assert path.read_bytes() == before


def test_a_file_that_is_not_a_result_database_is_refused(tmp_path: Path) -> None:
    junk = tmp_path / "junk.sqlite"
    junk.write_text("not a database\n" * 100)
    with pytest.raises(InputError, match=r"junk\.sqlite: not a result database"):
        open_store(junk, CONF)
    other = tmp_path / "other.sqlite"
    with sqlite3.connect(other) as conn:
        conn.execute("CREATE TABLE t (x)")
    with pytest.raises(InputError, match="not a result database of twolayer reproduce"):
        open_store(other, CONF)
    with pytest.raises(InputError, match="no result database"):
        open_store(tmp_path / "missing.sqlite")


def test_each_profile_has_its_own_configuration_hash() -> None:
    from twolayer.arch.pipeline import PipelineConfig
    from twolayer.experiments.profiles import get_profile
    from twolayer.experiments.reproduce import configuration

    paper = get_profile("paper").pipeline("default", 3, quick=False)
    expected = PipelineConfig.paper("default", 3)
    assert paper.seed == 3 and paper.collect.seed == 3 and paper.collect.workers == 1
    assert paper.controller == expected.controller and paper.plan == expected.plan
    hashes = {
        configuration(name, "default", quick)["hash"]
        for name in ("default", "paper", "adaptive")
        for quick in (False, True)
    }
    assert len(hashes) == 6
    adaptive = get_profile("adaptive").pipeline("default", 3, quick=False)
    assert (
        adaptive.adapt.every == 5
        and not get_profile("default").pipeline("default", 3, quick=False).adapt.on
    )
    assert configuration("paper", "default", True) == configuration("paper", "default", True)
