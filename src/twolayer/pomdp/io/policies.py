"""Policy files by suffix: ``.alpha`` (pomdp-solve), ``.policy`` (APPL/pomdpsol) and ``.npz``.

:func:`read_policy` and :func:`write_policy` pick the format from the file name's suffix (any
case); a file whose suffix names none of them is read by its content (an XML declaration, a
zip archive, else ``.alpha`` text). Both refuse a ``.pg`` file, on one line: it holds a
policy graph's actions and successors but no alpha vectors, so it is no policy on its own
(:func:`~twolayer.pomdp.io.alpha.read_pg` reads it, with the policy it goes with).
:func:`default_policy_suffix` is the format ``twolayer pomdp solve`` writes when the user
names none: ``.alpha`` up to :data:`COMPACT_ABOVE` states, the binary ``.npz`` above (the
text formats spend about 19 characters on each float64 and are written at a few million
values per second; the ``.npz`` spends 8 bytes and is written at the disk's speed).
"""

from __future__ import annotations

from pathlib import Path

from twolayer.errors import InputError
from twolayer.pomdp.io.alpha import read_alpha, write_alpha
from twolayer.pomdp.io.appl import read_appl_policy, write_appl_policy
from twolayer.pomdp.io.npz import load_policy_npz, save_policy_npz
from twolayer.pomdp.policy import AlphaVectorPolicy

__all__ = [
    "COMPACT_ABOVE",
    "GRAPH_SUFFIX",
    "POLICY_SUFFIXES",
    "default_policy_suffix",
    "policy_suffix",
    "read_policy",
    "write_policy",
]

POLICY_SUFFIXES = (".alpha", ".policy", ".npz")
"""The policy formats, by file-name suffix."""

GRAPH_SUFFIX = ".pg"
"""pomdp-solve's policy-graph file: no policy on its own (it has no vectors)."""

COMPACT_ABOVE = 2_000
"""Models with more states than this get their policy written as ``.npz`` by default (the
same size at which a model is stored sparse)."""


def policy_suffix(path: str | Path) -> str | None:
    """The policy format named by ``path``'s suffix (one of :data:`POLICY_SUFFIXES`), if any."""
    lower = str(path).lower()
    return next((s for s in POLICY_SUFFIXES if lower.endswith(s)), None)


def default_policy_suffix(n_states: int) -> str:
    """The format ``pomdp solve`` writes for a model of ``n_states`` states."""
    return ".npz" if n_states > COMPACT_ABOVE else ".alpha"


def _sniff(path: Path) -> str:
    with path.open("rb") as fh:
        head = fh.read(64).lstrip()
    if head.startswith(b"PK\x03\x04"):
        return ".npz"
    if head.startswith(b"<"):
        return ".policy"
    return ".alpha"


def _refuse_graph(path: str | Path, why: str) -> None:
    """An InputError saying ``why`` if ``path`` names a ``.pg`` file."""
    if str(path).lower().endswith(GRAPH_SUFFIX):
        raise InputError(why, path=str(path))


def read_policy(path: str | Path) -> AlphaVectorPolicy:
    """The policy in ``path``, in the format its suffix names (else its content shows); a
    ``.pg`` file is an InputError (see :func:`~twolayer.pomdp.io.alpha.read_pg`)."""
    _refuse_graph(
        path,
        "a .pg file holds a policy graph's actions and successors but no alpha vectors, so it "
        "is not a policy on its own; give the .alpha, .policy or .npz policy written with it",
    )
    path = Path(path)
    kind = policy_suffix(path) or _sniff(path)
    if kind == ".npz":
        return load_policy_npz(path)
    if kind == ".policy":
        return read_appl_policy(path)
    return read_alpha(path)


def write_policy(policy: AlphaVectorPolicy, path: str | Path, *, model: str = "") -> None:
    """Write ``policy`` to ``path`` in the format its suffix names; ``model`` is the model's
    file name, recorded by the ``.policy`` format. A ``.pg`` is an InputError (a policy has
    no successors; :func:`~twolayer.pomdp.io.alpha.write_pg` writes a solver's graph)."""
    _refuse_graph(
        path,
        "a .pg file holds a policy graph, and a policy alone has no successors; write the "
        f"policy as {', '.join(POLICY_SUFFIXES)} (a solver's graph goes to .pg with write_pg)",
    )
    kind = policy_suffix(path)
    if kind == ".npz":
        save_policy_npz(policy, path)
    elif kind == ".policy":
        write_appl_policy(policy, path, model)
    elif kind == ".alpha":
        write_alpha(policy, path)
    else:
        raise InputError(
            f"{path}: unknown policy format; use {', '.join(POLICY_SUFFIXES)} (any case)"
        )
