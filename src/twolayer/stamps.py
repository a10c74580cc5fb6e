"""Content stamps of source files, the keys of the caches of compiled code.

A leaf module (it imports nothing of the package), so that every layer keys its compiled code
the same way: :mod:`twolayer.sim._kernel_cache` keys numba's cache of the simulator's,
controller's and learner's kernels on it, and :mod:`twolayer.pomdp.solvers._compiled` names
the point-based solvers' module compiled ahead of time by it.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

__all__ = ["file_stamp"]


def file_stamp(path: Path) -> str:
    """``"<folder>/<file>:<SHA-256 of the file>"`` (memoised on its modification time and
    size, so a file is read once per process unless it changes)."""
    st = path.stat()
    return _file_hash(path, st.st_mtime, st.st_size)


@functools.lru_cache(maxsize=256)
def _file_hash(path: Path, mtime: float, size: int) -> str:
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    return f"{path.parent.name}/{path.name}:{digest}"
