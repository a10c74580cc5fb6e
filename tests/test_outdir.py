"""Output folders: one writer at a time (a second process is refused, a dead one's lock is
taken over), paths checked before any work, stale temporary files removed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from twolayer.errors import InputError
from twolayer.outdir import (
    LOCK_NAME,
    atomic_output,
    check_file,
    check_folder,
    lock_folder,
    remove_stale_temporaries,
)

_HOLDER = textwrap.dedent(
    """
    import sys, time
    from twolayer.outdir import lock_folder
    with lock_folder(sys.argv[1]):
        print("held", flush=True)
        time.sleep(120)
    """
)


def _hold(folder: Path) -> subprocess.Popen[str]:
    """A process that holds the lock on ``folder`` until it is killed."""
    proc = subprocess.Popen(
        [sys.executable, "-c", _HOLDER, str(folder)],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_second_writer_is_refused_with_the_holders_pid(tmp_path: Path) -> None:
    proc = _hold(tmp_path)
    try:
        refused = pytest.raises(InputError, match=rf"another twolayer process \(PID {proc.pid};")
        with refused, lock_folder(tmp_path):
            pass
    finally:
        proc.kill()
        proc.wait()


def test_the_lock_of_a_killed_writer_is_taken_over(tmp_path: Path) -> None:
    proc = _hold(tmp_path)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert (tmp_path / LOCK_NAME).read_text().strip() == str(proc.pid)
    with lock_folder(tmp_path):
        assert (tmp_path / LOCK_NAME).read_text().strip() == str(os.getpid())
    assert not (tmp_path / LOCK_NAME).exists()


def test_one_process_can_lock_a_folder_again_after_leaving_it(tmp_path: Path) -> None:
    for _ in range(2):
        with lock_folder(tmp_path / "out") as folder:
            (folder / "a.txt").write_text("x")
    assert (tmp_path / "out" / "a.txt").read_text() == "x"


def test_a_folder_created_for_nothing_is_removed_again(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError), lock_folder(tmp_path / "new" / "out"):
        raise RuntimeError("failed before writing anything")
    assert not (tmp_path / "new" / "out").exists()


def test_paths_through_a_file_are_refused_before_anything_is_made(tmp_path: Path) -> None:
    blocker = tmp_path / "notes.txt"
    blocker.write_text("mine")
    with pytest.raises(InputError, match=r"notes\.txt is a file"):
        check_folder(blocker / "run")
    with pytest.raises(InputError, match="is a file, not a folder"):
        check_folder(blocker)
    with pytest.raises(InputError, match=r"notes\.txt is a file"):
        check_file(blocker / "map.png")
    with pytest.raises(InputError, match="is a folder"):
        check_file(tmp_path)
    with pytest.raises(InputError), lock_folder(blocker / "run"):
        pass
    assert blocker.read_text() == "mine"
    assert check_file(tmp_path / "new" / "map.png") == tmp_path / "new" / "map.png"


def test_taking_the_lock_removes_the_temporaries_of_a_killed_writer(tmp_path: Path) -> None:
    stale = [
        tmp_path / ".trajectories.partial-k3j2h1g0.png",
        tmp_path / ".trajectories.ab12cd34.png",
    ]
    kept = [tmp_path / "trajectories.png", tmp_path / ".hidden", tmp_path / ".my.notes.txt"]
    for path in stale + kept:
        path.write_bytes(b"")
    with lock_folder(tmp_path):
        pass
    assert [p.exists() for p in stale] == [False, False]
    assert all(p.exists() for p in kept)
    assert remove_stale_temporaries(tmp_path) == []


def test_an_atomic_output_leaves_no_temporary_behind(tmp_path: Path) -> None:
    target = tmp_path / "policy.alpha"
    with atomic_output(target) as tmp:
        assert tmp.name.startswith(".policy.partial-") and tmp.suffix == ".alpha"
        tmp.write_text("0\n1.0 2.0\n")
    assert target.read_text() == "0\n1.0 2.0\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["policy.alpha"]
