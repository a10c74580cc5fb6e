"""Planning: the estimated POMDP solved with one of the engine's solvers, saved as ``.alpha``.

The default, as in Pyeatt & Howe (§5), is incremental pruning (Cassandra, Littman & Zhang
1997) — with ε-pruning and a fixed number of epochs (:data:`DEFAULT_OPTIONS`) so that the
64-state event model is solved in well under a minute (the paper's exact solve took days) and
the result does not depend on the machine's speed; the time limit is a safety net only (a
solve that hits it returns its last complete epoch, which depends on the machine).
``epsilon`` bounds what one backup may lose per pruning stage; the solver reports the
resulting bound on ``max_b |V*(b) − V(b)|`` (``SolveStats.error_bound``) and, where it keeps
them, bounds on ``V*(b0)``. Any registered solver (``pbvi``, ``perseus``, ``sarsop``,
``qmdp``, ``fib``, ``witness``, ``enum``) can be chosen instead; options a solver does not
take are not passed to it.

Files: ``policy.alpha`` (pomdp-solve's format) and ``plan.json`` (the solver, its options and
its figures: seconds, vectors, iterations, converged, error bound, lower/upper bounds).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twolayer.arch.collect import atomic_output
from twolayer.errors import InputError
from twolayer.pomdp import POMDP, AlphaVectorPolicy, Solution, make_solver, solver_names
from twolayer.pomdp.io import read_alpha, write_alpha
from twolayer.pomdp.solvers.base import REGISTRY

__all__ = [
    "DEFAULT_EPSILON",
    "DEFAULT_OPTIONS",
    "PlanConfig",
    "PlanResult",
    "load_policy",
    "plan",
    "read_plan_info",
    "save_plan",
]

_EPOCHS_QUICK: tuple[tuple[str, Any], ...] = (("max_iterations", 1),)

DEFAULT_EPSILON: dict[str, float] = {"incprune": 0.5, "witness": 0.5, "enum": 0.5}
"""ε per exact solver when none is given (measured on the estimated 64-state default model,
see docs/pipeline.md); other solvers keep their own default."""

DEFAULT_OPTIONS: dict[str, dict[str, Any]] = {
    "incprune": {"max_iterations": 2},
    "witness": {"max_iterations": 2},
    "enum": {"max_iterations": 2},
}
"""Solver options used unless given: the exact solvers stop after a fixed number of epochs,
so the policy does not depend on the machine's speed. On the default (shaped) model at
ε = 0.5, 2 epochs take about 0.5 s and 3 about 7 s; both policies reach the goal from all 64
starts, while 5 epochs (56 s) reach it from about half (the ε-pruning errors add up), and
without shaping no setting that finishes within a minute reaches more than about 20
(docs/pipeline.md). The time limit is only a safety net, wide enough (600 s of wall time) that a
busy machine never meets it before the epochs end: at 50 s a run of ten seeds on two loaded
cores stopped when one solve had not finished its first epoch."""


@dataclass(frozen=True)
class PlanConfig:
    """Which solver, with which options.

    Attributes:
        solver: a registered solver name (``twolayer.pomdp.solver_names()``).
        epsilon: the solver's ε (None: :data:`DEFAULT_EPSILON` or the solver's default).
        time_limit: seconds after which the solver returns what it has (None: no limit).
        options: further solver options as (name, value) pairs.
    """

    solver: str = "incprune"
    epsilon: float | None = None
    time_limit: float | None = 600.0
    options: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        if self.solver not in solver_names():
            raise InputError(
                f"unknown solver {self.solver!r}; choose one of {', '.join(solver_names())}"
            )
        if self.epsilon is not None and not self.epsilon >= 0.0:
            raise InputError(f"epsilon must be >= 0, got {self.epsilon}")
        if self.time_limit is not None and not self.time_limit > 0.0:
            raise InputError(f"time limit must be > 0 seconds, got {self.time_limit}")

    @classmethod
    def quick(cls) -> PlanConfig:
        """One epoch of incremental pruning with a coarse ε (smoke tests; about a second)."""
        return cls(solver="incprune", epsilon=0.5, time_limit=None, options=_EPOCHS_QUICK)

    def solver_options(self) -> dict[str, Any]:
        """The options passed to ``make_solver`` (only those the solver takes)."""
        fields = {f.name for f in dataclasses.fields(REGISTRY[self.solver])}
        given: dict[str, Any] = dict(DEFAULT_OPTIONS.get(self.solver, {}))
        given["epsilon"] = (
            self.epsilon if self.epsilon is not None else DEFAULT_EPSILON.get(self.solver)
        )
        given["time_limit"] = self.time_limit
        given.update(dict(self.options))
        return {k: v for k, v in given.items() if v is not None and k in fields}


@dataclass(frozen=True, eq=False)
class PlanResult:
    """A solve: the solver's :class:`~twolayer.pomdp.Solution` and its figures."""

    solution: Solution
    solver: str
    options: dict[str, Any]

    @property
    def policy(self) -> AlphaVectorPolicy:
        return self.solution.policy

    @property
    def seconds(self) -> float:
        return float(self.solution.stats.seconds)

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures of the solve."""
        stats = self.solution.stats

        def num(x: float | None) -> float | None:
            return None if x is None or not math.isfinite(x) else float(x)

        return {
            "solver": self.solver,
            "options": {k: v for k, v in self.options.items()},
            "solve_seconds": self.seconds,
            "vectors": int(stats.vectors),
            "iterations": int(stats.iterations),
            "converged": bool(stats.converged),
            "epsilon": float(stats.epsilon),
            "error_bound": num(stats.error_bound),
            "residual": num(stats.residual),
            "lower": num(self.solution.lower),
            "upper": num(self.solution.upper),
        }


def plan(model: POMDP, config: PlanConfig | None = None) -> PlanResult:
    """Solve ``model`` with ``config``'s solver."""
    config = config if config is not None else PlanConfig()
    options = config.solver_options()
    solver = make_solver(config.solver, **options)
    return PlanResult(solver.solve(model), config.solver, options)


