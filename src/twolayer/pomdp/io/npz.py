"""A compact binary form of a model: the arrays in one ``numpy`` ``.npz`` archive.

Keys: ``format`` (``"twolayer-pomdp-1"``), ``discount`` (), ``R`` (A, S), ``start`` (S,),
``states``/``actions``/``observations`` (unicode arrays), ``sparse`` (); then for a dense
model ``T`` (A, S, S) and ``O`` (A, S, Z), for a sparse one, per matrix kind ``X`` in
``T``/``O``: ``X_shape`` (2,), ``X_indptr`` (A, rows + 1), ``X_indices`` and ``X_data`` (all
actions' entries concatenated, action ``a`` from ``X_indptr[a, 0]`` offset by the earlier
actions' counts ``X_counts`` (A,)). Loading needs no pickle.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from twolayer.errors import InputError, read_npz
from twolayer.pomdp.model import POMDP
from twolayer.pomdp.policy import AlphaVectorPolicy

if TYPE_CHECKING:
    import scipy.sparse as sp

__all__ = ["is_policy_npz", "load_npz", "load_policy_npz", "save_npz", "save_policy_npz"]

_FORMAT = "twolayer-pomdp-1"
_POLICY_FORMAT = "twolayer-policy-1"


def save_npz(model: POMDP, path: str | Path) -> None:
    """Write ``model``'s arrays to ``path`` (compressed ``.npz``), keeping its storage."""
    arrays: dict[str, np.ndarray] = {
        "format": np.array(_FORMAT),
        "discount": np.array(model.discount),
        "R": model.R,
        "start": model.start,
        "states": np.array(model.states, dtype=str),
        "actions": np.array(model.actions, dtype=str),
        "observations": np.array(model.observations, dtype=str),
        "sparse": np.array(model.is_sparse),
    }
    if model.is_sparse:
        import scipy.sparse as sp

        for kind, stack in (("T", model.T), ("O", model.O)):
            mats = [sp.csr_array(m) for m in stack]
            arrays[f"{kind}_shape"] = np.array(mats[0].shape, dtype=np.int64)
            arrays[f"{kind}_indptr"] = np.stack([m.indptr.astype(np.int64) for m in mats])
            arrays[f"{kind}_indices"] = np.concatenate([m.indices.astype(np.int64) for m in mats])
            arrays[f"{kind}_data"] = np.concatenate([m.data for m in mats])
    else:
        arrays["T"] = np.asarray(model.T)
        arrays["O"] = np.asarray(model.O)
    with Path(path).open("wb") as fh:
        np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]


def _unstack(z: dict[str, np.ndarray], kind: str) -> tuple[sp.csr_array, ...]:
    import scipy.sparse as sp

    shape = tuple(int(x) for x in z[f"{kind}_shape"])
    indptr = z[f"{kind}_indptr"]
    indices, data = z[f"{kind}_indices"], z[f"{kind}_data"]
    out = []
    offset = 0
    for ptr in indptr:
        n = int(ptr[-1])
        out.append(
            sp.csr_array(
                (data[offset : offset + n], indices[offset : offset + n], ptr), shape=shape
            )
        )
        offset += n
    return tuple(out)


def _load(path: Path, what: str) -> dict[str, np.ndarray]:
    return read_npz(path, f"an .npz {what}")


def load_npz(path: str | Path) -> POMDP:
    """The model saved by :func:`save_npz` at ``path``."""
    path = Path(path)
    z = _load(path, "model")
    try:
        if str(z["format"]) == _POLICY_FORMAT:
            raise InputError("this .npz holds a policy, not a model", path=str(path))
        if str(z["format"]) != _FORMAT:
            raise InputError(f"unknown .npz model format {str(z['format'])!r}", path=str(path))
        if bool(z["sparse"]):
            T: object = _unstack(z, "T")
            O: object = _unstack(z, "O")
        else:
            T, O = z["T"], z["O"]
        return POMDP(
            T,  # type: ignore[arg-type]
            O,  # type: ignore[arg-type]
            z["R"],
            float(z["discount"]),
            z["start"],
            tuple(str(x) for x in z["states"]),
            tuple(str(x) for x in z["actions"]),
            tuple(str(x) for x in z["observations"]),
        )
    except KeyError as exc:
        raise InputError(f"the .npz model lacks the array {exc}", path=str(path)) from exc
    except InputError as exc:
        if exc.path is None:
            raise InputError(exc.message, path=str(path)) from exc
        raise
    except (ValueError, TypeError, IndexError) as exc:
        raise InputError(f"inconsistent .npz model ({exc})", path=str(path)) from exc


def save_policy_npz(policy: AlphaVectorPolicy, path: str | Path) -> None:
    """Write ``policy``'s vectors and actions to ``path`` (an uncompressed ``.npz``)."""
    with Path(path).open("wb") as fh:
        np.savez(
            fh,
            format=np.array(_POLICY_FORMAT),
            vectors=policy.vectors,
            actions=policy.actions,
        )


def is_policy_npz(path: str | Path) -> bool:
    """Whether ``path`` is a ``.npz`` archive written by :func:`save_policy_npz`."""
    try:
        with np.load(Path(path), allow_pickle=False) as npz:
            return "format" in npz.files and str(npz["format"]) == _POLICY_FORMAT
    except (OSError, ValueError, zipfile.BadZipFile, EOFError):
        return False


def load_policy_npz(path: str | Path) -> AlphaVectorPolicy:
    """The policy saved by :func:`save_policy_npz` at ``path``."""
    path = Path(path)
    z = _load(path, "policy")
    try:
        if str(z["format"]) == _FORMAT:
            raise InputError("this .npz holds a model, not a policy", path=str(path))
        if str(z["format"]) != _POLICY_FORMAT:
            raise InputError(f"unknown .npz policy format {str(z['format'])!r}", path=str(path))
        vectors, actions = z["vectors"], z["actions"]
        if vectors.ndim != 2 or not np.issubdtype(vectors.dtype, np.floating):
            raise InputError(f"vectors of shape {vectors.shape} and type {vectors.dtype}")
        if not np.issubdtype(actions.dtype, np.integer) or np.any(actions < 0):
            raise InputError("actions must be non-negative integers")
        return AlphaVectorPolicy(vectors, actions)
    except KeyError as exc:
        raise InputError(f"the .npz policy lacks the array {exc}", path=str(path)) from exc
    except InputError as exc:
        if exc.path is None:
            raise InputError(exc.message, path=str(path)) from exc
        raise
