"""Reader and writer for Cassandra's ``.POMDP`` text format (pomdp-solve's input format).

Spec: A. R. Cassandra, "POMDP file format", http://pomdp.org/code/pomdp-file-spec.html, and
its grammar page. What this reader accepts, and every assumption it makes, is listed in
``docs/pomdp-format.md``.

The reader works in three stages (parsing apart from validation):

1. **Tokens.** Comments (``#`` to the end of the line) are dropped; a token is a single
   ``:`` or a maximal run of characters that are neither white space nor ``:``. The fast
   path is one ``str.split`` over the whole text; the line and column of a token are
   recovered only when a message needs them (:meth:`_Tokens.positions`).
2. **Raw entries.** A recursive-descent parser reads the preamble and turns every ``T:``,
   ``O:`` and ``R:`` entry into *writes*: a cell pattern (``-1`` = ``*`` wildcard), a value
   and a sequence number (the entry's place in the file). Rows and matrices become one write
   per number, converted to floats a whole run at a time.
3. **Model.** The value of a cell is the value of the *last* write that matches it (later
   entries override earlier ones). Writes are grouped by wildcard pattern and looked up with
   sorted keys (:class:`_LastWrite`), so ``*`` is never expanded over zeros and no dense
   ``S x S`` array is built for a large model. Rows are checked, near-misses normalised
   (:class:`ProbabilityNormalisedWarning`), rewards reduced to ``R[a, s]`` and the model is
   built with :meth:`POMDP.from_arrays` (dense up to 2000 states, sparse above).

Rewards ``R: a : s : s' : o  r`` are reduced to the expected immediate reward
``R[a, s] = sum_{s', o} T[a][s, s'] O[a][s', o] r(a, s, s', o)``; where every reachable
``(s', o)`` of a row carries the same ``r`` the result is that ``r`` exactly (no rounding).
``values: cost`` negates the rewards (the model always maximises).
"""

from __future__ import annotations

import gzip
import itertools
import re
import warnings
import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from twolayer.errors import InputError
from twolayer.pomdp.model import _DENSE_LIMIT, POMDP, ROW_TOLERANCE, ModelError

if TYPE_CHECKING:
    import scipy.sparse as sp

__all__ = [
    "NormalisedRow",
    "POMDPFormatError",
    "ProbabilityNormalisedWarning",
    "format_pomdp",
    "parse_pomdp",
    "read_pomdp",
    "read_pomdp_text",
    "write_pomdp",
]

EXACT_TOLERANCE = 1e-9
"""Rows that sum to 1 within this are left exactly as written; rows further off (but within
:data:`~twolayer.pomdp.model.ROW_TOLERANCE`) are divided by their sum."""

MAX_COUNT = 1_000_000
"""Largest number of states, actions or observations accepted."""

MAX_CELLS = 50_000_000
"""Largest number of probability cells a file may set to non-zero values (memory guard)."""

_EOF = " end of file "
"""Padding token; it contains spaces, so no token of a file can equal it."""

_PAD = 16
_SHORT_ROW = 64
"""Rows up to this length are parsed like single entries (see :meth:`_Parser.short_row`)."""
_PREAMBLE = ("discount", "values", "states", "actions", "observations")
_NUMBER_CHARS = frozenset("0123456789.eE+-")
_NOT_NUMBER = str.maketrans("", "", "0123456789.eE+-")
_TOKEN = re.compile(r"[^\s:]+|:")
_COMMENT = re.compile(r"#[^\n]*")
_CHUNK = 1 << 20
"""Characters of text tokenised at a time (the chunk then runs on to the end of its line)."""


class POMDPFormatError(InputError):
    """A malformed ``.POMDP`` file; the message names the file, line and column."""


@dataclass(frozen=True)
class NormalisedRow:
    """One probability row that summed to 1 only within the tolerance and was normalised."""

    kind: str
    """``"T"``, ``"O"`` or ``"start"``."""
    action: int
    """The action (-1 for the start belief)."""
    state: int
    """The row: the state for ``T``, the next state for ``O`` (-1 for the start belief)."""
    total: float
    """What the row summed to before normalisation."""
    line: int | None
    """Line of the last entry that wrote into the row."""

    def describe(self) -> str:
        where = f" (line {self.line})" if self.line is not None else ""
        if self.kind == "start":
            return f"start{where} summed to {self.total:.9g}"
        row = "state" if self.kind == "T" else "next state"
        return (
            f"{self.kind}[action {self.action}, {row} {self.state}]{where} "
            f"summed to {self.total:.9g}"
        )


class ProbabilityNormalisedWarning(UserWarning):
    """Probability rows summed to 1 only within 1e-5 and were divided by their sum.

    ``rows`` holds every such row (:class:`NormalisedRow`); the message names the file and
    the first few rows with their lines.
    """

    def __init__(self, message: str, rows: tuple[NormalisedRow, ...] = ()) -> None:
        super().__init__(message)
        self.rows = rows


# ---- stage 1: tokens ----------------------------------------------------------------------


