"""pomdp-solve's policy files: ``.alpha`` (read and write) and ``.pg`` (write).

``.alpha`` (A. R. Cassandra, pomdp-solve ``docs/alpha-file-spec``): for each vector, one line
with the action index, then one line with the ``S`` values, and a blank line between vectors.
``.pg`` (pomdp-solve ``docs/pg-file-spec``): one line per node, ``N A Z1 Z2 ...``: the node id,
its action and, for each observation, the node that follows (``-`` where there is none).
Floats are written with ``repr`` so that a read after a write returns the same vectors.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twolayer.errors import InputError
from twolayer.pomdp.policy import AlphaVectorPolicy, PolicyGraph

__all__ = [
    "AlphaFormatError",
    "format_alpha",
    "parse_alpha",
    "read_alpha",
    "write_alpha",
    "write_pg",
]


class AlphaFormatError(InputError):
    """A malformed ``.alpha`` file; the message names the file and line."""


def parse_alpha(text: str, path: str = "<string>") -> AlphaVectorPolicy:
    """The policy in ``text``: alternating action lines and value lines (blank lines ignored)."""
    lines = [
        (no, line.split("#", 1)[0].split()) for no, line in enumerate(text.split("\n"), start=1)
    ]
    lines = [(no, words) for no, words in lines if words]
    if not lines:
        raise AlphaFormatError("no alpha vectors in the file", path=path, line=1)
    if len(lines) % 2:
        no, _ = lines[-1]
        raise AlphaFormatError("an action line without its line of values", path=path, line=no)
    actions: list[int] = []
    vectors: list[list[float]] = []
    for (a_no, a_words), (v_no, v_words) in zip(lines[::2], lines[1::2], strict=True):
        if (
            len(a_words) != 1
            or not (a_words[0].isascii() and a_words[0].isdigit())
            or len(a_words[0]) > 9
        ):
            raise AlphaFormatError(
                f"expected an action index alone on the line, found {' '.join(a_words)!r}",
                path=path,
                line=a_no,
            )
        try:
            values = [float(w) for w in v_words]
        except ValueError as exc:
            raise AlphaFormatError(f"bad value ({exc})", path=path, line=v_no) from None
        if not np.all(np.isfinite(values)):
            raise AlphaFormatError("values must be finite", path=path, line=v_no)
        if vectors and len(values) != len(vectors[0]):
            raise AlphaFormatError(
                f"{len(values)} values, but the first vector has {len(vectors[0])}",
                path=path,
                line=v_no,
            )
        actions.append(int(a_words[0]))
        vectors.append(values)
    return AlphaVectorPolicy(np.array(vectors), np.array(actions))


def read_alpha(path: str | Path) -> AlphaVectorPolicy:
    """The policy in a ``.alpha`` file."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise AlphaFormatError("the file is not UTF-8 text", path=str(path)) from exc
    return parse_alpha(text, str(path))


def format_alpha(policy: AlphaVectorPolicy) -> str:
    """``policy`` as ``.alpha`` text."""
    blocks = [
        f"{int(a)}\n" + " ".join(map(repr, v.tolist()))
        for a, v in zip(policy.actions, policy.vectors, strict=True)
    ]
    return "\n\n".join(blocks) + "\n"


def write_alpha(policy: AlphaVectorPolicy, path: str | Path) -> None:
    """Write ``policy`` to ``path`` in pomdp-solve's ``.alpha`` format (the same text as
    :func:`format_alpha`, one vector at a time, so that a large policy is never held twice
    as text)."""
    with Path(path).open("w") as fh:
        for k, (a, v) in enumerate(zip(policy.actions.tolist(), policy.vectors, strict=True)):
            fh.write(("\n" if k else "") + f"{a}\n" + " ".join(map(repr, v.tolist())) + "\n")


def write_pg(graph: PolicyGraph, path: str | Path) -> None:
    """Write ``graph`` to ``path`` in pomdp-solve's ``.pg`` format (node ids are 0-based)."""
    lines = []
    for node, (action, succ) in enumerate(
        zip(graph.policy.actions.tolist(), graph.successors.tolist(), strict=True)
    ):
        nxt = " ".join("-" if k < 0 else str(k) for k in succ)
        lines.append(f"{node} {action} {nxt}".rstrip())
    Path(path).write_text("\n".join(lines) + "\n")
