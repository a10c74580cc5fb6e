"""Suite-wide set-up: the kernels the suite tests are numba's JIT ones.

A module of SARSOP's kernels or of the pipeline's compiled ahead of time (``twolayer pomdp
compile``, ``twolayer compile``) in the user's cache would otherwise be loaded by every solve
and run of the suite; the tests of those modules build their own, in folders of their own
(``tests/pomdp/test_compiled.py``, ``tests/sim/test_compiled.py``). Building those modules
needs a C compiler (numba's ``pycc``): on a machine without one, the ``c_compiler`` fixture
skips the tests that build, with the reason.
"""

from __future__ import annotations

import os
import tempfile

import pytest

from twolayer.cli._compile import c_compiler as find_c_compiler

_EMPTY = tempfile.mkdtemp(prefix="twolayer-no-aot-")
os.environ["TWOLAYER_CACHE_DIR"] = _EMPTY


@pytest.fixture(scope="session")
def c_compiler() -> str:
    """The path of the C compiler; skips the test when there is none."""
    found = find_c_compiler()
    if found is None:
        pytest.skip("building a module ahead of time needs a C compiler (CC), none on PATH")
    return found


@pytest.fixture(scope="session")
def has_c_compiler() -> bool:
    """Whether a C compiler is on PATH (for tests that build only part of their work)."""
    return find_c_compiler() is not None
