"""The pipeline's kernels: numba's JIT, or one module compiled ahead of time.

The kernels that the pipeline calls from Python (:data:`EXPORTS`: the collection and
controller loops, the particle filter's start, the observation table, and the small ones
their Python callers use) are called through an :class:`Entry` each. An entry calls the
extension module that ``twolayer compile`` (:func:`twolayer.arch.warmup.build`) made, when
that module was built from the current sources and the arguments have the types it was
compiled for; otherwise it calls numba's dispatcher, as before (which compiles, or loads
from numba's cache). The choice of module is made once per process, at the first call of
any entry:

* the module's file is named by the SHA-256 of the same source files that key numba's
  cache of these kernels (:func:`twolayer.sim._kernel_cache.kernel_sources`, and this file),
  so a change to any of them leaves it unused (stale) until it is built again;
* it sits in the folder of the point-based solvers' module (:func:`twolayer.stamps.cache_dir`);
* next to it, a JSON file holds numba's fingerprint of each kernel's arguments (array
  dtypes, dimensions, layouts, writability; scalars' types; records' fields), taken at the
  build. A call whose arguments have another fingerprint goes to the JIT: the module's
  functions check only the item size of an array, so a wrong layout would otherwise be
  read as the compiled one.

The module's functions are ``numba.pycc``'s compilation of the same Python functions with
the types that the JIT compiles in a ``twolayer run``, so both give the same results (the
tests hold episodes and collection runs equal). A process with the module still imports
numba (the kernels' modules define their dispatchers at import), but compiles nothing and
loads nothing from numba's cache for these kernels.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

from numba._dispatcher import compute_fingerprint

from twolayer.sim._kernel_cache import kernel_sources
from twolayer.stamps import extension_path, files_stamp, load_extension

__all__ = [
    "EXPORTS",
    "Entry",
    "dispatcher",
    "entry",
    "fingerprints",
    "fingerprints_path",
    "mode",
    "module_name",
    "module_path",
    "ready",
    "stamp",
    "use_jit",
]

EXPORTS = (
    "_disc_is_free",
    "sense",
    "ring_clear",
    "wrap_angle",
    "field_at",
    "_bin_grid",
    "discretise_nb",
    "choose_nb",
    "encode_nb",
    "_fill_table",
    "_init_nb",
    "pf_step_nb",
    "_choose_nb",
    "_tick_loop",
    "_behaviour_loop",
)
"""The kernels that the pipeline calls from Python, by name (each is unique among the
package's kernels); :func:`twolayer.arch.warmup.compile_kernels` calls each of them."""

_THIS = Path(__file__).resolve()


class _State:
    def __init__(self) -> None:
        self.mode: str | None = None
        """None (not chosen yet), ``"aot"`` or ``"jit"``."""
        self.module: ModuleType | None = None
        self.expected: dict[str, tuple[bytes, ...]] = {}
        """The argument fingerprints of each exported kernel (from the module's JSON file)."""
        self.capture: dict[str, tuple[tuple[Any, ...], tuple[bytes, ...]]] | None = None
        """When not None (a build), the first arguments' numba types and fingerprints of
        every entry called."""


_state = _State()
_ENTRIES: dict[str, Entry] = {}


def _fingerprint(args: tuple[Any, ...]) -> tuple[bytes, ...] | None:
    try:
        return tuple(map(compute_fingerprint, args))
    except (TypeError, ValueError, NotImplementedError):
        return None


class Entry:
    """Calls the module compiled ahead of time or ``dispatcher`` (see the module's doc)."""

    __slots__ = ("_aot", "_expected", "_ready", "dispatcher", "name")

    def __init__(self, dispatcher: Any) -> None:
        self.dispatcher = dispatcher
        self.name: str = dispatcher.__name__
        self._aot: Callable[..., Any] | None = None
        self._expected: tuple[bytes, ...] = ()
        self._ready = False

    def __repr__(self) -> str:
        return f"<entry {self.name}>"

    def __call__(self, *args: Any) -> Any:
        if not self._ready:
            self._resolve()
        aot = self._aot
        if aot is not None and _fingerprint(args) == self._expected:
            return aot(*args)
        if _state.capture is not None and self.name not in _state.capture:
            from numba import typeof
            from numba.core.typing.typeof import Purpose

            found = _fingerprint(args)
            if found is not None:
                types = tuple(typeof(a, Purpose.argument) for a in args)
                _state.capture[self.name] = (types, found)
        return self.dispatcher(*args)

    def _resolve(self) -> None:
        if _state.mode is None:
            _choose()
        module = _state.module
        expected = _state.expected.get(self.name)
        if module is not None and expected is not None:
            self._aot = getattr(module, self.name, None)
            self._expected = expected
        self._ready = True


def entry(dispatcher: Any) -> Any:
    """The :class:`Entry` of the numba dispatcher ``dispatcher`` (one of :data:`EXPORTS`):
    what its Python callers call instead of it."""
    name = dispatcher.__name__
    if name not in EXPORTS:
        raise ValueError(f"{name} is not an exported kernel")
    if name in _ENTRIES:
        raise RuntimeError(f"two entries of {name}")
    made = Entry(dispatcher)
    _ENTRIES[name] = made
    return made


def mode() -> str | None:
    """``"aot"``, ``"jit"``, or None before the first call of an entry."""
    return _state.mode


def ready() -> bool:
    """Whether this process uses the module compiled ahead of time (choosing, when not done
    yet: the module is then loaded, if it is there)."""
    if _state.mode is None:
        _choose()
    return _state.mode == "aot"


def dispatcher(name: str) -> Any:
    """numba's dispatcher of the exported kernel ``name``."""
    return _ENTRIES[name].dispatcher


def use_jit() -> None:
    """Make every entry call numba's dispatchers from now on (the build does)."""
    _state.mode = "jit"
    _state.module = None
    _state.expected = {}
    for e in _ENTRIES.values():
        e._aot = None
        e._ready = False


def stamp() -> str:
    """SHA-256 over the stamps of the kernels' source files and of this file."""
    return files_stamp((*kernel_sources(), _THIS))


def module_name() -> str:
    """The module's name for the current sources."""
    return f"pipeline_{stamp()[:24]}"


def module_path(directory: Path | None = None) -> Path:
    """The module's file for the current sources (in :func:`twolayer.stamps.cache_dir`)."""
    return extension_path(module_name(), directory)


def fingerprints_path(module: Path) -> Path:
    """The JSON file of the argument fingerprints next to ``module``."""
    return module.with_name(module.name.split(".")[0] + ".json")


def fingerprints(found: dict[str, tuple[bytes, ...]]) -> str:
    """The JSON text of the argument fingerprints ``found`` (hex, per argument)."""
    return json.dumps({k: [f.hex() for f in v] for k, v in sorted(found.items())}, indent=1)


def _warn(message: str) -> None:
    warnings.warn(f"{message}; using numba's JIT", RuntimeWarning, stacklevel=5)


def _load(path: Path) -> tuple[ModuleType, dict[str, tuple[bytes, ...]]] | None:
    """The module at ``path`` and its fingerprints, or None (missing; or not loadable, or
    incomplete: then with a warning)."""
    if not path.is_file():
        return None
    try:
        text = fingerprints_path(path).read_text(encoding="utf-8")
        expected = {k: tuple(bytes.fromhex(f) for f in v) for k, v in json.loads(text).items()}
        module = load_extension(path)
    except Exception as exc:
        _warn(
            f"{path}: cannot load the pipeline's kernels compiled ahead of time ({exc}; run "
            "`twolayer compile --force` to build them again)"
        )
        return None
    missing = [n for n in EXPORTS if not hasattr(module, n) or n not in expected]
    if missing:
        _warn(f"{path}: lacks {', '.join(missing)}")
        return None
    return module, expected


def _choose() -> None:
    """Pick the mode of this process: the module compiled ahead of time if it is there."""
    if _state.capture is not None:
        _state.mode = "jit"
        return
    found = _load(module_path())
    if found is None:
        _state.mode = "jit"
        return
    _state.module, _state.expected = found
    _state.mode = "aot"
