"""The solver registry: each name is found in the module that registers it."""

from __future__ import annotations

import importlib

from twolayer.pomdp.solvers import REGISTRY, solver_names
from twolayer.pomdp.solvers.base import _SOLVER_MODULES


def test_every_registered_solver_is_listed_with_the_module_that_registers_it() -> None:
    assert sorted(_SOLVER_MODULES) == solver_names()
    for name, module in _SOLVER_MODULES.items():
        full = f"twolayer.pomdp.solvers.{module}"
        assert REGISTRY[name].__module__ == importlib.import_module(full).__name__
