"""The point-based solvers' kernels: numba's JIT, or one module compiled ahead of time.

The kernels of :mod:`._pointbased`, :mod:`._lookahead` and :mod:`._trials` are plain
functions marked with :func:`kernel`; which code runs them is decided once per process, at
the first call of any of them:

* **ahead of time**, when the extension module that ``twolayer pomdp compile`` (:func:`build`)
  made from the current sources is at :func:`module_path`: the kernels that a SARSOP solve
  calls from Python (:data:`EXPORTS`) are that module's functions, and neither numba nor scipy
  is imported. The module is named by the SHA-256 of the kernels' source files
  (:data:`SOURCES`, :func:`stamp`), so a change to any of them leaves it unused (stale)
  until it is built again;
* **just in time** otherwise (and for every kernel the module does not export): numba is
  imported, each kernel becomes ``numba.njit(cache=True)`` of its function, and the names
  of the kernels and of the numba-only objects (:func:`numba_only`) in the modules' globals
  are replaced by the compiled ones, so that kernels calling kernels compile as one.

The module's functions are numba's own compilation (``numba.pycc``) of the same functions,
for the argument types that the JIT compiles on a solve (C-contiguous int64 and float64
arrays), so both give the same numbers to the last bit (tests hold them equal on the
benchmark files). Where the module lives: ``$TWOLAYER_CACHE_DIR``, else
``$XDG_CACHE_HOME/twolayer``, else ``~/.cache/twolayer``.
"""

from __future__ import annotations

import importlib
import importlib.machinery
import importlib.util
import os
import sys
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any, TypeVar

from twolayer.stamps import cache_dir as _cache_dir
from twolayer.stamps import extension_path, files_stamp, load_extension

__all__ = [
    "EXPORTS",
    "SOURCES",
    "Kernel",
    "build",
    "cache_dir",
    "kernel",
    "mode",
    "module_path",
    "numba_only",
    "stamp",
    "use_jit",
]

F = TypeVar("F", bound=Callable[..., Any])

_HERE = Path(__file__).resolve().parent

SOURCES = ("_compiled.py", "_pointbased.py", "_lookahead.py", "_trials.py", "_search.py")
"""The files whose content names the module compiled ahead of time: the kernels, what they
call, and this file (which lists the exports and their types)."""

_MODULES = (
    "twolayer.pomdp.solvers._pointbased",
    "twolayer.pomdp.solvers._lookahead",
    "twolayer.pomdp.solvers._trials",
)
"""The modules whose kernels the module compiled ahead of time holds."""

_SEARCH_ARRAYS = (
    "i1 i1 f1 f3 i1 i1 f1 f2 i2 f2 f2 i1 f1 i1 i1 f1 f1 f1 i1 i1 i1 f1 i1 i1 i1 i1 i1 i1 f1 i1 f1 "
    "i1 i2 i1 f1 i1 i1"
)
"""The types of the 37 arrays of ``_trials``'s search record (see :mod:`._search`)."""

_MODEL = "i1 i1 f1 f3 i1 i1 f1 f2"
"""The types of the arrays of :class:`~._pointbased.KernelModel`."""

EXPORTS: dict[str, str] = {
    # _pointbased
    "_blind_kernel": "m f2 f f i -> f2 i b",
    "_fib_sweeps": "m f2 f f i b -> f2 i f b",
    "_undominated_points": "i1 i1 f1 f1 f1 i i -> b1",
    "_respace_rows": "f1 i i i i -> none",
    # _lookahead
    "_corner_round": "i1 i1 i1 f1 i1 i1 f1 f2 f2 f2 f1 i1 i1 f1 f1 i i1 i1 f1 i1 f1 i f -> i",
    "_points_by_state": "i1 i1 f1 i i -> i1 i1 f1",
    # _trials
    "_action_segments": "i1 i1 i i -> i2",
    "_belief_key": "i1 f1 -> i",
    "_node_slot": "i1 i1 i1 i1 f1 i1 f1 i -> i",
    "_rehash_nodes": "i1 i i1 -> none",
    "_rehash_edges": "i1 i1 i1 i1 -> none",
    "_maximal_vectors": "i1 i1 f1 i i1 i1 f1 i i f2 i -> b1",
    "_trial_entry": f"{_SEARCH_ARRAYS} i1 f i f f i -> i f f",
    "_sweep_entry": f"{_SEARCH_ARRAYS} f f i g f i -> i",
}
"""The kernels that a SARSOP solve calls from Python, with their argument and result types:
``i``/``f``/``b`` int64, float64, bool; ``i1``, ``f2``, … C-contiguous arrays of that type
and number of dimensions; ``m`` a :class:`~._pointbased.KernelModel`; ``g`` a
``numpy.random.Generator``; several results are a tuple."""