class _Tokens:
    """The token list of one file, with positions recovered on demand."""

    def __init__(self, text: str, path: str) -> None:
        if "\r" in text:
            text = text.replace("\r\n", "\n").replace("\r", "\n")
        self.text = text
        self.path = path
        # Split a megabyte of lines at a time and keep one string object per distinct token:
        # a large file repeats few distinct words (RockSample_7_8: 3.3 million tokens), so the
        # list holds pointers to shared strings instead of a new string per token.
        words: list[str] = []
        unique: dict[str, str] = {}
        start = 0
        while start < len(text):
            end = text.find("\n", start + _CHUNK)
            end = len(text) if end < 0 else end + 1
            part = _COMMENT.sub("", text[start:end]).replace(":", " : ").split()
            words.extend(map(unique.setdefault, part, part))
            start = end
        self.n = len(words)
        self.last_length = len(words[-1]) if words else 0
        words.extend([_EOF] * _PAD)
        self.words = words

    def release(self) -> None:
        """Drop the token list once the parser is done (errors need only the text)."""
        self.words = []

    def positions(self, indices: Iterable[int]) -> dict[int, tuple[int, int]]:
        """``{token index: (line, column)}``, both 1-based; padding maps to the file's end."""
        wanted = sorted(set(indices))
        out: dict[int, tuple[int, int]] = {}
        if wanted and wanted[-1] >= self.n:
            # The end of the file: just after its last token.
            if self.n:
                last_line, last_col = self.positions([self.n - 1])[self.n - 1]
                end = (last_line, last_col + self.last_length)
            else:
                end = (1, 1)
            out.update((idx, end) for idx in wanted if idx >= self.n)
            wanted = [idx for idx in wanted if idx < self.n]
        lines = self.text.split("\n")
        seen = 0
        k = 0
        for line_no, line in enumerate(lines, start=1):
            if k >= len(wanted):
                break
            code = line.split("#", 1)[0]
            count = len(code.replace(":", " : ").split())
            while k < len(wanted) and wanted[k] < seen + count:
                match = next(itertools.islice(_TOKEN.finditer(code), wanted[k] - seen, None))
                out[wanted[k]] = (line_no, match.start() + 1)
                k += 1
            seen += count
        return out

    def error(self, index: int, message: str) -> POMDPFormatError:
        line, column = self.positions([index])[index]
        if index >= self.n:
            message = f"unexpected end of file: {message}"
        return POMDPFormatError(message, path=self.path, line=line, column=column)


def _shown(word: str) -> str:
    return "end of file" if word == _EOF else repr(word)


def _is_number(word: str) -> bool:
    if not word or not _NUMBER_CHARS.issuperset(word):
        return False
    try:
        float(word)
    except ValueError:
        return False
    return True


def _is_index(word: str) -> bool:
    return word.isascii() and word.isdigit()


# ---- stage 2: raw entries -----------------------------------------------------------------


@dataclass
class _Writes:
    """The writes of one kind of entry (``T``, ``O`` or ``R``), in file order.

    Single entries go to the flat lists (fast to append; the value is kept as the index of
    its token and converted with all the others at the end, see :meth:`_Parser.values_at`);
    rows, matrices and keyword forms go to chunks of arrays. ``fields`` holds ``k`` indices
    per write, ``-1`` for ``*``.
    """

    k: int
    flat_fields: list[int] = field(default_factory=list)
    flat_tokens: list[int] = field(default_factory=list)
    flat_values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    flat_seq: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list)

    def constant(self, fields: tuple[int, ...], value: float, seq: int) -> None:
        """One write whose value is not a token (``uniform``, ``identity``)."""
        self.chunks.append(
            (
                np.array([fields], dtype=np.int64),
                np.array([value]),
                np.array([seq], dtype=np.int64),
            )
        )

    def finish(self, values: np.ndarray, entry_tokens: np.ndarray) -> None:
        """Store the single entries' values and sequence numbers (entry ``e`` writes with
        ``2 (e + 1)``; its value token lies after its keyword token)."""
        self.flat_values = values
        tokens = np.asarray(self.flat_tokens, dtype=np.int64)
        self.flat_seq = 2 * np.searchsorted(entry_tokens, tokens, side="right")

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        fields = [np.asarray(self.flat_fields, dtype=np.int64).reshape(-1, self.k)]
        values = [self.flat_values]
        seq = [self.flat_seq]
        for f, v, q in self.chunks:
            fields.append(f)
            values.append(v)
            seq.append(q)
        return np.concatenate(fields), np.concatenate(values), np.concatenate(seq)


@dataclass
class _Raw:
    """What the parser read: plain values, no consistency checks beyond syntax."""

    path: str
    discount: float
    cost: bool
    n_states: int
    n_actions: int
    n_observations: int
    states: tuple[str, ...]
    actions: tuple[str, ...]
    observations: tuple[str, ...]
    start_kind: str
    """``uniform`` | ``vector`` | ``include`` | ``exclude``."""
    start_data: np.ndarray | list[int] | None
    start_token: int | None
    T: _Writes
    O: _Writes
    R: _Writes
    resets: list[tuple[int, int, int]]
    """``T: a : s reset`` rows as (action, state, seq); filled from the start belief."""
    entry_tokens: list[int]
    """Token index of each entry's keyword (entry of a write: :func:`_entry_of`)."""
    matrix_starts: dict[int, int] = field(default_factory=dict)
    """Entry index -> token index of the first number, for T:/O: matrix entries."""


