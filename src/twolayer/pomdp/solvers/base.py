"""The solver protocol, the result record and the registry.

A solver is a configured object with one verb (``solver.solve(model) -> Solution``); its
constructor only stores options. Concrete solvers are frozen dataclasses registered under a
short name with :func:`register`; :func:`make_solver` builds one from the CLI's options and
refuses an option that the solver does not take.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar

from twolayer.errors import InputError
from twolayer.pomdp.model import POMDP
from twolayer.pomdp.policy import AlphaVectorPolicy, PolicyGraph

__all__ = [
    "REGISTRY",
    "Solution",
    "SolveStats",
    "Solver",
    "make_solver",
    "register",
    "solver_names",
]


@dataclass(frozen=True)
class SolveStats:
    """What a solve cost and how far it got."""

    iterations: int
    """Epochs (exact), backup rounds (point-based) or value-iteration sweeps."""
    vectors: int
    """Alpha vectors in the returned policy."""
    seconds: float
    """Wall-clock seconds of the solve."""
    lps: int = 0
    """Linear programs solved."""
    converged: bool = False
    """Whether the stopping rule was met (rather than a horizon, time or iteration limit)."""
    residual: float | None = None
    """Bellman residual max_b |V_n(b) - V_{n-1}(b)| at the last epoch, where known."""
    epsilon: float = 0.0
    """The pruning tolerance used (0 = exact pruning)."""
    error_bound: float | None = None
    """A bound on max_b |V*(b) - V(b)| implied by the residual and epsilon, where known."""
    epoch_vectors: tuple[int, ...] = ()
    """Vectors after each epoch (exact solvers)."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Solver-specific figures (e.g. belief points, tree nodes)."""


@dataclass(frozen=True)
class Solution:
    """A solver's output: the policy, optional policy graph, start-belief bounds and stats."""

    policy: AlphaVectorPolicy
    stats: SolveStats
    lower: float | None = None
    """Lower bound on V*(b0) (the policy's own value at b0 for a lower-bound solver)."""
    upper: float | None = None
    """Upper bound on V*(b0), where the solver keeps one."""
    graph: PolicyGraph | None = None

    def value(self, belief: Any) -> float:
        return self.policy.value(belief)


class Solver(Protocol):
    """A configured POMDP solver."""

    def solve(self, model: POMDP) -> Solution: ...


REGISTRY: dict[str, type] = {}
"""Solver classes by name, filled by :func:`register`."""

_S = TypeVar("_S", bound=type)


def register(name: str) -> Callable[[_S], _S]:
    """Class decorator: make a solver available under ``name``."""

    def deco(cls: _S) -> _S:
        if name in REGISTRY:
            raise RuntimeError(f"solver {name!r} registered twice")
        REGISTRY[name] = cls
        cls.name = name  # type: ignore[attr-defined]
        return cls

    return deco


_SOLVER_MODULES = {
    "enum": "enumeration",
    "fib": "baselines",
    "incprune": "incprune",
    "pbvi": "pbvi",
    "perseus": "perseus",
    "qmdp": "baselines",
    "sarsop": "sarsop",
    "witness": "witness",
}
"""The module under :mod:`twolayer.pomdp.solvers` that registers each solver name (a test
holds it equal to the registry)."""


def _load_solvers(names: tuple[str, ...] | None = None) -> None:
    """Import the modules that register ``names`` (``None``: every solver)."""
    wanted = _SOLVER_MODULES if names is None else {n: _SOLVER_MODULES[n] for n in names}
    for module in sorted(set(wanted.values())):
        importlib.import_module(f"twolayer.pomdp.solvers.{module}")


def solver_names() -> list[str]:
    """The registered solvers' names (imports the solver modules on first use)."""
    _load_solvers()
    return sorted(REGISTRY)


def make_solver(name: str, **options: Any) -> Solver:
    """Build the solver ``name`` with the given options; ``None`` options are left default.

    Only the module of ``name`` is imported (a SARSOP solve does not load the LP backend).
    """
    if name in _SOLVER_MODULES:
        _load_solvers((name,))
    if name not in REGISTRY:
        names = solver_names()
        if name not in REGISTRY:
            raise InputError(f"unknown solver {name!r}; choose one of {', '.join(names)}")
    cls = REGISTRY[name]
    fields = {f.name for f in dataclasses.fields(cls)}
    given = {k: v for k, v in options.items() if v is not None}
    unknown = sorted(set(given) - fields)
    if unknown:
        raise InputError(
            f"solver {name!r} does not take option(s) {', '.join(unknown)}; "
            f"it takes {', '.join(sorted(fields))}"
        )
    solver: Solver = cls(**given)
    return solver
