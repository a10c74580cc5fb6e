"""A SIGKILL of ``twolayer collect`` during the collection leaves no worker process and no
resource tracker behind (a real subprocess, killed with ``os.kill``)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from twolayer.arch.collect import available_cores

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux") or available_cores() < 2,
    reason="needs Linux's /proc and two cores for two workers",
)


def _status(pid: int) -> tuple[int, str] | None:
    """(parent PID, state letter) of a live process, None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = text.rsplit(")", 1)[1].split()
    return int(fields[1]), fields[0]


def _children(pid: int) -> set[int]:
    found = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            status = _status(int(entry.name))
            if status is not None and status[0] == pid:
                found.add(int(entry.name))
    return found


def _alive(pids: set[int]) -> set[int]:
    alive = set()
    for pid in pids:
        status = _status(pid)
        if status is not None and status[1] not in "ZX":
            alive.add(pid)
    return alive


def test_killing_the_parent_during_collection_leaves_no_worker_behind(tmp_path: Path) -> None:
    argv = [sys.executable, "-m", "twolayer", "collect", "-o", str(tmp_path / "out")]
    proc = subprocess.Popen(
        [*argv, "--workers", "2", "--trials", "20", "--no-progress"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
    )
    try:
        children: set[int] = set()
        for _ in range(600):  # the two workers and loky's resource tracker
            children |= _children(proc.pid)
            if len(children) >= 3 or proc.poll() is not None:
                break
            time.sleep(0.2)
        assert proc.poll() is None, "the collection ended before it could be killed"
        assert len(children) >= 3
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        for _ in range(300):
            if not _alive(children):
                break
            time.sleep(0.2)
        left = _alive(children)
        for pid in left:  # do not leave them to the next test either
            os.kill(pid, signal.SIGKILL)
        assert not left, f"processes left behind: {sorted(left)}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
