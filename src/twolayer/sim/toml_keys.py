"""Where each key of a TOML text is: a small lexer over the source, for error messages.

``tomllib`` gives values without positions; :class:`KeyLocator` finds the line and column of
every table header and ``key =`` in the text, so that an error about a value can name the
line it is on (:func:`locate`).
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Mapping

__all__ = ["KeyLocator", "KeyPath", "locate"]

KeyPath = tuple[str | int, ...]
"""A key's path from the top level: table and key names, and array-of-tables indices."""

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


class KeyLocator:
    """Finds the line and column of every table header and ``key =`` in a TOML text.

    A small lexer, not a parser: it follows strings (basic, literal, multi-line), comments
    and brackets so that only keys at the start of a logical line count, and it numbers the
    elements of arrays of tables (``[[walls]]`` → ``("walls", 0)``, ``("walls", 1)``, ...).
    Keys inside inline tables are not located; errors there point at the enclosing key.
    """

    def __init__(self, text: str) -> None:
        self.locations: dict[KeyPath, tuple[int, int]] = {}
        self._arrays: dict[KeyPath, int] = {}
        self._table: KeyPath = ()
        self._scan(text)

    def _scan(self, text: str) -> None:
        depth = 0  # open brackets/braces of a value spanning several lines
        in_string: str | None = None  # the closing delimiter of an open multi-line string
        for lineno, line in enumerate(text.splitlines(), start=1):
            i = 0
            if in_string is None and depth == 0:
                stripped = line.lstrip()
                col = len(line) - len(stripped)
                if stripped.startswith("["):
                    i = self._header(stripped, lineno, col + 1)
                    if i < 0:
                        continue
                    i += col
                elif stripped and not stripped.startswith("#"):
                    end = self._key(stripped, lineno, col + 1)
                    if end < 0:
                        continue
                    i = col + end
            depth, in_string = self._skip_value(line, i, depth, in_string)

    def _header(self, text: str, lineno: int, col: int) -> int:
        is_array = text.startswith("[[")
        start = 2 if is_array else 1
        parts, end = _read_key(text, start)
        if parts is None:
            return -1
        close = "]]" if is_array else "]"
        if not text[end:].lstrip().startswith(close):
            return -1
        resolved: list[str | int] = []
        for k, part in enumerate(parts):
            resolved.append(part)
            key = tuple(resolved)
            last = k == len(parts) - 1
            if last and is_array:
                self._arrays[key] = self._arrays.get(key, 0) + 1
                for old in [a for a in self._arrays if len(a) > len(key) and a[: len(key)] == key]:
                    del self._arrays[old]
            if key in self._arrays and (is_array or not last):
                if last:
                    self.locations.setdefault(key, (lineno, col))
                resolved.append(self._arrays[key] - 1)
        self._table = tuple(resolved)
        self.locations.setdefault(self._table, (lineno, col))
        return text.index(close, end) + len(close)

    def _key(self, text: str, lineno: int, col: int) -> int:
        parts, end = _read_key(text, 0)
        if parts is None or not text[end:].lstrip().startswith("="):
            return -1
        self.locations.setdefault((*self._table, *parts), (lineno, col))
        return text.index("=", end) + 1

    @staticmethod
    def _skip_value(line: str, i: int, depth: int, in_string: str | None) -> tuple[int, str | None]:
        n = len(line)
        while i < n:
            if in_string is not None:
                j = line.find(in_string, i)
                if j < 0:
                    return depth, in_string
                if in_string == '"""':
                    backslashes = len(line[:j]) - len(line[:j].rstrip("\\"))
                    if backslashes % 2:
                        i = j + 1
                        continue
                i, in_string = j + 3, None
                continue
            c = line[i]
            if c == "#":
                break
            if line.startswith('"""', i) or line.startswith("'''", i):
                in_string, i = line[i : i + 3], i + 3
            elif c in "\"'":
                i = _end_of_string(line, i)
            elif c in "[{":
                depth, i = depth + 1, i + 1
            elif c in "]}":
                depth, i = max(0, depth - 1), i + 1
            else:
                i += 1
        return depth, in_string


def _end_of_string(line: str, i: int) -> int:
    """Index just past the single-line string that opens at ``line[i]``."""
    quote = line[i]
    j = i + 1
    while j < len(line):
        if quote == '"' and line[j] == "\\":
            j += 2
            continue
        if line[j] == quote:
            return j + 1
        j += 1
    return j


def _read_key(text: str, i: int) -> tuple[list[str] | None, int]:
    """A dotted key at ``text[i:]`` as its parts, and the index just past it."""
    parts: list[str] = []
    n = len(text)
    while True:
        while i < n and text[i] in " \t":
            i += 1
        if i < n and text[i] in "\"'":
            end = _end_of_string(text, i)
            raw = text[i + 1 : end - 1]
            parts.append(raw if text[i] == "'" else _unescape(raw))
            i = end
        else:
            m = _BARE_KEY.match(text, i)
            if m is None:
                return None, i
            parts.append(m.group())
            i = m.end()
        while i < n and text[i] in " \t":
            i += 1
        if i < n and text[i] == ".":
            i += 1
            continue
        return parts, i


def _unescape(raw: str) -> str:
    try:
        value = tomllib.loads(f'k = "{raw}"')["k"]
    except tomllib.TOMLDecodeError:
        return raw
    return str(value)


def locate(locations: Mapping[KeyPath, tuple[int, int]], path: KeyPath) -> tuple[int, int]:
    """The location of ``path`` or of its longest located prefix; (1, 1) if none is."""
    for k in range(len(path), 0, -1):
        if path[:k] in locations:
            return locations[path[:k]]
    return (1, 1)
