"""Suite-wide set-up: the kernels the suite tests are numba's JIT ones.

A module of SARSOP's kernels or of the pipeline's compiled ahead of time (``twolayer pomdp
compile``, ``twolayer compile``) in the user's cache would otherwise be loaded by every solve
and run of the suite; the tests of those modules build their own, in folders of their own
(``tests/pomdp/test_compiled.py``, ``tests/sim/test_compiled.py``).
"""

from __future__ import annotations

import os
import tempfile

_EMPTY = tempfile.mkdtemp(prefix="twolayer-no-aot-")
os.environ["TWOLAYER_CACHE_DIR"] = _EMPTY
