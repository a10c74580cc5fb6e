"""APPL's ``.policy`` files: the XML policy that ``pomdpsol`` (SARSOP) writes and that its
``pomdpsim`` and ``pomdpeval`` read.

The format, as APPL 0.96 writes and reads it::

    <?xml version="1.0" encoding="ISO-8859-1"?>
    <Policy version="0.1" type="value" model="NAME" ...>
    <AlphaVector vectorLength="S" numObsValue="1" numVectors="K">
    <Vector action="a" obsValue="0">v_0 v_1 ... v_{S-1} </Vector>
    <SparseVector action="a" obsValue="0"><Entry>s v_s</Entry>...</SparseVector>
    </AlphaVector> </Policy>

``vectorLength`` is the number of states that are not fully observed and ``obsValue`` the
value of the fully observed part (MOMDP models from ``.pomdpx`` files); a model read from a
Cassandra ``.POMDP`` file has one observed value, so every vector covers all ``S`` states.
``<SparseVector>`` lists only the entries it has (the others are 0). The writer always
writes ``<Vector>`` rows: APPL's own reader parses ``<Entry>`` values with a ``float``
conversion into a ``double``, so dense rows are the form that loads correctly in
``pomdpsim``; values are written with ``repr`` (the shortest text that reads back to the
same float64). The reader uses the standard library's expat parser, which gives the line of
every element for the error messages.
"""

from __future__ import annotations

import xml.parsers.expat
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from twolayer.errors import InputError
from twolayer.pomdp.policy import AlphaVectorPolicy

__all__ = [
    "PolicyXMLError",
    "format_appl_policy",
    "parse_appl_policy",
    "read_appl_policy",
    "write_appl_policy",
]


class PolicyXMLError(InputError):
    """A malformed ``.policy`` file; the message names the file and line."""


def _int_attribute(attrs: dict[str, str], name: str, tag: str, path: str, line: int) -> int:
    text = attrs.get(name)
    if text is None:
        raise PolicyXMLError(f"<{tag}> has no {name} attribute", path=path, line=line)
    try:
        value = int(text)
    except ValueError:
        raise PolicyXMLError(
            f"<{tag}> {name}={text!r} is not a whole number", path=path, line=line
        ) from None
    if value < 0:
        raise PolicyXMLError(f"<{tag}> {name}={value} is negative", path=path, line=line)
    return value


