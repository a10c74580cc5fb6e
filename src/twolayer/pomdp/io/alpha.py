"""pomdp-solve's policy files: ``.alpha`` and ``.pg`` (read and write).

``.alpha`` (A. R. Cassandra, pomdp-solve ``docs/alpha-file-spec``): for each vector, one line
with the action index, then one line with the ``S`` values, and a blank line between vectors.
``.pg`` (pomdp-solve ``docs/pg-file-spec``): one line per node, ``N A Z1 Z2 ...``: the node id,
its action and, for each observation, the node that follows (``-`` where there is none).
Node ``k`` of a ``.pg`` file (its ``k``-th line) is vector ``k`` of the ``.alpha`` file
written with it. Floats are written with ``repr`` so that a read after a write returns the
same vectors. Both readers ignore blank lines and ``#`` comments.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple, overload

import numpy as np

from twolayer.errors import InputError
from twolayer.pomdp.policy import AlphaVectorPolicy, PolicyGraph

__all__ = [
    "AlphaFormatError",
    "PGFormatError",
    "PGNodes",
    "format_alpha",
    "parse_alpha",
    "parse_pg",
    "read_alpha",
    "read_pg",
    "write_alpha",
    "write_pg",
]


class AlphaFormatError(InputError):
    """A malformed ``.alpha`` file; the message names the file and line."""


class PGFormatError(InputError):
    """A malformed ``.pg`` file, or one that does not fit the policy read with it; the message
    names the file and, where there is one, the line."""


class PGNodes(NamedTuple):
    """What a ``.pg`` file holds without its ``.alpha`` file: each node's action and
    successors, node ``k`` being the file's ``k``-th node (its id in the file is dropped)."""

    actions: np.ndarray
    """(K,) int64: the action of node ``k``."""
    successors: np.ndarray
    """(K, Z) int64: the node (row) that follows node ``k`` on observation ``o``, ``-1``
    where there is none."""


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


_MAX_ACTION_DIGITS = 9
"""An action index has at most this many digits (as in ``.alpha`` files)."""
_MAX_ID_DIGITS = 18
"""A node id has at most this many digits (it fits an int64)."""


def _count(word: str, digits: int) -> int | None:
    """``word`` as a non-negative integer of at most ``digits`` decimal digits, else None."""
    if word.isascii() and word.isdigit() and len(word) <= digits:
        return int(word)
    return None


def _required_count(word: str, digits: int, what: str, path: str, line: int) -> int:
    """``word`` as a non-negative integer of at most ``digits`` digits, or a
    :class:`PGFormatError` naming ``what`` and the line."""
    value = _count(word, digits)
    if value is None:
        raise PGFormatError(
            f"{what} must be a non-negative integer (at most {digits} digits), found {word!r}",
            path=path,
            line=line,
        )
    return value


def _parse_pg(text: str, path: str) -> tuple[PGNodes, list[int]]:
    """The nodes in ``text`` and the line of each."""
    lines = [
        (no, line.split("#", 1)[0].split()) for no, line in enumerate(text.split("\n"), start=1)
    ]
    lines = [(no, words) for no, words in lines if words]
    if not lines:
        raise PGFormatError("no policy graph nodes in the file", path=path, line=1)
    row_of: dict[int, int] = {}  # node id -> its row (file order)
    last = -1  # the previous node's id
    actions: list[int] = []
    table: list[list[str]] = []
    first_no, first_words = lines[0]
    for no, words in lines:
        if len(words) < 3:
            raise PGFormatError(
                "expected a node id, its action and a successor for each observation, "
                f"found {' '.join(words)!r}",
                path=path,
                line=no,
            )
        node = _required_count(words[0], _MAX_ID_DIGITS, "the node id", path, no)
        if node in row_of:
            raise PGFormatError(
                f"duplicate node id {node} (also on line {lines[row_of[node]][0]})",
                path=path,
                line=no,
            )
        if node < last:
            raise PGFormatError(
                f"node id {node} after node {last}: the ids must increase down the file",
                path=path,
                line=no,
            )
        action = _required_count(words[1], _MAX_ACTION_DIGITS, "the action", path, no)
        if len(words) != len(first_words):
            raise PGFormatError(
                f"{len(words) - 2} successors, but the first node (line {first_no}) has "
                f"{len(first_words) - 2}",
                path=path,
                line=no,
            )
        row_of[node], last = len(actions), node
        actions.append(action)
        table.append(words[2:])
    successors: list[list[int]] = []
    for (no, words), succ in zip(lines, table, strict=True):
        row: list[int] = []
        for o, word in enumerate(succ):
            target = -1 if word == "-" else _count(word, _MAX_ID_DIGITS)
            if target is None:
                raise PGFormatError(
                    f"successor {word!r} (observation {o}) of node {words[0]} is neither a "
                    "node id nor '-'",
                    path=path,
                    line=no,
                )
            if target >= 0 and target not in row_of:
                raise PGFormatError(
                    f"successor {word} (observation {o}) of node {words[0]} is not a node id "
                    "in the file",
                    path=path,
                    line=no,
                )
            row.append(row_of[target] if target >= 0 else -1)
        successors.append(row)
    acts = np.array(actions, dtype=np.int64)
    succ_table = np.array(successors, dtype=np.int64)
    acts.flags.writeable = False
    succ_table.flags.writeable = False
    return PGNodes(acts, succ_table), [no for no, _ in lines]


