"""``twolayer reproduce`` and ``twolayer report``: bad input is one line and exit code 2
with nothing stored lost; a run killed with SIGKILL resumes with only the missing tasks and
ends with the table of an uninterrupted run; the report is redrawn from the database."""

from __future__ import annotations

import csv
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from twolayer.cli import main
from twolayer.experiments.reproduce import configuration
from twolayer.experiments.store import DB_NAME, TaskRecord, TrialRow, open_store
from twolayer.experiments.trial import TrialMetrics

SRC = Path(__file__).resolve().parents[2] / "src"
COMMAND = ["reproduce", "fig4", "--quick", "--seeds", "1", "--workers", "2", "--no-progress"]


def _cli(*args: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    return subprocess.Popen(
        [sys.executable, "-m", "twolayer", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _table(folder: Path) -> list[tuple]:
    with open_store(folder / DB_NAME) as st:
        return [
            (r.experiment, r.system, r.seed, r.condition, r.step, r.level, r.metrics, r.task)
            for r in st.trials()
        ]


def _error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("twolayer: error: ")
    return err[0]


@pytest.fixture()
def stored(tmp_path: Path) -> Path:
    """A folder with a database of the quick configuration holding one trial."""
    out = tmp_path / "run"
    out.mkdir()
    m = TrialMetrics(1, 63, 64, 500.0, 63 / 64, 0.9).as_dict()
    with open_store(out / DB_NAME, configuration("default", "default", True)) as st:
        st.record(
            TaskRecord(
                "fig4/control/hand/seed=0/0", "trials", "fig4", "hand", 0, "control", 1, 0.1, 0.1
            ),
            [TrialRow("fig4", "hand", 0, "control", 0, 0.0, m, "fig4/control/hand/seed=0/0")],
        )
    return out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["fig5", "--quick"], "unknown experiment 'fig5'"),
        (["fig4", "--quick", "--seeds", "0"], "--seeds must be >= 1, got 0"),
        (["fig4", "--quick", "--profile", "nonesuch"], "unknown profile 'nonesuch'"),
        (
            ["fig4", "--quick", "--scheduler", "tcp://127.0.0.1:9"],
            "cannot reach the Dask scheduler",
        ),
    ],
)
def test_bad_input_is_one_line_and_exit_2_and_keeps_the_database(
    stored: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    before = (stored / DB_NAME).read_bytes()
    assert main(["reproduce", *args, "-o", str(stored)]) == 2
    assert message in _error_line(capsys)
    assert (stored / DB_NAME).read_bytes() == before


def test_an_unwritable_output_folder_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    assert main(["reproduce", "fig4", "--quick", "-o", str(blocker / "out")]) == 2
    assert "cannot create the output folder" in _error_line(capsys)
    assert main(["reproduce", "fig4", "--quick", "-o", str(blocker)]) == 2
    assert "exists and is not a folder" in _error_line(capsys)


def test_a_foreign_database_is_refused_untouched(
    stored: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    before = (stored / DB_NAME).read_bytes()
    assert (
        main(["reproduce", "fig4", "-o", str(stored)]) == 2
    )  # the full budget: another configuration
    assert "written by another configuration" in _error_line(capsys)
    assert (stored / DB_NAME).read_bytes() == before
    (stored / DB_NAME).write_bytes(b"junk" * 1000)
    assert main(["report", str(stored)]) == 2
    assert "not a result database" in _error_line(capsys)


def _descendants(pid: int) -> set[int]:
    parents: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents[int(stat.parent.name)] = int(fields[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, pp in parents.items() if pp in frontier} - found
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _stored_tasks(db: Path) -> int:
    if not db.is_file():
        return 0
    try:
        with sqlite3.connect(db, timeout=5) as conn:
            return conn.execute("SELECT COUNT(*) FROM tasks WHERE kind = 'trials'").fetchone()[0]
    except sqlite3.Error:
        return 0


@pytest.mark.slow
def test_a_run_killed_with_sigkill_resumes_with_only_the_missing_tasks(tmp_path: Path) -> None:
    killed, whole = tmp_path / "killed", tmp_path / "whole"
    proc = _cli(*COMMAND, "-o", str(killed))
    workers: set[int] = set()
    deadline = time.monotonic() + 600
    while _stored_tasks(killed / DB_NAME) < 2:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        workers |= _descendants(proc.pid)
        time.sleep(0.05)
    workers |= _descendants(proc.pid)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert workers, "the run had worker processes"
    end = time.monotonic() + 30
    while any(_alive(p) for p in workers) and time.monotonic() < end:
        time.sleep(0.1)
    assert not [p for p in workers if _alive(p)]
    with open_store(killed / DB_NAME) as st:
        before = {t["key"] for t in st.tasks()}
        total = len(before)
    again = _cli(*COMMAND, "-o", str(killed))
    _, err = again.communicate(timeout=900)
    assert again.returncode == 0, err
    with open_store(killed / DB_NAME) as st:
        tasks = st.tasks()
        runs = st.runs()
    assert len(runs) == 2
    assert {t["key"] for t in tasks if t["run"] == 1} == before
    rerun = [t for t in tasks if t["run"] == 2]
    assert len(rerun) == len(tasks) - total and not {t["key"] for t in rerun} & before
    assert f"{total - ('build/seed=0' in before)} already stored" in err
    ref = _cli(*COMMAND, "-o", str(whole))
    ref.communicate(timeout=900)
    assert ref.returncode == 0
    assert _table(killed) == _table(whole)


@pytest.mark.slow
def test_report_redraws_everything_from_the_database_alone(tmp_path: Path) -> None:
    out = tmp_path / "q"
    assert (
        main(["reproduce", "threshold", "--quick", "--seeds", "1", "--no-progress", "-o", str(out)])
        == 0
    )
    produced = ["trials.csv", "threshold.png", "train.png", "report.md"]
    for name in produced:
        (out / name).unlink()
    assert main(["report", str(out)]) == 0
    for name in produced:
        assert (out / name).stat().st_size > 0, name
    with (out / "trials.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    table = _table(out)
    assert len(rows) == len(table)
    assert {r["experiment"] for r in rows} == {"threshold", "train"}
    first = next(r for r in rows if r["experiment"] == "threshold")
    match = next(
        t
        for t in table
        if t[0] == "threshold"
        and t[3] == first["condition"]
        and t[4] == int(first["step"])
        and t[2] == int(first["seed"])
    )
    assert float(first["avg_steps"]) == match[6]["avg_steps"]
    report = (out / "report.md").read_text()
    assert "the hand-coded failures come from the bump threshold" in report
    assert "![threshold](threshold.png)" in report


@pytest.mark.slow
def test_the_adaptive_profile_runs_every_sequence_as_one_task(tmp_path: Path) -> None:
    out = tmp_path / "adaptive"
    args = ["reproduce", "fig4", "--quick", "--seeds", "1", "--profile", "adaptive"]
    assert main([*args, "--no-progress", "-o", str(out)]) == 0
    with open_store(out / DB_NAME) as st:
        keys = sorted(t["key"] for t in st.tasks() if t["kind"] == "trials")
        rows = st.trials()
    assert keys == [
        f"fig4/{c}/{s}/seed=0/0-3" for c in ("control", "mild", "severe") for s in ("hand", "rl")
    ]
    assert len([r for r in rows if r.experiment == "fig4"]) == 24
    assert "profile `adaptive`" in (out / "report.md").read_text()
