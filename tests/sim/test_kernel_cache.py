"""The guard against stale compiled kernels: every cached kernel of sim, arch and rl is keyed
on the content of all their kernel source files."""

from __future__ import annotations

import importlib
import shutil
from pathlib import Path

from numba.core.registry import CPUDispatcher

from twolayer.sim import _kernel_cache

ROOT = Path(_kernel_cache.__file__).resolve().parents[1]


def _cached_dispatchers(package: str) -> list[CPUDispatcher]:
    """The cached compiled functions defined in the modules of ``twolayer.<package>``
    (a dotted subpackage name)."""
    found = []
    for path in sorted(ROOT.joinpath(*package.split(".")).glob("*.py")):
        name = f"twolayer.{package}.{path.stem}".removesuffix(".__init__")
        module = importlib.import_module(name)
        found += [
            v
            for v in vars(module).values()
            if isinstance(v, CPUDispatcher)
            and v.__module__ == name
            and type(v._cache).__name__ != "NullCache"
        ]
    return found


def test_every_cached_kernel_of_sim_arch_and_rl_is_keyed_on_every_kernel_source() -> None:
    stamp = _kernel_cache.source_stamp()
    assert any(s.startswith("sim/kernels.py:") for s in stamp)
    assert any(s.startswith("arch/loop.py:") for s in stamp)
    for package in _kernel_cache.GUARDED_PACKAGES:
        dispatchers = _cached_dispatchers(package)
        assert dispatchers, package
        for fn in dispatchers:
            locator = fn._cache._impl.locator
            assert isinstance(locator, _kernel_cache._PackageStamp), fn
            assert locator.get_source_stamp() == stamp


def test_the_pomdp_kernels_keep_numbas_own_stamp() -> None:
    from twolayer.pomdp.solvers import _compiled, sarsop  # noqa: F401

    _compiled.use_jit()  # the point-based kernels become numba's dispatchers on first use
    dispatchers = _cached_dispatchers("pomdp.solvers")
    assert dispatchers
    assert not any(
        isinstance(fn._cache._impl.locator, _kernel_cache._PackageStamp) for fn in dispatchers
    )


def test_changing_any_kernel_source_changes_the_stamp_and_other_files_do_not(tmp_path) -> None:
    for package in _kernel_cache.GUARDED_PACKAGES:
        shutil.copytree(ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__*__"))
    before = _kernel_cache.source_stamp(tmp_path)
    assert len(before) == len(_kernel_cache.source_stamp())
    with open(tmp_path / "arch" / "pipeline.py", "a") as f:  # no compiled code in it
        f.write("\n# a comment\n")
    assert _kernel_cache.source_stamp(tmp_path) == before
    kernels = tmp_path / "sim" / "kernels.py"
    kernels.write_text(kernels.read_text().replace("MOVE_PER_UNIT", "MOVE_PER_UNIT_", 1))
    after = _kernel_cache.source_stamp(tmp_path)
    assert after != before
    assert [a == b for a, b in zip(after, before, strict=True)].count(False) == 1