def _join(nodes: PGNodes, lines: list[int], policy: AlphaVectorPolicy, path: str) -> PolicyGraph:
    """The policy graph of ``policy`` whose nodes were read from ``path`` (on ``lines``)."""
    k, n = len(nodes.actions), len(policy)
    if k > n:
        raise PGFormatError(
            f"the file has {k} nodes, but the policy has {n} vectors: this node has none",
            path=path,
            line=lines[n],
        )
    if k < n:
        raise PGFormatError(f"the file has {k} nodes, but the policy has {n} vectors", path=path)
    (wrong,) = np.nonzero(nodes.actions != policy.actions)
    if wrong.size:
        row = int(wrong[0])
        raise PGFormatError(
            f"this node does action {int(nodes.actions[row])}, but vector {row} of the "
            f"policy does action {int(policy.actions[row])}",
            path=path,
            line=lines[row],
        )
    return PolicyGraph(policy, nodes.successors)


def parse_pg(text: str, path: str = "<string>") -> PGNodes:
    """The nodes of the ``.pg`` text ``text`` (see :func:`read_pg`)."""
    return _parse_pg(text, path)[0]


@overload
def read_pg(path: str | Path, policy: None = None) -> PGNodes: ...


@overload
def read_pg(path: str | Path, policy: AlphaVectorPolicy) -> PolicyGraph: ...


def read_pg(path: str | Path, policy: AlphaVectorPolicy | None = None) -> PGNodes | PolicyGraph:
    """The policy graph in a ``.pg`` file.

    A ``.pg`` file holds each node's action and successors but no alpha vectors, so on its
    own it is read as :class:`PGNodes` (the actions and the successor table); with the
    ``policy`` of the ``.alpha`` file written alongside it is read as the
    :class:`~twolayer.pomdp.policy.PolicyGraph` of that policy: node ``k`` (the file's
    ``k``-th line) is the policy's vector ``k``, and the file must have one node per vector,
    each with that vector's action.

    The file has one line per node, ``id action succ_0 ... succ_{Z-1}``, separated by white
    space: the node id and action are non-negative integers, each successor the id of a node
    of the file or ``-`` for none. The ids need not start at 0 nor be consecutive (what
    :func:`write_pg` writes, 0-based row numbers, is one case), but they must increase down
    the file, so that file order and id order agree. Blank lines and ``#`` comments are
    ignored.

    Args:
        path: the ``.pg`` file.
        policy: the policy whose graph the file is, if any.

    Returns:
        :class:`PGNodes` without ``policy``, the :class:`PolicyGraph` with it; successors are
        node rows (0-based, in file order), ``-1`` for none.

    Raises:
        PGFormatError: the file is not UTF-8, has no nodes, a line without an id, action and
            successors, an id or action that is not a non-negative integer, a duplicate or
            decreasing id, a line with another number of successors than the first, a
            successor that is neither ``-`` nor the id of a node in the file, or (with
            ``policy``) another number of nodes than the policy has vectors or a node whose
            action is not its vector's; the message names the file and, but for a file with
            fewer nodes than the policy has vectors, the line.
    """
    path = Path(path)
    data = path.read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise PGFormatError("the file is not UTF-8 text", path=str(path), line=line) from None
    nodes, lines = _parse_pg(text, str(path))
    if policy is None:
        return nodes
    return _join(nodes, lines, policy, str(path))
