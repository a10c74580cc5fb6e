"""Content stamps of source files, the keys of the caches of compiled code.

A leaf module (it imports nothing of the package), so that every layer keys its compiled code
the same way: :mod:`twolayer.sim._kernel_cache` keys numba's cache of the simulator's,
controller's and learner's kernels on it, and :mod:`twolayer.pomdp.solvers._compiled` and
:mod:`twolayer.sim._compiled` name the modules compiled ahead of time (the point-based
solvers', the pipeline's) by it, in one folder (:func:`cache_dir`).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.machinery
import importlib.util
import os
from collections.abc import Iterable
from pathlib import Path
from types import ModuleType

__all__ = ["cache_dir", "extension_path", "file_stamp", "files_stamp", "load_extension"]


def file_stamp(path: Path) -> str:
    """``"<folder>/<file>:<SHA-256 of the file>"`` (memoised on its modification time and
    size, so a file is read once per process unless it changes)."""
    st = path.stat()
    return _file_hash(path, st.st_mtime, st.st_size)


@functools.lru_cache(maxsize=256)
def _file_hash(path: Path, mtime: float, size: int) -> str:
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    return f"{path.parent.name}/{path.name}:{digest}"


def files_stamp(paths: Iterable[Path]) -> str:
    """SHA-256 over the :func:`file_stamp` of each file of ``paths``, in order."""
    h = hashlib.sha256()
    for path in paths:
        h.update(file_stamp(path).encode())
        h.update(b"\n")
    return h.hexdigest()


def extension_path(name: str, directory: Path | None = None) -> Path:
    """The file of the extension module ``name`` in ``directory`` (default :func:`cache_dir`),
    with this Python's suffix for extension modules."""
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    return (cache_dir() if directory is None else directory) / f"{name}{suffix}"


def cache_dir() -> Path:
    """Where the modules compiled ahead of time are looked for and built:
    ``$TWOLAYER_CACHE_DIR``, else ``$XDG_CACHE_HOME/twolayer``, else ``~/.cache/twolayer``."""
    given = os.environ.get("TWOLAYER_CACHE_DIR")
    if given:
        return Path(given)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "twolayer"


def load_extension(path: Path) -> ModuleType:
    """The extension module in the file ``path`` (a module compiled ahead of time), loaded
    under its file name's first part. Raises ImportError (or the module's own error) when
    the file is not a loadable module."""
    spec = importlib.util.spec_from_file_location(path.name.split(".")[0], path)
    if spec is None or spec.loader is None:
        raise ImportError("not an extension module")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