class _Reader:
    """expat handlers that collect the vectors of one ``.policy`` document."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.parser = xml.parsers.expat.ParserCreate()
        self.parser.buffer_text = True
        self.parser.StartElementHandler = self.start
        self.parser.EndElementHandler = self.end
        self.parser.CharacterDataHandler = self.text
        self.length = -1
        self.declared = -1
        self.actions: list[int] = []
        self.vectors: list[np.ndarray] = []
        self.stack: list[str] = []
        self.chunks: list[str] = []
        self.line = 0
        self.entries: list[tuple[int, float]] = []

    def error(self, message: str, line: int | None = None) -> PolicyXMLError:
        return PolicyXMLError(
            message, path=self.path, line=self.parser.CurrentLineNumber if line is None else line
        )

    def start(self, tag: str, attrs: dict[str, str]) -> None:
        line = self.parser.CurrentLineNumber
        parent = self.stack[-1] if self.stack else None
        expected = {
            None: ("Policy",),
            "Policy": ("AlphaVector",),
            "AlphaVector": ("Vector", "SparseVector"),
            "SparseVector": ("Entry",),
        }.get(parent, ())
        if tag not in expected:
            where = f"inside <{parent}>" if parent else "at the top"
            raise self.error(f"unexpected <{tag}> {where}")
        self.stack.append(tag)
        if tag == "AlphaVector":
            if self.length >= 0:
                raise self.error("a second <AlphaVector>")
            self.length = _int_attribute(attrs, "vectorLength", tag, self.path, line)
            observed = int(attrs.get("numObsValue", "1") or 1)
            if observed != 1:
                raise self.error(
                    f"numObsValue={observed}: a policy of a factored (MOMDP) model; only "
                    "policies of flat models (one observed value) can be read"
                )
            if "numVectors" in attrs:
                self.declared = _int_attribute(attrs, "numVectors", tag, self.path, line)
        elif tag in ("Vector", "SparseVector"):
            self.actions.append(_int_attribute(attrs, "action", tag, self.path, line))
            if _int_attribute(attrs, "obsValue", tag, self.path, line) != 0:
                raise self.error(f"<{tag}> obsValue={attrs['obsValue']}: expected 0")
            self.line = line
            self.chunks = []
            self.entries = []
        elif tag == "Entry":
            self.line = line
            self.chunks = []

    def text(self, data: str) -> None:
        if self.stack and self.stack[-1] in ("Vector", "Entry"):
            self.chunks.append(data)
        elif data.strip():
            where = f"<{self.stack[-1]}>" if self.stack else "the document"
            raise self.error(f"unexpected text {data.strip()[:20]!r} in {where}")

    def _numbers(self, words: list[str], what: str) -> np.ndarray:
        try:
            values = np.array(words, dtype=np.float64)
        except ValueError as exc:
            raise self.error(f"bad value in {what} ({exc})", self.line) from None
        if not np.all(np.isfinite(values)):
            raise self.error(f"{what} values must be finite", self.line)
        return values

    def end(self, tag: str) -> None:
        self.stack.pop()
        if tag == "Vector":
            values = self._numbers("".join(self.chunks).split(), "<Vector>")
            if values.shape[0] != self.length:
                raise self.error(
                    f"<Vector> has {values.shape[0]} values, vectorLength is {self.length}",
                    self.line,
                )
            self.vectors.append(values)
        elif tag == "Entry":
            words = "".join(self.chunks).split()
            if len(words) != 2:
                raise self.error("<Entry> needs a state index and a value", self.line)
            if not (words[0].isascii() and words[0].isdigit()):
                raise self.error(f"<Entry> state {words[0]!r} is not an index", self.line)
            s = int(words[0])
            if s >= self.length:
                raise self.error(
                    f"<Entry> state {s} is out of range (vectorLength {self.length})", self.line
                )
            self.entries.append((s, float(self._numbers(words[1:], "<Entry>")[0])))
        elif tag == "SparseVector":
            vector = np.zeros(self.length)
            for s, v in self.entries:
                vector[s] = v
            self.vectors.append(vector)


def parse_appl_policy(data: bytes | str, path: str = "<string>") -> AlphaVectorPolicy:
    """The policy in the ``.policy`` document ``data``; ``path`` names it in errors."""
    reader = _Reader(path)
    try:
        reader.parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as exc:
        raise PolicyXMLError(
            f"not well-formed XML ({xml.parsers.expat.ErrorString(exc.code)})",
            path=path,
            line=exc.lineno,
        ) from None
    if reader.length < 0:
        raise PolicyXMLError("no <AlphaVector> element", path=path, line=1)
    if not reader.vectors:
        raise PolicyXMLError("no alpha vectors in the file", path=path, line=1)
    if reader.declared >= 0 and reader.declared != len(reader.vectors):
        raise PolicyXMLError(
            f"numVectors is {reader.declared} but the file has {len(reader.vectors)} vectors",
            path=path,
            line=1,
        )
    return AlphaVectorPolicy(np.stack(reader.vectors), np.array(reader.actions))


def read_appl_policy(path: str | Path) -> AlphaVectorPolicy:
    """The policy in a ``.policy`` file (pomdpsol's output)."""
    return parse_appl_policy(Path(path).read_bytes(), str(path))


def _head(policy: AlphaVectorPolicy, model: str) -> str:
    # Imported here: xml.sax.saxutils loads urllib.request (20-30 ms), which reading a
    # model or writing another format never needs.
    from xml.sax.saxutils import quoteattr

    n_k, n_s = policy.vectors.shape
    return (
        '<?xml version="1.0" encoding="ISO-8859-1"?>\n'
        f'<Policy version="0.1" type="value" model={quoteattr(model)} '
        'xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
        'xsi:noNamespaceSchemaLocation="policyx.xsd">\n'
        f'<AlphaVector vectorLength="{n_s}" numObsValue="1" numVectors="{n_k}">\n'
    )


def _rows(policy: AlphaVectorPolicy) -> Iterator[str]:
    for a, v in zip(policy.actions.tolist(), policy.vectors, strict=True):
        yield (
            f'<Vector action="{a}" obsValue="0">' + " ".join(map(repr, v.tolist())) + " </Vector>\n"
        )


_TAIL = "</AlphaVector> </Policy>\n"


def format_appl_policy(policy: AlphaVectorPolicy, model: str = "") -> str:
    """``policy`` as a ``.policy`` document; ``model`` is the file name it records."""
    return _head(policy, model) + "".join(_rows(policy)) + _TAIL


def write_appl_policy(policy: AlphaVectorPolicy, path: str | Path, model: str = "") -> None:
    """Write ``policy`` to ``path`` as a ``.policy`` document that APPL's tools read (the
    text of :func:`format_appl_policy`, one vector at a time)."""
    with Path(path).open("w", encoding="iso-8859-1", errors="xmlcharrefreplace") as fh:
        fh.write(_head(policy, model))
        fh.writelines(_rows(policy))
        fh.write(_TAIL)