_KERNELS: dict[str, Kernel] = {}
_PLACEHOLDERS: list[_NumbaOnly] = []


class _State:
    mode: str | None = None
    """None (not chosen yet), ``"aot"`` or ``"jit"``."""
    aot: ModuleType | None = None
    jit: bool = False
    """Whether numba's dispatchers have been made and put in the modules' globals."""


_state = _State()


class Kernel:
    """A kernel whose compiled code is chosen at its first call (see the module's doc)."""

    __slots__ = ("_dispatcher", "_target", "name", "py_func")

    def __init__(self, fn: Callable[..., Any]) -> None:
        self.py_func = fn
        self.name: str = fn.__name__
        self._target: Callable[..., Any] | None = None
        self._dispatcher: Any = None

    def __repr__(self) -> str:
        return f"<kernel {self.py_func.__module__}.{self.name}>"

    def __call__(self, *args: Any) -> Any:
        target = self._target
        if target is None:
            target = self._resolve()
        return target(*args)

    def _resolve(self) -> Callable[..., Any]:
        if _state.mode is None:
            _choose()
        target = getattr(_state.aot, self.name, None) if self.name in EXPORTS else None
        if target is None:
            target = self.dispatcher
        self._target = target
        return target

    @property
    def dispatcher(self) -> Any:
        """numba's dispatcher of this kernel (made, with all the others, on first use)."""
        if self._dispatcher is None:
            use_jit()
        return self._dispatcher


class _NumbaOnly:
    """A global of a kernel module that exists only with numba (see :func:`numba_only`)."""

    def __init__(self, module: str, name: str) -> None:
        self.module = module
        self.name = name

    def load(self) -> Any:
        return getattr(importlib.import_module(self.module), self.name)


def kernel(fn: F) -> F:
    """Mark ``fn`` as a kernel (numba-compilable): the returned object calls the module
    compiled ahead of time or numba's dispatcher of ``fn`` (see the module's doc)."""
    if fn.__name__ in _KERNELS:
        raise RuntimeError(f"two kernels named {fn.__name__}")
    k = Kernel(fn)
    _KERNELS[fn.__name__] = k
    if _state.jit:
        import numba

        k._dispatcher = numba.njit(cache=True)(fn)
        return k._dispatcher
    return k  # type: ignore[return-value]


def numba_only(module: str, name: str) -> Any:
    """A placeholder for ``module.name``, an object that only exists with numba (a numba
    structure's constructor): the kernels refer to it, and it is loaded, and put in their
    globals, when the JIT is set up."""
    holder = _NumbaOnly(module, name)
    if _state.jit:
        return holder.load()
    _PLACEHOLDERS.append(holder)
    return holder


def use_jit() -> None:
    """Make numba's dispatcher of every kernel and put the dispatchers (and the numba-only
    objects) in place of the kernels in the modules' globals. A kernel already bound to
    the module compiled ahead of time keeps it."""
    if _state.jit:
        return
    import numba

    for k in _KERNELS.values():
        k._dispatcher = numba.njit(cache=True)(k.py_func)
    loaded = {id(h): h.load() for h in _PLACEHOLDERS}
    _state.jit = True
    if _state.mode is None:
        _state.mode = "jit"
    for name in {k.py_func.__module__ for k in _KERNELS.values()}:
        space = vars(sys.modules[name])
        for key, value in list(space.items()):
            if isinstance(value, Kernel):
                space[key] = value._dispatcher
            elif isinstance(value, _NumbaOnly):
                space[key] = loaded[id(value)]


def mode() -> str | None:
    """``"aot"``, ``"jit"``, or None before the first call of a kernel."""
    return _state.mode


def cache_dir() -> Path:
    """Where the module compiled ahead of time is looked for and built
    (:func:`twolayer.stamps.cache_dir`)."""
    return _cache_dir()


def stamp(root: Path = _HERE) -> str:
    """SHA-256 over the stamps of the :data:`SOURCES` files under ``root``."""
    return files_stamp(root / name for name in SOURCES)


def _module_name(root: Path = _HERE) -> str:
    return f"sarsop_{stamp(root)[:24]}"


