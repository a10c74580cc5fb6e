"""Every registered solver against the same checks (a new solver gets them when registered).

Parametrised over :func:`~twolayer.pomdp.solvers.solver_names`: the bounds of each solver
bracket V*(b0) as far as the other solvers' bounds show it, its stats are filled, the same
seed gives the same policy, and a time limit stops it with the stats saying so.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from twolayer.errors import InputError
from twolayer.pomdp import POMDP, Solution, make_solver, solver_names
from twolayer.pomdp.io import read_pomdp
from twolayer.pomdp.solvers.base import REGISTRY

NAMES = solver_names()

TIME_LIMIT = 0.5
"""Seconds given to each solver in the time-limit check."""
OVERRUN = 3.0
"""Seconds a solve may run past its limit (one uninterruptible step on a loaded machine)."""


def _fields(name: str) -> set[str]:
    return {f.name for f in dataclasses.fields(REGISTRY[name])}


def _seeded(name: str, seed: int) -> dict[str, int]:
    return {"seed": seed} if "seed" in _fields(name) else {}


@pytest.fixture(scope="module")
def tiger_model(shared_pomdp_dir: Path) -> POMDP:
    return read_pomdp(shared_pomdp_dir / "tiger.95.POMDP")


@pytest.fixture(scope="module")
def tiger_solutions(tiger_model: POMDP) -> dict[str, Solution]:
    """Each solver's solution of tiger.95 with its default options (and seed 7)."""
    return {name: make_solver(name, **_seeded(name, 7)).solve(tiger_model) for name in NAMES}


def test_the_registry_holds_the_exact_point_based_and_baseline_solvers() -> None:
    assert {"enum", "witness", "incprune", "pbvi", "perseus", "sarsop", "qmdp", "fib"} <= set(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_bounds_bracket_the_start_value_that_every_other_solver_brackets(
    name: str, tiger_solutions: dict[str, Solution], tiger_model: POMDP
) -> None:
    mine = tiger_solutions[name]
    assert mine.lower is not None or mine.upper is not None
    lowers = [s.lower for s in tiger_solutions.values() if s.lower is not None]
    uppers = [s.upper for s in tiger_solutions.values() if s.upper is not None]
    slack = 1e-9 * (1.0 + abs(max(lowers)))
    if mine.lower is not None:
        assert mine.lower <= min(uppers) + slack
        # A lower bound is never above what the solver's own policy is worth at b0.
        assert mine.lower <= mine.policy.value(tiger_model.start) + slack
    if mine.upper is not None:
        assert mine.upper >= max(lowers) - slack
    if mine.lower is not None and mine.upper is not None:
        assert mine.lower <= mine.upper + slack


@pytest.mark.parametrize("name", NAMES)
def test_stats_are_filled_and_agree_with_the_policy(
    name: str, tiger_solutions: dict[str, Solution], tiger_model: POMDP
) -> None:
    sol = tiger_solutions[name]
    stats = sol.stats
    assert stats.iterations >= 1
    assert stats.vectors == sol.policy.vectors.shape[0] >= 1
    assert sol.policy.vectors.shape[1] == tiger_model.n_states
    assert stats.seconds > 0.0
    assert stats.lps >= 0
    assert stats.converged  # tiger.95 is solved to each solver's default tolerance
    assert stats.epsilon >= 0.0
    if stats.epoch_vectors:
        assert len(stats.epoch_vectors) == stats.iterations
        assert stats.epoch_vectors[-1] == stats.vectors
    if stats.error_bound is not None:
        assert stats.error_bound >= 0.0


@pytest.mark.parametrize("name", NAMES)
def test_the_same_seed_gives_the_same_policy(
    name: str, tiger_solutions: dict[str, Solution], tiger_model: POMDP
) -> None:
    again = make_solver(name, **_seeded(name, 7)).solve(tiger_model)
    first = tiger_solutions[name]
    np.testing.assert_array_equal(again.policy.vectors, first.policy.vectors)
    np.testing.assert_array_equal(again.policy.actions, first.policy.actions)
    assert (again.lower, again.upper) == (first.lower, first.upper)


@pytest.mark.parametrize("name", NAMES)
def test_a_time_limit_stops_the_solve_and_the_stats_say_so(
    name: str, shared_pomdp_dir: Path, tiger_solutions: dict[str, Solution]
) -> None:
    # tiger_solutions: the solver's compiled kernels are loaded before the timed solve.
    assert "time_limit" in _fields(name), f"solver {name!r} takes no time_limit"
    model = read_pomdp(shared_pomdp_dir / "4x3.95.POMDP")
    try:
        sol = make_solver(name, time_limit=TIME_LIMIT).solve(model)
    except InputError as exc:
        # A solver may refuse what it cannot do (enumeration's hopeless cross-sums, or a
        # first epoch longer than the limit): one clear error that names it.
        assert str(exc).startswith(f"{name}:")
        return
    assert sol.stats.seconds <= TIME_LIMIT + OVERRUN
    if sol.stats.seconds < TIME_LIMIT:
        assert sol.stats.converged  # it stopped early only because it was done
