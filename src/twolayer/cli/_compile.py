"""The shared flow of the commands that compile kernels ahead of time (``twolayer compile``,
``twolayer pomdp compile``)."""

from __future__ import annotations

import shutil
import sysconfig
import time
from collections.abc import Callable
from pathlib import Path

from twolayer.errors import InputError

__all__ = ["c_compiler", "compile_ahead"]


def c_compiler() -> str | None:
    """The path of the C compiler that Python's extension builds use (its ``CC``), or None
    when it is not on PATH."""
    cc = str(sysconfig.get_config_var("CC") or "cc").split() or ["cc"]
    return shutil.which(cc[0])


def compile_ahead(
    path: Path, up_to_date: bool, what: str, build: Callable[[], Path], users: str
) -> int:
    """Build the module at ``path`` with ``build`` unless ``up_to_date``; prints what it
    does (``what``: the kernels and the cost) and the module written. A failed build is an
    :class:`InputError` saying that ``users`` keep numba's JIT kernels."""
    if up_to_date:
        print(f"up to date: {path}")
        return 0
    if c_compiler() is None:
        raise InputError(
            "compiling ahead of time needs a C compiler (Python's CC), and none is on PATH; "
            f"{users} keep using numba's JIT kernels"
        )
    print(f"compiling {what} into {path.parent}", flush=True)
    start = time.process_time()
    try:
        built = build()
    except Exception as exc:  # numba.pycc's and the C compiler's errors have no common base
        text = " ".join(str(exc).split())  # one line, whatever the compiler printed
        raise InputError(
            f"compiling ahead of time failed ({type(exc).__name__}: {text}); {users} keep "
            "using numba's JIT kernels"
        ) from exc
    print(f"wrote         {built} ({time.process_time() - start:.1f} s of CPU)")
    return 0