class _Parser:
    def __init__(self, tokens: _Tokens) -> None:
        self.tok = tokens
        self.words = tokens.words
        self.n_states = 0
        self.tables: dict[str, dict[str, int]] = {}

    def fail(self, index: int, message: str) -> POMDPFormatError:
        return self.tok.error(index, message)

    # -- helpers --
    def expect_colon(self, i: int, after: str) -> int:
        if self.words[i] != ":":
            raise self.fail(i, f"expected ':' after {after}, found {_shown(self.words[i])}")
        return i + 1

    def number(self, i: int, what: str) -> float:
        w = self.words[i]
        if not _is_number(w):
            raise self.fail(i, f"expected a number for {what}, found {_shown(w)}")
        value = float(w)
        if not np.isfinite(value):
            raise self.fail(i, f"{what} {w} is not a finite number")
        return value

    def numbers(self, i: int, n: int, what: str) -> np.ndarray:
        """The ``n`` numbers starting at token ``i`` as float64, (n,)."""
        run = self.words[i : i + n]
        if not "".join(run).translate(_NOT_NUMBER):
            try:
                values = np.array(run, dtype=np.float64)
            except ValueError:
                values = None
            if values is not None and np.all(np.isfinite(values)):
                return values
        for j, w in enumerate(run):
            if not _is_number(w) or not np.isfinite(float(w)):
                raise self.fail(
                    i + j,
                    f"{what} needs {n} numbers, found {j} and then {_shown(w)}",
                )
        raise AssertionError("unreachable")  # pragma: no cover

    def values_at(self, tokens: list[int], what: str, probability: bool) -> np.ndarray:
        """The numbers at the given token indices, all converted at once, (n,)."""
        words = self.words
        texts = [words[k] for k in tokens]
        values = None
        if not "".join(texts).translate(_NOT_NUMBER):
            try:
                values = np.array(texts, dtype=np.float64)
            except ValueError:
                values = None
        if values is None or not np.all(np.isfinite(values)):
            for k in tokens:
                self.number(k, what)
            raise AssertionError("unreachable")  # pragma: no cover
        if probability:
            self.check_probabilities(0, values, what, tokens)
        return values

    def check_probabilities(
        self, i: int, values: np.ndarray, what: str, tokens: list[int] | None = None
    ) -> None:
        """Every value in [0, 1 + tolerance]; value ``j`` is token ``i + j`` (or
        ``tokens[j]``)."""
        bad = np.flatnonzero((values < 0.0) | (values > 1.0 + ROW_TOLERANCE))
        if bad.size:
            j = int(bad[0])
            k = i + j if tokens is None else tokens[j]
            raise self.fail(k, f"{what}: {self.words[k]} is not a probability")

    def names_or_count(self, i: int, what: str) -> tuple[int, tuple[str, ...], int]:
        words = self.words
        what = what.rstrip(":")
        w = words[i]
        if _is_index(w):
            n = int(w)
            if not 0 < n <= MAX_COUNT:
                raise self.fail(i, f"{what}: {n} must be between 1 and {MAX_COUNT}")
            return n, (), i + 1
        names: list[str] = []
        seen: set[str] = set()
        j = i
        while True:
            w = words[j]
            if (
                w == _EOF
                or words[j + 1] == ":"
                or (w == "start" and words[j + 1] in ("include", "exclude"))
            ):
                break
            if w == ":" and j == i:
                raise self.fail(j, f"{what}: a second ':'; expected a count or names")
            if w == ":" or w == "*" or _is_index(w):
                raise self.fail(j, f"{what}: {_shown(w)} cannot be a name")
            if w in seen:
                raise self.fail(j, f"{what}: name {w!r} is given twice")
            seen.add(w)
            names.append(w)
            j += 1
            if len(names) > MAX_COUNT:
                raise self.fail(j, f"{what}: more than {MAX_COUNT} names")
        if not names:
            raise self.fail(i, f"{what}: expected a count or a list of names")
        return len(names), tuple(names), j

    # -- the file --
    def parse(self) -> _Raw:
        words = self.words
        i = 0
        discount: float | None = None
        cost: bool | None = None
        counts: dict[str, tuple[int, tuple[str, ...]]] = {}
        start_kind = "uniform"
        start_data: np.ndarray | list[int] | None = None
        start_token: int | None = None
        start_seen = False
        while True:
            w = words[i]
            if w in _PREAMBLE and words[i + 1] == ":":
                if (w == "discount" and discount is not None) or w in counts:
                    raise self.fail(i, f"'{w}:' is given twice")
                if w == "values" and cost is not None:
                    raise self.fail(i, "'values:' is given twice")
                if start_seen:
                    raise self.fail(i, f"'{w}:' must come before 'start'")
                j = i + 2
                if w == "discount":
                    discount = self.number(j, "the discount")
                    if not 0.0 < discount <= 1.0:
                        raise self.fail(j, f"discount {words[j]} is not in (0, 1]")
                    i = j + 1
                elif w == "values":
                    kind = words[j]
                    if kind not in ("reward", "rewards", "cost", "costs"):
                        raise self.fail(j, f"values: expected reward or cost, found {_shown(kind)}")
                    cost = kind.startswith("cost")
                    i = j + 1
                else:
                    n, names, i = self.names_or_count(j, f"{w}:")
                    counts[w] = (n, names)
            elif w == "start" and not start_seen:
                if "states" not in counts:
                    raise self.fail(i, "'start' must come after 'states:'")
                start_seen = True
                start_token = i
                start_kind, start_data, i = self.start(i, *counts["states"])
            elif (w in ("T", "O", "R") and words[i + 1] == ":") or w == _EOF:
                break
            else:
                raise self.fail(
                    i,
                    f"expected a preamble line ({', '.join(p + ':' for p in _PREAMBLE)}, "
                    f"start) or a T:, O: or R: entry, found {_shown(w)}",
                )
        for key in ("states", "actions", "observations"):
            if key not in counts:
                raise self.fail(i, f"the preamble has no '{key}:' line")
        n_s, states = counts["states"]
        n_a, actions = counts["actions"]
        n_z, observations = counts["observations"]
        if n_a * n_s * n_s * n_z >= 2**62 or n_a * n_s > 100 * MAX_COUNT:
            raise self.fail(0, f"model too large ({n_s} states, {n_a} actions, {n_z} obs.)")
        raw = _Raw(
            path=self.tok.path,
            discount=1.0 if discount is None else discount,
            cost=bool(cost),
            n_states=n_s,
            n_actions=n_a,
            n_observations=n_z,
            states=states,
            actions=actions,
            observations=observations,
            start_kind=start_kind,
            start_data=start_data,
            start_token=start_token,
            T=_Writes(3),
            O=_Writes(3),
            R=_Writes(4),
            resets=[],
            entry_tokens=[],
        )
        self.entries(i, raw)
        return raw

    def start(
        self, i: int, n_s: int, names: tuple[str, ...]
    ) -> tuple[str, np.ndarray | list[int] | None, int]:
        words = self.words
        table = {name: k for k, name in enumerate(names)}
        if words[i + 1] in ("include", "exclude"):
            kind = words[i + 1]
            j = self.expect_colon(i + 2, f"'start {kind}'")
            chosen: list[int] = []
            while words[j] != _EOF and words[j + 1] != ":":
                chosen.append(self.ref(j, table, n_s, "state", wildcard=False))
                j += 1
            if not chosen:
                raise self.fail(j, f"'start {kind}:' lists no states")
            return kind, chosen, j
        j = self.expect_colon(i + 1, "'start'")
        w = words[j]
        if w == "uniform":
            return "uniform", None, j + 1
        if not _is_number(w):
            k = self.ref(j, table, n_s, "start state", wildcard=False)
            return "vector", np.eye(1, n_s, k).ravel(), j + 1
        run = 0
        while run <= n_s and _is_number(words[j + run]):
            run += 1
        if run == 1 and n_s > 1 and _is_index(w):
            k = self.ref(j, table, n_s, "start state", wildcard=False)
            return "vector", np.eye(1, n_s, k).ravel(), j + 1
        if run != n_s:
            raise self.fail(j, f"start: expected {n_s} probabilities, found {run} numbers")
        values = self.numbers(j, n_s, "start")
        self.check_probabilities(j, values, "start")
        return "vector", values, j + n_s

    def ref(self, i: int, table: dict[str, int], n: int, what: str, wildcard: bool = True) -> int:
        w = self.words[i]
        k = table.get(w)
        if k is not None:
            return k
        if w == "*" and wildcard:
            return -1
        if _is_index(w):
            k = int(w)
            if k < n:
                return k
            raise self.fail(i, f"{what} index {k} is out of range (there are {n})")
        raise self.fail(i, f"unknown {what} {_shown(w)}")

    def entries(self, i: int, raw: _Raw) -> None:
        """The ``T:``/``O:``/``R:`` entries from token ``i`` to the end of the file.

        The loop handles the single-number forms inline (they are almost all of a large
        file); rows, matrices and keywords go to :meth:`row`, :meth:`matrix` and
        :meth:`reward_rows`.
        """
        words = self.words
        n_s, n_a, n_z = raw.n_states, raw.n_actions, raw.n_observations
        self.n_states = n_s
        st = {name: k for k, name in enumerate(raw.states)}
        ac = {name: k for k, name in enumerate(raw.actions)}
        ob = {name: k for k, name in enumerate(raw.observations)}
        for k in range(max(n_s, n_a, n_z)):
            # Indices written as numbers resolve through the same tables (fast path).
            key = str(k)
            if k < n_s and key not in st:
                st[key] = k
            if k < n_a and key not in ac:
                ac[key] = k
            if k < n_z and key not in ob:
                ob[key] = k
        st["*"] = ac["*"] = ob["*"] = -1
        self.tables = {"state": st, "action": ac, "observation": ob}
        ref = self.ref
        new_entry = raw.entry_tokens.append
        T, O, R = raw.T, raw.O, raw.R
        # kind -> (write, value, columns table, columns, what the columns are)
        kinds = {
            "T": (T.flat_fields.extend, T.flat_tokens.append, st, n_s, "next state"),
            "O": (O.flat_fields.extend, O.flat_tokens.append, ob, n_z, "observation"),
        }
        r_write, r_value = R.flat_fields.extend, R.flat_tokens.append
        numeric = _NUMBER_CHARS
        while True:
            kw = words[i]
            if words[i + 1] != ":" or kw not in ("T", "O", "R"):
                if kw == _EOF:
                    break
                if kw in _PREAMBLE or kw == "start":
                    raise self.fail(i, f"'{kw}' must come before the T:, O: and R: entries")
                if _is_number(kw) and raw.entry_tokens:
                    raise self.extra_number(i, raw)
                raise self.fail(i, f"expected a T:, O: or R: entry, found {_shown(kw)}")
            new_entry(i)
            a = ac.get(words[i + 2])
            if a is None:
                a = ref(i + 2, ac, n_a, "action")
            if kw == "R":
                if words[i + 3] != ":":
                    raise self.fail(
                        i + 3, f"expected ':' after the action, found {_shown(words[i + 3])}"
                    )
                s = st.get(words[i + 4])
                if s is None:
                    s = ref(i + 4, st, n_s, "state")
                if words[i + 5] != ":" or words[i + 7] != ":":
                    i = self.reward_rows(i, a, s, raw)
                    continue
                x = st.get(words[i + 6])
                if x is None:
                    x = ref(i + 6, st, n_s, "next state")
                o = ob.get(words[i + 8])
                if o is None:
                    o = ref(i + 8, ob, n_z, "observation")
                if words[i + 9][0] not in numeric:
                    self.number(i + 9, "the reward")  # raises
                r_write((a, s, x, o))
                r_value(i + 9)
                i += 10
                continue
            write, value, cols_table, cols, cols_what = kinds[kw]
            if words[i + 3] != ":":
                if _is_number(words[i + 3]):
                    raw.matrix_starts[len(raw.entry_tokens) - 1] = i + 3
                i = self.matrix(i + 3, kw, a, cols, 2 * len(raw.entry_tokens), raw)
                continue
            s = st.get(words[i + 4])
            if s is None:
                s = ref(i + 4, st, n_s, "state" if kw == "T" else "next state")
            if words[i + 5] != ":":
                i = self.row(i + 5, kw, a, s, cols, raw)
                continue
            x = cols_table.get(words[i + 6])
            if x is None:
                x = ref(i + 6, cols_table, cols, cols_what)
            if words[i + 7][0] not in numeric:
                self.number(i + 7, "the probability")  # raises
            write((a, s, x))
            value(i + 7)
            i += 8
        starts = np.asarray(raw.entry_tokens, dtype=np.int64)
        T.finish(self.values_at(T.flat_tokens, "the probability", True), starts)
        O.finish(self.values_at(O.flat_tokens, "the probability", True), starts)
        R.finish(self.values_at(R.flat_tokens, "the reward", False), starts)

    def extra_number(self, i: int, raw: _Raw) -> POMDPFormatError:
        """The error for a number at token ``i`` where an entry should start: the entry
        before it has too many numbers. When that entry's numbers are laid out one row per
        line, the first line with more numbers than a row is the one named."""
        words = self.words
        entry = raw.entry_tokens[-1]
        kw = words[entry]
        width = self.n_states if kw == "T" else raw.n_observations
        first = i
        while first > entry and _is_number(words[first - 1]):
            first -= 1
        where = self.tok.positions(range(first, i + 1))
        lines = [where[k][0] for k in range(first, i + 1)]
        for line in dict.fromkeys(lines):
            on_line = [k for k, n in zip(range(first, i + 1), lines, strict=True) if n == line]
            if len(on_line) > width and line != lines[-1]:
                return self.fail(
                    on_line[width],
                    f"{kw}: {len(on_line)} numbers on this line, but a row has {width} "
                    "(the entry has more numbers than it takes)",
                )
        return self.fail(
            i, f"{kw}: a number after the entry's last value (it has more numbers than it takes)"
        )

    def row(self, j: int, kw: str, a: int, s: int, cols: int, raw: _Raw) -> int:
        """``T: a : s`` / ``O: a : s'`` followed by ``uniform``, ``reset`` or ``cols`` numbers."""
        target = raw.T if kw == "T" else raw.O
        seq = 2 * len(raw.entry_tokens)
        w = self.words[j]
        if w == "uniform":
            target.constant((a, s, -1), 1.0 / cols, seq)
            return j + 1
        if w == "reset":
            if kw != "T":
                raise self.fail(j, "'reset' is only allowed in a T: row")
            raw.resets.append((a, s, seq))
            return j + 1
        if cols <= _SHORT_ROW:
            self.short_row(j, cols, f"the {kw}: row", target, (a, s))
            return j + cols
        vals = self.numbers(j, cols, f"the {kw}: row")
        self.check_probabilities(j, vals, f"{kw}: row")
        f = np.empty((cols, 3), dtype=np.int64)
        f[:, 0], f[:, 1], f[:, 2] = a, s, np.arange(cols)
        target.chunks.append((f, vals, np.full(cols, seq, dtype=np.int64)))
        return j + cols

    def short_row(
        self, j: int, cols: int, what: str, target: _Writes, prefix: tuple[int, ...]
    ) -> None:
        """A row of ``cols`` numbers from token ``j`` as single writes (cheaper than arrays
        for short rows); the values are converted with the single entries'."""
        words = self.words
        for k in range(j, j + cols):
            if words[k][0] not in _NUMBER_CHARS:
                self.numbers(j, cols, what)  # raises, naming the count
        target.flat_fields.extend([v for x in range(cols) for v in (*prefix, x)])
        target.flat_tokens.extend(range(j, j + cols))

    def reward_rows(self, i: int, a: int, s: int, raw: _Raw) -> int:
        """``R: a : s`` + an (S, Z) matrix, or ``R: a : s : s'`` + a row of Z rewards."""
        words = self.words
        n_s, n_z = raw.n_states, raw.n_observations
        seq = 2 * len(raw.entry_tokens)
        j = i + 5
        if words[j] != ":":
            vals = self.numbers(j, n_s * n_z, "the reward matrix")
            grid = np.indices((n_s, n_z)).reshape(2, -1).T
            f = np.empty((n_s * n_z, 4), dtype=np.int64)
            f[:, 0], f[:, 1], f[:, 2:] = a, s, grid
            raw.R.chunks.append((f, vals, np.full(vals.size, seq, dtype=np.int64)))
            return j + n_s * n_z
        x = self.ref(j + 1, self.tables["state"], n_s, "next state")
        j += 2
        if n_z <= _SHORT_ROW:
            self.short_row(j, n_z, "the reward row", raw.R, (a, s, x))
            return j + n_z
        vals = self.numbers(j, n_z, "the reward row")
        f = np.empty((n_z, 4), dtype=np.int64)
        f[:, 0], f[:, 1], f[:, 2], f[:, 3] = a, s, x, np.arange(n_z)
        raw.R.chunks.append((f, vals, np.full(n_z, seq, dtype=np.int64)))
        return j + n_z

    def matrix(self, j: int, kw: str, a: int, cols: int, seq: int, raw: _Raw) -> int:
        """``T: a`` / ``O: a`` followed by ``uniform``, ``identity`` or an (S, cols) matrix."""
        n_s = self.n_states
        target = raw.T if kw == "T" else raw.O
        w = self.words[j]
        if w == "uniform":
            target.constant((a, -1, -1), 1.0 / cols, seq)
            return j + 1
        if w == "identity":
            if n_s != cols:
                raise self.fail(j, f"'identity' needs a square matrix, this one is {n_s}x{cols}")
            # Everything 0 (write seq - 1), then the diagonal 1 (write seq).
            target.constant((a, -1, -1), 0.0, seq - 1)
            f = np.empty((n_s, 3), dtype=np.int64)
            f[:, 0], f[:, 1], f[:, 2] = a, np.arange(n_s), np.arange(n_s)
            target.chunks.append((f, np.ones(n_s), np.full(n_s, seq, dtype=np.int64)))
            return j + 1
        if w == "reset":
            raise self.fail(j, "'reset' is only allowed in a T: row")
        vals = self.numbers(j, n_s * cols, f"the {kw}: matrix")
        self.check_probabilities(j, vals, f"{kw}: matrix")
        grid = np.indices((n_s, cols)).reshape(2, -1).T
        f = np.empty((n_s * cols, 3), dtype=np.int64)
        f[:, 0], f[:, 1:] = a, grid
        target.chunks.append((f, vals, np.full(vals.size, seq, dtype=np.int64)))
        return j + n_s * cols


