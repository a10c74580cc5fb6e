"""Progress bars of the long stages: tqdm's bars on a terminal, plain lines elsewhere.

A bar redrawn in place needs a terminal: written to a file or a pipe, tqdm's carriage
returns and cursor moves (``ESC[A`` for nested bars) become debris. There, :func:`progress_bar`
writes plain lines instead: one at most every ``PLAIN_INTERVAL`` seconds and the last one,
formatted by tqdm, with no carriage return or cursor move; a bar that is not kept
(``leave=False``, e.g. the starts within a training pass) writes no last line.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator, Sized
from typing import IO, Any

from tqdm import tqdm

__all__ = ["PLAIN_INTERVAL", "progress_bar"]

PLAIN_INTERVAL = 10.0
"""Seconds between two plain progress lines [s]."""

_PLAIN_FORMAT = "{desc}: {n_fmt}/{total_fmt} ({percentage:.0f}%) in {elapsed}, {rate_fmt}"


class _PlainLines:
    """A progress report in appended lines, formatted by tqdm: one when at least
    ``PLAIN_INTERVAL`` seconds passed since the last, and a last one at the end (if
    ``leave``). It offers what the stages use of a tqdm bar: iteration, ``update``, ``close``.
    """

    def __init__(
        self,
        iterable: Iterable[Any] | None,
        total: int | None,
        desc: str,
        unit: str,
        leave: bool,
        file: IO[str],
    ) -> None:
        if total is None and isinstance(iterable, Sized):
            total = len(iterable)
        self.iterable, self.total, self.desc, self.unit = iterable, total, desc, unit
        self.leave, self.file = leave, file
        self.n = 0
        self.start = self.last = time.monotonic()
        self.closed = False

    def __iter__(self) -> Iterator[Any]:
        assert self.iterable is not None
        for item in self.iterable:
            yield item
            self.update(1)
        self.close()

    def update(self, n: int = 1) -> None:
        self.n += n
        if time.monotonic() - self.last >= PLAIN_INTERVAL:
            self._line()

    def close(self) -> None:
        if not self.closed and self.leave:
            self._line()
        self.closed = True

    def _line(self) -> None:
        self.last = time.monotonic()
        fmt = _PLAIN_FORMAT if self.total else "{desc}: {n_fmt} in {elapsed}, {rate_fmt}"
        text = tqdm.format_meter(
            self.n,
            self.total,
            self.last - self.start,
            prefix=self.desc,
            unit=self.unit,
            bar_format=fmt,
        )
        self.file.write(text + "\n")
        self.file.flush()


def progress_bar(
    iterable: Iterable[Any] | None = None,
    *,
    desc: str,
    unit: str,
    enabled: bool,
    total: int | None = None,
    leave: bool = True,
    file: IO[str] | None = None,
) -> Any:
    """A tqdm bar over ``iterable`` (or of ``total`` steps, advanced with ``update``) on
    ``file`` (stderr by default): redrawn on a terminal, plain lines elsewhere; nothing when
    not ``enabled``."""
    stream = sys.stderr if file is None else file
    if not enabled:
        return tqdm(iterable, total=total, disable=True)
    isatty = getattr(stream, "isatty", None)
    if callable(isatty) and isatty():
        from tqdm.auto import tqdm as auto

        return auto(iterable, total=total, desc=desc, unit=unit, leave=leave, file=stream)
    return _PlainLines(iterable, total, desc, unit, leave, stream)