def module_path(directory: Path | None = None) -> Path:
    """The file of the module compiled ahead of time for the current sources."""
    return extension_path(_module_name(), directory)


def _load(path: Path) -> ModuleType | None:
    """The module at ``path``, or None (missing, or not loadable: then with a warning)."""
    if not path.is_file():
        return None
    try:
        module = load_extension(path)
    except Exception as exc:
        warnings.warn(
            f"{path}: cannot load the kernels compiled ahead of time ({exc}); using numba's "
            "JIT (run `twolayer pomdp compile --force` to build them again)",
            RuntimeWarning,
            stacklevel=4,
        )
        return None
    missing = [name for name in EXPORTS if not hasattr(module, name)]
    if missing:
        warnings.warn(
            f"{path}: lacks {', '.join(missing)}; using numba's JIT",
            RuntimeWarning,
            stacklevel=4,
        )
        return None
    return module


def _choose() -> None:
    """Pick the mode of this process: the module compiled ahead of time if it is there."""
    module = _load(module_path())
    if module is None:
        use_jit()
        return
    _preload_blas()
    _state.aot = module
    _state.mode = "aot"


_BLAS = "scipy.linalg.cython_blas"


def _preload_blas() -> None:
    """Load scipy's BLAS module (:data:`_BLAS`) from its file, without running
    ``scipy.linalg``'s ``__init__``.

    The look-ahead's product of dense children (``np.dot``) calls ``dgemm``, which numba's
    compiled code takes from ``scipy.linalg.cython_blas`` (the JIT's as well, so the two
    compute the same product); the first such call imports that module, and with it all of
    ``scipy.linalg``: 0.3 s of CPU, more than the rest of a small solve's process. Loaded
    alone and put in ``sys.modules`` under its name, the import finds it there (0.02-0.04
    s); a later ``import scipy.linalg`` takes the same module. Without scipy (or with
    another layout of it) nothing is done, and the import happens as it would.
    """
    if _BLAS in sys.modules or "scipy.linalg" in sys.modules:
        return
    spec = importlib.util.find_spec("scipy")
    if spec is None or not spec.submodule_search_locations:
        return
    for folder in spec.submodule_search_locations:
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            path = Path(folder) / "linalg" / f"cython_blas{suffix}"
            if not path.is_file():
                continue
            found = importlib.util.spec_from_file_location(_BLAS, path)
            if found is None or found.loader is None:
                return
            module = importlib.util.module_from_spec(found)
            sys.modules[_BLAS] = module
            try:
                found.loader.exec_module(module)
            except Exception:
                del sys.modules[_BLAS]
            return


def _types(spec: str) -> list[Any]:
    """numba's types of a space-separated :data:`EXPORTS` type list."""
    from numba.core import types

    from twolayer.pomdp.solvers._pointbased import KernelModel

    scalars = {"i": types.int64, "f": types.float64, "b": types.boolean, "none": types.none}
    dtypes = {"i": types.int64, "f": types.float64, "b": types.boolean}

    def one(code: str) -> Any:
        if code in scalars:
            return scalars[code]
        if code == "g":
            return types.NumPyRandomGeneratorType("NumPyRandomGeneratorType")
        if code == "m":
            return types.NamedTuple(_types(_MODEL), KernelModel)
        return types.Array(dtypes[code[0]], int(code[1:]), "C")

    return [one(code) for code in spec.split()]


def _signature(spec: str) -> Any:
    from numba.core import types

    args, result = (part.strip() for part in spec.split("->"))
    outs = _types(result)
    ret = outs[0] if len(outs) == 1 else types.Tuple(tuple(outs))
    return ret(*_types(args))


def build(directory: Path | None = None) -> Path:
    """Compile the :data:`EXPORTS` ahead of time (``numba.pycc``, which needs a C compiler)
    into :func:`module_path` of ``directory`` (default :func:`cache_dir`); returns the path.

    The module is built in a temporary folder and moved into place, so a process that loads
    it never sees half a file. About 40 s of CPU.
    """
    for name in _MODULES:
        importlib.import_module(name)
    use_jit()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from numba.pycc import CC
    target = module_path(directory)
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent, prefix=".build-") as tmp:
        cc = CC(_module_name())
        cc.output_dir = tmp
        for name, spec in EXPORTS.items():
            cc.export(name, _signature(spec))(_KERNELS[name].py_func)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cc.compile()
        os.replace(Path(tmp) / Path(cc.output_file).name, target)
    return target
