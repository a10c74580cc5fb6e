"""Progress bars written to a file or a pipe are plain lines: no carriage return, no cursor
move, the count and the total in each line."""

from __future__ import annotations

import io

import pytest

import twolayer.arch.progress as progress
from twolayer.arch.progress import progress_bar


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_bar_to_a_file_is_plain_lines(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(progress, "PLAIN_INTERVAL", 0.0)
    out = io.StringIO()
    assert list(progress_bar(range(3), desc="pass 1", unit="start", enabled=True, file=out)) == [
        0,
        1,
        2,
    ]
    bar = progress_bar(total=10, desc="collect", unit="run", enabled=True, file=out)
    bar.update(4)
    bar.update(6)
    bar.close()
    text = out.getvalue()
    assert "\r" not in text and "\x1b" not in text
    lines = text.splitlines()
    assert lines[:3] == [line for line in lines[:3] if line.startswith("pass 1: ")]
    assert [line.split(" (")[0] for line in lines] == [
        "pass 1: 1/3",
        "pass 1: 2/3",
        "pass 1: 3/3",
        "pass 1: 3/3",
        "collect: 4/10",
        "collect: 10/10",
        "collect: 10/10",
    ]


def test_a_bar_that_is_not_kept_writes_no_last_line() -> None:
    out = io.StringIO()
    for _ in progress_bar(range(5), desc="rl", unit="start", enabled=True, leave=False, file=out):
        pass
    assert out.getvalue() == ""


def test_a_disabled_bar_writes_nothing_and_a_terminal_gets_tqdm(tmp_path) -> None:
    out = io.StringIO()
    assert sum(progress_bar(range(4), desc="x", unit="y", enabled=False, file=out)) == 6
    assert out.getvalue() == ""
    term = _Terminal()
    for _ in progress_bar(range(2), desc="train", unit="pass", enabled=True, file=term):
        pass
    assert "\r" in term.getvalue() and "train: 100%" in term.getvalue()