# ---- stage 3: the model -------------------------------------------------------------------


def _encode(cells: np.ndarray, dims: np.ndarray) -> np.ndarray:
    """Mixed-radix int64 key of each row of ``cells`` (m, k) over sizes ``dims`` (k,)."""
    key = np.zeros(cells.shape[0], dtype=np.int64)
    for j in range(cells.shape[1]):
        key = key * int(dims[j]) + cells[:, j]
    return key


def _decode(key: np.ndarray, dims: np.ndarray) -> np.ndarray:
    out = np.empty((key.size, dims.size), dtype=np.int64)
    for j in range(dims.size - 1, -1, -1):
        key, out[:, j] = np.divmod(key, int(dims[j]))
    return out


class _LastWrite:
    """For any cell, the value and sequence number of the last write that matches it.

    Writes are grouped by which fields are wildcards; within a group the last write per key
    is kept, sorted by key. A cell looks itself up in every group (binary search) and takes
    the match with the highest sequence number.
    """

    def __init__(
        self, fields: np.ndarray, values: np.ndarray, seq: np.ndarray, dims: np.ndarray
    ) -> None:
        self.dims = dims
        self.groups: list[tuple[list[int], np.ndarray, np.ndarray, np.ndarray]] = []
        k = dims.size
        mask = (fields < 0).astype(np.int64) @ (1 << np.arange(k, dtype=np.int64))
        for pattern in np.flatnonzero(np.bincount(mask)):
            sel = mask == pattern
            spec = [j for j in range(k) if not (int(pattern) >> j) & 1]
            key = _encode(fields[sel][:, spec], dims[spec])
            q, v = seq[sel], values[sel]
            order = np.lexsort((q, key))
            key, q, v = key[order], q[order], v[order]
            last = np.ones(key.size, dtype=bool)
            last[:-1] = key[1:] != key[:-1]
            self.groups.append((spec, key[last], q[last], v[last]))

    def lookup(self, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(values, seq)`` for cells (m, k); seq is -1 (value 0) where nothing matches."""
        m = cells.shape[0]
        best_seq = np.full(m, -1, dtype=np.int64)
        best_val = np.zeros(m, dtype=np.float64)
        for spec, key, q, v in self.groups:
            ck = _encode(cells[:, spec], self.dims[spec])
            pos = np.minimum(np.searchsorted(key, ck), key.size - 1)
            hit = key[pos] == ck
            better = hit & (q[pos] > best_seq)
            best_seq[better] = q[pos[better]]
            best_val[better] = v[pos[better]]
        return best_val, best_seq


def _expand(fields: np.ndarray, dims: np.ndarray, path: str) -> np.ndarray:
    """Every explicit cell (m, k) matched by the writes ``fields`` (n, k)."""
    k = dims.size
    if fields.shape[0] == 0:
        return np.empty((0, k), dtype=np.int64)
    mask = (fields < 0).astype(np.int64) @ (1 << np.arange(k, dtype=np.int64))
    parts = []
    total = 0
    for pattern in np.flatnonzero(np.bincount(mask)):
        sub = fields[mask == pattern]
        wild = [j for j in range(k) if (int(pattern) >> j) & 1]
        if not wild:
            parts.append(sub)
            total += sub.shape[0]
            continue
        size = int(np.prod(dims[wild]))
        total += sub.shape[0] * size
        if total > MAX_CELLS:
            raise POMDPFormatError(
                f"the entries set more than {MAX_CELLS} probabilities to non-zero values",
                path=path,
            )
        grid = np.indices(tuple(int(d) for d in dims[wild])).reshape(len(wild), -1).T
        cells = np.repeat(sub, size, axis=0)
        cells[:, wild] = np.tile(grid, (sub.shape[0], 1))
        parts.append(cells)
    return np.concatenate(parts)


@dataclass
class _Table:
    """Final non-zero cells of T or O, sorted by (action, row, column)."""

    a: np.ndarray
    row: np.ndarray
    col: np.ndarray
    p: np.ndarray
    seq: np.ndarray


def _probabilities(
    writes: _Writes,
    extra: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
    dims: np.ndarray,
    kind: str,
    raw: _Raw,
    tok: _Tokens,
    normalised: list[tuple[str, int, int, float, int]],
) -> _Table:
    fields, values, seq = writes.arrays()
    for f, v, q in extra:
        fields, values, seq = (
            np.concatenate([fields, f]),
            np.concatenate([values, v]),
            np.concatenate([seq, q]),
        )
    cand = _expand(fields[values != 0.0], dims, raw.path)
    keys = np.sort(_encode(cand, dims))
    keys = keys[np.r_[True, keys[1:] != keys[:-1]]] if keys.size else keys
    cells = _decode(keys, dims)
    if fields.shape[0]:
        val, last = _LastWrite(fields, values, seq, dims).lookup(cells)
    else:
        val, last = np.zeros(0), np.zeros(0, dtype=np.int64)
    keep = val != 0.0
    cells, val, last = cells[keep], val[keep], last[keep]
    n_a, n_rows = int(dims[0]), int(dims[1])
    row_id = cells[:, 0] * n_rows + cells[:, 1]
    sums = np.bincount(row_id, weights=val, minlength=n_a * n_rows)
    row_word = "state" if kind == "T" else "next state"
    empty = np.flatnonzero(sums == 0.0)
    if empty.size:
        a, s = divmod(int(empty[0]), n_rows)
        raise POMDPFormatError(
            f"{kind}: no probabilities are given for action {_name(raw.actions, a)}, "
            f"{row_word} {_name(raw.states, s)}"
            + (f" (and {empty.size - 1} more rows)" if empty.size > 1 else ""),
            path=raw.path,
        )
    off = np.abs(sums - 1.0)
    bad = np.flatnonzero(off > ROW_TOLERANCE)
    if bad.size:
        r = int(bad[0])
        a, s = divmod(r, n_rows)
        index = _row_token(raw, _entry_of(int(last[row_id == r].max())), s, int(dims[2]))
        line, column = tok.positions([index])[index]
        raise POMDPFormatError(
            f"{kind}: the row for action {_name(raw.actions, a)}, {row_word} "
            f"{_name(raw.states, s)} sums to {sums[r]:.9g}, not 1"
            + (f" (and {bad.size - 1} more rows)" if bad.size > 1 else ""),
            path=raw.path,
            line=line,
            column=column,
        )
    fix = np.flatnonzero(off > EXACT_TOLERANCE)
    if fix.size:
        val = val / np.where(off > EXACT_TOLERANCE, sums, 1.0)[row_id]
        # row_id is sorted (cells are sorted by key): the last write of each row at once.
        starts = np.flatnonzero(np.r_[True, row_id[1:] != row_id[:-1]])
        row_last = np.full(n_a * n_rows, -1, dtype=np.int64)
        row_last[row_id[starts]] = np.maximum.reduceat(last, starts)
        for row in fix.tolist():
            a, s = divmod(row, n_rows)
            index = _row_token(raw, _entry_of(int(row_last[row])), s, int(dims[2]))
            normalised.append((kind, a, s, float(sums[row]), index))
    return _Table(cells[:, 0], cells[:, 1], cells[:, 2], val, last)


def _row_token(raw: _Raw, entry: int, row: int, cols: int) -> int:
    """Where row ``row`` of ``entry`` is written: its first number in a matrix entry, else
    the entry's keyword."""
    first = raw.matrix_starts.get(entry)
    return raw.entry_tokens[entry] if first is None else first + row * cols


def _entry_of(seq: int) -> int:
    """Index of the entry that made the write with sequence number ``seq``."""
    return (seq + 1) // 2 - 1


def _name(names: tuple[str, ...], k: int) -> str:
    return repr(names[k]) if names else str(k)


def _start(raw: _Raw, tok: _Tokens, normalised: list) -> np.ndarray:
    n_s = raw.n_states
    if raw.start_kind == "uniform":
        return np.full(n_s, 1.0 / n_s)
    if raw.start_kind in ("include", "exclude"):
        chosen = np.zeros(n_s, dtype=bool)
        chosen[np.asarray(raw.start_data, dtype=np.int64)] = True
        if raw.start_kind == "exclude":
            chosen = ~chosen
        if not chosen.any():
            raise tok.error(raw.start_token or 0, "start exclude: leaves no state")
        return np.where(chosen, 1.0 / chosen.sum(), 0.0)
    start = np.asarray(raw.start_data, dtype=np.float64)
    total = float(start.sum())
    if abs(total - 1.0) > ROW_TOLERANCE:
        raise tok.error(raw.start_token or 0, f"start: the probabilities sum to {total:.9g}, not 1")
    if abs(total - 1.0) > EXACT_TOLERANCE:
        normalised.append(("start", -1, -1, total, raw.start_token or 0))
        start = start / total
    return start


def _dense(table: _Table, n_a: int, n_rows: int, n_cols: int) -> np.ndarray:
    out = np.zeros((n_a, n_rows, n_cols))
    out[table.a, table.row, table.col] = table.p
    return out


def _csr(table: _Table, n_a: int, n_rows: int, n_cols: int) -> tuple[sp.csr_array, ...]:
    import scipy.sparse as sp

    out = []
    bounds = np.searchsorted(table.a, np.arange(n_a + 1))
    for a in range(n_a):
        lo, hi = bounds[a], bounds[a + 1]
        rows = table.row[lo:hi]
        indptr = np.zeros(n_rows + 1, dtype=np.int64)
        np.cumsum(np.bincount(rows, minlength=n_rows), out=indptr[1:])
        out.append(sp.csr_array((table.p[lo:hi], table.col[lo:hi], indptr), shape=(n_rows, n_cols)))
    return tuple(out)


def _rewards(raw: _Raw, T: _Table, O: _Table) -> np.ndarray:
    """``R[a, s]`` (A, S): the expected reward over the reachable ``(s', o)`` of each row."""
    n_s, n_a, n_z = raw.n_states, raw.n_actions, raw.n_observations
    R = np.zeros((n_a, n_s))
    fields, values, seq = raw.R.arrays()
    if fields.shape[0] == 0:
        return R
    dims = np.array([n_a, n_s, n_s, n_z], dtype=np.int64)
    table = _LastWrite(fields, values, seq, dims)
    t_bounds = np.searchsorted(T.a, np.arange(n_a + 1))
    o_bounds = np.searchsorted(O.a, np.arange(n_a + 1))
    for a in range(n_a):
        ts, tx, tp = (arr[t_bounds[a] : t_bounds[a + 1]] for arr in (T.row, T.col, T.p))
        orow, oo, op = (arr[o_bounds[a] : o_bounds[a + 1]] for arr in (O.row, O.col, O.p))
        o_count = np.bincount(orow, minlength=n_s)
        o_first = np.zeros(n_s, dtype=np.int64)
        np.cumsum(o_count[:-1], out=o_first[1:])
        cnt = o_count[tx]
        which_t = np.repeat(np.arange(tx.size), cnt)
        offset = np.arange(which_t.size) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        which_o = np.repeat(o_first[tx], cnt) + offset
        cells = np.empty((which_t.size, 4), dtype=np.int64)
        cells[:, 0] = a
        cells[:, 1] = ts[which_t]
        cells[:, 2] = tx[which_t]
        cells[:, 3] = oo[which_o]
        prob = tp[which_t] * op[which_o]
        r, _ = table.lookup(cells)
        # cells are grouped by s (T cells are sorted by state); every state has some.
        starts = np.flatnonzero(np.r_[True, cells[1:, 1] != cells[:-1, 1]])
        states = cells[starts, 1]
        lo = np.minimum.reduceat(r, starts)
        hi = np.maximum.reduceat(r, starts)
        mean = np.add.reduceat(prob * r, starts)
        R[a, states] = np.where(lo == hi, lo, mean)
    return R


def _build(raw: _Raw, tok: _Tokens) -> POMDP:
    n_s, n_a, n_z = raw.n_states, raw.n_actions, raw.n_observations
    normalised: list[tuple[str, int, int, float, int]] = []
    start = _start(raw, tok, normalised)
    extra = []
    for a, s, q in raw.resets:
        nz = np.flatnonzero(start)
        f = np.empty((nz.size + 1, 3), dtype=np.int64)
        f[0] = (a, s, -1)
        f[1:, 0], f[1:, 1], f[1:, 2] = a, s, nz
        extra.append((f, np.r_[0.0, start[nz]], np.r_[q - 1, np.full(nz.size, q)].astype(np.int64)))
    T = _probabilities(raw.T, extra, np.array([n_a, n_s, n_s]), "T", raw, tok, normalised)
    O = _probabilities(raw.O, [], np.array([n_a, n_s, n_z]), "O", raw, tok, normalised)
    R = _rewards(raw, T, O)
    if not np.all(np.isfinite(R)):
        raise POMDPFormatError("the expected rewards overflow to infinity", path=raw.path)
    if raw.cost:
        R = -R
    if normalised:
        lines = tok.positions([idx for *_, idx in normalised[:10]])
        rows = tuple(
            NormalisedRow(kind, a, s, total, lines.get(idx, (None,))[0])
            for kind, a, s, total, idx in normalised
        )
        shown = "; ".join(r.describe() for r in rows[:10])
        more = f"; and {len(rows) - 10} more" if len(rows) > 10 else ""
        warnings.warn(
            ProbabilityNormalisedWarning(
                f"{raw.path}: {len(rows)} probability row(s) normalised to sum to 1: {shown}{more}",
                rows,
            ),
            stacklevel=4,
        )
    # The storage that POMDP.from_arrays would choose, built directly: a small model never
    # passes through scipy.sparse (which takes longer to import than the file to read).
    stack = _dense if n_s <= _DENSE_LIMIT else _csr
    try:
        return POMDP.from_arrays(
            stack(T, n_a, n_s, n_s),
            stack(O, n_a, n_s, n_z),
            R,
            raw.discount,
            start,
            states=raw.states,
            actions=raw.actions,
            observations=raw.observations,
        )
    except ModelError as exc:  # pragma: no cover  (the checks above come first)
        raise POMDPFormatError(exc.message, path=raw.path) from exc


# ---- public API ---------------------------------------------------------------------------


def parse_pomdp(text: str, path: str = "<string>") -> POMDP:
    """The model in ``text`` (the contents of a ``.POMDP`` file); ``path`` names it in errors.

    Raises :class:`POMDPFormatError` for a malformed file and warns with
    :class:`ProbabilityNormalisedWarning` when rows were normalised.
    """
    tok = _Tokens(text, str(path))
    raw = _Parser(tok).parse()
    tok.release()
    return _build(raw, tok)


def read_pomdp_text(path: str | Path) -> str:
    """The text of a ``.POMDP`` file, plain or gzip-compressed (detected by content)."""
    path = Path(path)
    data = path.read_bytes()
    if data[:2] == b"\x1f\x8b":
        try:
            data = gzip.decompress(data)
        except (OSError, EOFError, zlib.error) as exc:
            raise POMDPFormatError(f"not a valid gzip file ({exc})", path=str(path)) from exc
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise POMDPFormatError("the file is not UTF-8 text", path=str(path), line=line) from exc


def read_pomdp(path: str | Path) -> POMDP:
    """The model in a ``.POMDP`` file (plain or ``.gz``) or in a ``.npz`` from
    :func:`~twolayer.pomdp.io.npz.save_npz` (detected by content)."""
    path = Path(path)
    with path.open("rb") as fh:
        magic = fh.read(4)
    if magic == b"PK\x03\x04":
        from twolayer.pomdp.io.npz import load_npz

        return load_npz(path)
    return parse_pomdp(read_pomdp_text(path), str(path))


# ---- writer -------------------------------------------------------------------------------


def _check_names(names: tuple[str, ...], prefix: str, what: str) -> str:
    if names == tuple(f"{prefix}{i}" for i in range(len(names))):
        return str(len(names))
    for name in names:
        if (
            not name
            or name[0].isdigit()
            or name == "*"
            or any(c.isspace() or c in ":#" for c in name)
            or _is_number(name)
        ):
            raise InputError(f"{what} name {name!r} cannot be written in the .POMDP format")
    return " ".join(names)


def _rows(kind: str, matrices: tuple | np.ndarray, out: list[str]) -> None:
    import scipy.sparse as sp

    for a in range(len(matrices)):
        m = sp.csr_array(matrices[a])
        n_rows, n_cols = m.shape
        indptr, indices, data = m.indptr, m.indices, m.data
        for s in range(n_rows):
            lo, hi = indptr[s], indptr[s + 1]
            if hi - lo > n_cols // 4:
                row = np.zeros(n_cols)
                row[indices[lo:hi]] = data[lo:hi]
                out.append(f"{kind}: {a} : {s}\n" + " ".join(map(repr, row.tolist())))
            else:
                out.extend(
                    f"{kind}: {a} : {s} : {x} {p!r}"
                    for x, p in zip(indices[lo:hi].tolist(), data[lo:hi].tolist(), strict=True)
                )


def format_pomdp(model: POMDP) -> str:
    """``model`` as ``.POMDP`` text, floats at full precision (``repr``).

    Rows with more than a quarter non-zeros are written as dense rows, the others as single
    entries. ``read(write(m)) == m`` exactly for every model whose rows sum to 1 within
    1e-9 (every model the reader returns).
    """
    out = [
        "# twolayer .POMDP file",
        f"discount: {model.discount!r}",
        "values: reward",
        f"states: {_check_names(model.states, 's', 'state')}",
        f"actions: {_check_names(model.actions, 'a', 'action')}",
        f"observations: {_check_names(model.observations, 'o', 'observation')}",
    ]
    n_s = model.n_states
    if np.array_equal(model.start, np.full(n_s, 1.0 / n_s)):
        out.append("start: uniform")
    else:
        out.append("start:\n" + " ".join(map(repr, model.start.tolist())))
    out.append("")
    _rows("T", model.T, out)
    _rows("O", model.O, out)
    for a, s in zip(*np.nonzero(model.R), strict=True):
        out.append(f"R: {a} : {s} : * : * {float(model.R[a, s])!r}")
    out.append("")
    return "\n".join(out)


def write_pomdp(model: POMDP, path: str | Path) -> None:
    """Write ``model`` to ``path`` as ``.POMDP`` text (gzip-compressed if it ends in ``.gz``)."""
    path = Path(path)
    text = format_pomdp(model).encode("utf-8")
    if path.suffix == ".gz":
        text = gzip.compress(text, mtime=0)
    path.write_bytes(text)