def save_plan(result: PlanResult, folder: str | Path) -> tuple[Path, Path]:
    """Write ``policy.alpha`` and ``plan.json`` into ``folder`` (each atomically)."""
    folder = Path(folder)
    alpha, info = folder / "policy.alpha", folder / "plan.json"
    with atomic_output(alpha) as tmp:
        write_alpha(result.policy, tmp)
    with atomic_output(info) as tmp:
        tmp.write_text(json.dumps(result.summary(), indent=2) + "\n")
    return alpha, info


def load_policy(folder: str | Path, n_states: int) -> AlphaVectorPolicy:
    """Read ``policy.alpha`` from ``folder`` and check it fits a model of ``n_states``.

    Raises:
        InputError: a malformed file, vectors of the wrong length or actions outside 0..2.
    """
    path = Path(folder) / "policy.alpha"
    policy = read_alpha(path)
    if policy.n_states != n_states:
        raise InputError(
            f"the alpha vectors have {policy.n_states} entries but the model has {n_states} states",
            path=str(path),
        )
    bad = [int(a) for a in policy.actions if not 0 <= a < 3]
    if bad:
        raise InputError(
            f"action {bad[0]} is not one of 0 (forward), 1 (left), 2 (right)", path=str(path)
        )
    return policy


def read_plan_info(folder: str | Path) -> dict[str, Any]:
    """``plan.json`` of ``folder`` (an empty dict when there is none, e.g. a user's policy)."""
    path = Path(folder) / "plan.json"
    if not path.is_file():
        return {}
    try:
        info: dict[str, Any] = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"not JSON: {exc.msg}", path=str(path), line=exc.lineno) from None
    return info
