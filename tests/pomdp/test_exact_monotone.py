"""Exact value iteration from the blind policies' values, and its monotone mode."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pomdp_oracle import tiger

from twolayer.errors import InputError
from twolayer.pomdp import make_solver
from twolayer.pomdp.io import read_pomdp


def _grid(n_states: int) -> np.ndarray:
    rng = np.random.default_rng(5)
    return np.vstack([np.eye(n_states), rng.dirichlet(np.ones(n_states), size=400)])


def _surface(vectors: np.ndarray, beliefs: np.ndarray) -> np.ndarray:
    return np.max(beliefs @ vectors.T, axis=1)


@pytest.mark.parametrize("monotone", [False, True])
def test_a_blind_start_converges_to_the_same_value_function(
    shared_pomdp_dir: Path, monotone: bool
) -> None:
    for model in (tiger(), read_pomdp(shared_pomdp_dir / "4x4.95.POMDP")):
        plain = make_solver("incprune").solve(model)
        blind = make_solver("incprune", initial="blind", monotone=monotone).solve(model)
        assert plain.stats.converged and blind.stats.converged
        grid = _grid(model.n_states)
        np.testing.assert_allclose(
            _surface(blind.policy.vectors, grid), _surface(plain.policy.vectors, grid), atol=1e-6
        )


def test_monotone_epochs_stay_below_the_optimum_and_the_best_one_is_returned(
    shared_pomdp_dir: Path,
) -> None:
    model = read_pomdp(shared_pomdp_dir / "cheese.95.POMDP")
    optimum = make_solver("incprune").solve(model).policy.value(model.start)
    rough = make_solver(
        "incprune", initial="blind", monotone=True, epsilon=0.05, max_iterations=40
    ).solve(model)
    values = np.array(rough.stats.extra["epoch_values"])
    assert len(values) == rough.stats.iterations
    # Every vector is the value of a real policy: no epoch may claim more than the optimum.
    assert values.max() <= optimum + 1e-9
    assert values[0] < values.max()
    if not rough.stats.converged:
        assert rough.policy.value(model.start) == pytest.approx(values.max(), abs=1e-12)
    # The start itself is below the optimum everywhere (blind policies are real policies).
    assert values.max() >= optimum - 10 * model.n_observations * 0.05


def test_monotone_iteration_gets_4x3_within_2e_3_of_the_sarsop_upper_bound(
    shared_pomdp_dir: Path,
) -> None:
    model = read_pomdp(shared_pomdp_dir / "4x3.95.POMDP")
    # a trial budget, not a time limit: on a cold cache the kernels' compilation counts
    # against a time limit, and a loaded machine can spend all of it there
    upper = make_solver("sarsop", epsilon=1e-3, max_trials=20_000).solve(model).upper
    assert upper is not None
    sol = make_solver(
        "incprune", initial="blind", monotone=True, epsilon=3e-4, max_iterations=20
    ).solve(model)
    value = sol.policy.value(model.start)
    assert upper - 2e-3 <= value <= upper
    # From V_0 = 0 the same epochs stay further off.
    plain = make_solver("incprune", epsilon=3e-4, max_iterations=20).solve(model)
    assert plain.policy.value(model.start) < value


def test_bad_initial_and_monotone_options_are_input_errors() -> None:
    with pytest.raises(InputError, match="monotone=True needs initial='blind'"):
        make_solver("incprune", monotone=True).solve(tiger())
    with pytest.raises(InputError, match="initial must be one of zero, blind"):
        make_solver("witness", initial="random").solve(tiger())
    with pytest.raises(InputError, match="needs an infinite horizon"):
        make_solver("incprune", initial="blind", horizon=3).solve(tiger())
    with pytest.raises(InputError, match="discount below 1"):
        make_solver("incprune", initial="blind").solve(tiger(discount=1.0))
    with pytest.raises(InputError, match="monotone must be true or false"):
        make_solver("incprune", initial="blind", monotone="yes").solve(tiger())
    with pytest.raises(InputError, match="does not take option"):
        make_solver("pbvi", initial="blind")
