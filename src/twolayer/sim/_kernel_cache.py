"""A guard against stale compiled kernels: numba's cache keyed on every kernel source file.

numba's ``cache=True`` keys a cached function on the content of its own source file only.
Compiled code that calls a kernel of another file (the controller loop of
:mod:`twolayer.arch.loop` calls :func:`twolayer.sim.kernels.step`) holds that kernel's machine
code in its own cache entry, so after a change to ``sim/kernels.py`` the loop's entry still
looks fresh and would run the old simulator. Here every cached function of ``twolayer.sim``,
``twolayer.arch`` and ``twolayer.rl`` is keyed instead on the SHA-256 of all the source files
of those packages that hold compiled code (:func:`source_stamp`): a change to any of them
recompiles all of them (1-2 minutes), never runs stale code.

It works through numba's cache locators (``numba.core.caching``: not a public API, tested
with the numba versions pinned in pyproject.toml): :func:`install` puts three locators in
front of numba's own, its ``NUMBA_CACHE_DIR`` one (when that is set), its in-tree one
(``__pycache__`` next to the source) and its user-wide one (when the package's folder is
read-only), each with that stamp. ``twolayer.sim`` installs them on
import, before any of its modules defines a kernel; ``twolayer.arch`` and ``twolayer.rl``
import ``twolayer.sim`` first.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

from numba.core import caching

from twolayer.stamps import file_stamp

__all__ = ["GUARDED_PACKAGES", "install", "kernel_sources", "source_stamp"]

GUARDED_PACKAGES = ("sim", "arch", "rl")
"""The subpackages of ``twolayer`` whose compiled functions share one stamp."""

_ROOT = Path(__file__).resolve().parents[1]
"""The ``twolayer`` package folder."""


@functools.lru_cache(maxsize=8)
def kernel_sources(root: Path = _ROOT) -> tuple[Path, ...]:
    """The source files of the guarded packages under ``root`` that define compiled code
    (their text holds ``@njit``), sorted (listed once per process)."""
    found = []
    for name in GUARDED_PACKAGES:
        for path in sorted((root / name).glob("*.py")):
            if "@njit" in path.read_text(encoding="utf-8"):
                found.append(path)
    return tuple(found)


def source_stamp(root: Path = _ROOT) -> tuple[str, ...]:
    """The cache stamp of every guarded function under ``root``: the SHA-256 of each kernel
    source file (:func:`kernel_sources`), by name (:func:`twolayer.stamps.file_stamp`)."""
    return tuple(file_stamp(p) for p in kernel_sources(root))


def _guarded(py_file: str) -> bool:
    try:
        rel = Path(py_file).resolve().relative_to(_ROOT)
    except ValueError:
        return False
    return len(rel.parts) == 2 and rel.parts[0] in GUARDED_PACKAGES


class _PackageStamp:
    """Mixin: the source stamp of :func:`source_stamp`, for guarded files only."""

    def get_source_stamp(self) -> Any:
        return source_stamp()

    @classmethod
    def from_function(cls, py_func: Any, py_file: str) -> Any:
        if not _guarded(py_file):
            return None
        return super().from_function(py_func, py_file)  # type: ignore[misc]


class GuardedUserProvidedLocator(_PackageStamp, caching.UserProvidedCacheLocator):
    """numba's locator of ``NUMBA_CACHE_DIR`` (when set) with the package-wide stamp."""


class GuardedInTreeLocator(_PackageStamp, caching.InTreeCacheLocator):
    """numba's in-tree locator with the package-wide stamp."""


class GuardedUserWideLocator(_PackageStamp, caching.UserWideCacheLocator):
    """numba's user-wide locator with the package-wide stamp."""


def install() -> None:
    """Puts the guarded locators first among numba's (idempotent). Functions decorated
    before this call keep numba's own locator."""
    classes = caching.CacheImpl._locator_classes
    for cls in (GuardedUserWideLocator, GuardedInTreeLocator, GuardedUserProvidedLocator):
        if cls not in classes:
            classes.insert(0, cls)


install()
