"""Enumeration, witness and incremental pruning: known figures, agreement, stopping rule."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from twolayer.errors import InputError
from twolayer.pomdp import POMDP, make_solver
from twolayer.pomdp.io import read_pomdp
from twolayer.pomdp.solvers._exact import dense_bytes

EXACT = ("enum", "witness", "incprune")


def tiger(discount: float = 0.95) -> POMDP:
    """tiger.95 built by hand: listen (-1, 85 % correct), open-left, open-right (+10/-100)."""
    listen = np.eye(2)
    reset = np.full((2, 2), 0.5)
    T = np.array([listen, reset, reset])
    O = np.array([[[0.85, 0.15], [0.15, 0.85]], reset, reset])
    R = np.array([[-1.0, -1.0], [-100.0, 10.0], [10.0, -100.0]])
    return POMDP(T, O, R, discount, np.array([0.5, 0.5]))


def _beliefs(n_states: int, count: int = 500) -> np.ndarray:
    rng = np.random.default_rng(11)
    return np.vstack([np.eye(n_states), rng.dirichlet(np.ones(n_states), size=count)])


def _values(solution, beliefs: np.ndarray) -> np.ndarray:
    return np.max(beliefs @ solution.policy.vectors.T, axis=1)


@pytest.fixture(scope="module")
def tiger_h15() -> dict[str, object]:
    return {name: make_solver(name, horizon=15).solve(tiger()) for name in EXACT}


def test_incremental_pruning_on_tiger_horizon_15_has_47_vectors_and_known_value(
    tiger_h15,
) -> None:
    sol = tiger_h15["incprune"]
    assert len(sol.policy) == 47
    assert sol.policy.value(np.array([0.5, 0.5])) == pytest.approx(9.728425, abs=1e-5)


def test_enumeration_confirms_the_tiger_horizon_15_figures_of_the_other_methods(
    tiger_h15,
) -> None:
    ref = tiger_h15["enum"]
    beliefs = _beliefs(2)
    for name in ("witness", "incprune"):
        sol = tiger_h15[name]
        assert sol.stats.epoch_vectors == ref.stats.epoch_vectors, name
        assert np.max(np.abs(_values(sol, beliefs) - _values(ref, beliefs))) < 1e-9, name


def test_undiscounted_tiger_horizon_2_has_5_vectors_worth_minus_2() -> None:
    for name in EXACT:
        sol = make_solver(name, horizon=2).solve(tiger(discount=1.0))
        assert len(sol.policy) == 5, name
        assert sol.policy.value(np.array([0.5, 0.5])) == pytest.approx(-2.0, abs=1e-9), name
        assert sol.lower == sol.upper == pytest.approx(-2.0), name


def test_horizon_1_policy_takes_the_best_immediate_action_and_graph_ends() -> None:
    sol = make_solver("incprune", horizon=1).solve(tiger())
    np.testing.assert_allclose(np.sort(sol.policy.vectors, axis=0), np.sort(tiger().R, axis=0))
    assert sol.graph is not None
    assert np.all(sol.graph.successors == -1)


def test_each_vector_is_the_backup_of_the_previous_vectors_it_names() -> None:
    model = tiger()
    sol = make_solver("incprune", horizon=6).solve(model)
    prev = sol.stats.extra["previous_vectors"]
    succ = sol.stats.extra["previous_successors"]
    T, O, R, g = np.asarray(model.T), np.asarray(model.O), model.R, model.discount
    for vec, a, row in zip(sol.policy.vectors, sol.policy.actions, succ, strict=True):
        want = R[a] + g * sum(T[a] @ (O[a][:, o] * prev[k]) for o, k in enumerate(row))
        np.testing.assert_allclose(vec, want, atol=1e-9)


SHARED = [
    # (file, horizon): finite horizons keep the slow ones inside the test budget.
    ("tiger.95.POMDP", 10),
    ("1d.POMDP", 6),
    ("paint.95.POMDP", 6),
    ("4x4.95.POMDP", 4),
    ("parr95.95.POMDP", 3),
    ("cheese.95.POMDP", 2),
]


@pytest.mark.parametrize(("name", "horizon"), SHARED, ids=[f for f, _ in SHARED])
def test_the_three_exact_methods_agree_on_shared_files(
    shared_pomdp_dir: Path, name: str, horizon: int
) -> None:
    model = read_pomdp(shared_pomdp_dir / name)
    beliefs = _beliefs(model.n_states)
    sols = {m: make_solver(m, horizon=horizon).solve(model) for m in EXACT}
    ref = _values(sols["enum"], beliefs)
    for m in ("witness", "incprune"):
        assert np.max(np.abs(_values(sols[m], beliefs) - ref)) < 1e-6, m
        assert sols[m].stats.epoch_vectors == sols["enum"].stats.epoch_vectors, m


CONVERGING = ["tiger.95", "1d", "paint.95", "4x4.95", "cheese.95", "parr95.95", "stand-tiger.95"]


@pytest.mark.parametrize("name", CONVERGING)
def test_the_three_exact_methods_converge_to_the_same_value_function(
    shared_pomdp_dir: Path, name: str
) -> None:
    model = read_pomdp(shared_pomdp_dir / f"{name}.POMDP")
    beliefs = _beliefs(model.n_states)
    sols = {m: make_solver(m).solve(model) for m in EXACT}
    for m, sol in sols.items():
        assert sol.stats.converged, m
        assert sol.stats.error_bound < 1e-6, m
    ref = _values(sols["enum"], beliefs)
    for m in ("witness", "incprune"):
        assert np.max(np.abs(_values(sols[m], beliefs) - ref)) < 1e-6, m


def test_enumeration_refuses_a_hopeless_cross_sum() -> None:
    with pytest.raises(InputError, match="max_candidates"):
        make_solver("enum", horizon=4, max_candidates=10).solve(tiger())


def test_infinite_horizon_stops_on_the_residual_and_brackets_a_tighter_solve(
    shared_pomdp_dir: Path,
) -> None:
    model = read_pomdp(shared_pomdp_dir / "4x4.95.POMDP")
    loose = make_solver("incprune", stop_delta=1e-3, evaluate=False).solve(model)
    tight = make_solver("incprune").solve(model)
    for sol, delta in ((loose, 1e-3), (tight, 1e-9)):
        assert sol.stats.converged
        assert sol.stats.residual is not None and sol.stats.residual < delta
        bound = sol.stats.residual * model.discount / (1 - model.discount)
        assert sol.stats.error_bound == pytest.approx(bound)
        assert sol.lower <= sol.policy.value(model.start) <= sol.upper
    v_tight = tight.policy.value(model.start)
    assert loose.lower <= v_tight <= loose.upper
    assert loose.upper - loose.lower > 1e3 * (tight.upper - tight.lower)


@pytest.mark.parametrize("name", EXACT)
def test_converged_policy_graph_is_a_controller_whose_value_is_the_policy(name: str) -> None:
    model = tiger()
    sol = make_solver(name).solve(model)
    assert sol.stats.converged and sol.graph is not None
    succ = sol.graph.successors
    assert np.all(succ >= 0)
    T, O, R, g = np.asarray(model.T), np.asarray(model.O), model.R, model.discount
    acts = sol.policy.actions
    # Evaluate the controller by plain fixed-point iteration (0.95^800 < 1e-17).
    x = np.zeros_like(sol.policy.vectors)
    for _ in range(800):
        x = np.array(
            [
                R[a] + g * sum(T[a] @ (O[a][:, o] * x[succ[k, o]]) for o in range(2))
                for k, a in enumerate(acts)
            ]
        )
    np.testing.assert_allclose(x, sol.policy.vectors, atol=1e-6)


def test_epsilon_pruning_stays_within_its_reported_error_bound() -> None:
    model = tiger()
    exact = make_solver("incprune", horizon=12).solve(model)
    rough = make_solver("incprune", horizon=12, epsilon=0.5).solve(model)
    assert len(rough.policy) < len(exact.policy)
    assert rough.stats.error_bound > 0
    gap = _values(exact, _beliefs(2)) - _values(rough, _beliefs(2))
    assert gap.min() >= -1e-9
    assert gap.max() <= rough.stats.error_bound


def test_sparse_and_dense_models_give_the_same_value_function() -> None:
    model = tiger()
    dense = make_solver("witness", horizon=5).solve(model)
    sparse = make_solver("witness", horizon=5).solve(model.to_sparse())
    beliefs = _beliefs(2)
    np.testing.assert_allclose(_values(dense, beliefs), _values(sparse, beliefs), atol=1e-12)


def _warm_up() -> None:
    """Compile the numba kernels outside the timed solves (they are cached on disk)."""
    make_solver("incprune", horizon=2).solve(tiger())


def test_time_limit_returns_the_last_complete_epoch_unconverged() -> None:
    _warm_up()
    sol = make_solver("incprune", time_limit=0.3, evaluate=False).solve(tiger())
    assert not sol.stats.converged
    assert sol.stats.iterations == len(sol.stats.epoch_vectors) >= 1
    # It stopped because the limit passed, on an epoch that had ended before the stop.
    assert sol.stats.extra["epoch_seconds"][-1] < sol.stats.seconds
    assert sol.stats.seconds > 0.3


def test_time_limit_also_stops_an_accelerated_solve_of_a_hard_problem(
    shared_pomdp_dir: Path,
) -> None:
    _warm_up()
    model = read_pomdp(shared_pomdp_dir / "4x3.95.POMDP")
    sol = make_solver("incprune", time_limit=1.0).solve(model)
    assert not sol.stats.converged
    assert sol.stats.seconds >= 1.0
    assert sol.stats.error_bound is not None
    assert sol.lower <= sol.policy.value(model.start) <= sol.upper


@pytest.mark.parametrize("name", EXACT)
def test_bad_options_are_input_errors(name: str) -> None:
    with pytest.raises(InputError, match="horizon"):
        make_solver(name, horizon=0).solve(tiger())
    with pytest.raises(InputError, match="epsilon"):
        make_solver(name, epsilon=-1.0).solve(tiger())


@pytest.mark.parametrize("name", EXACT)
def test_a_model_too_large_for_memory_is_refused_up_front_with_the_estimate(name: str) -> None:
    n = 100_000
    T = [sp.eye_array(n, format="csr")] * 2
    O = [sp.csr_array(np.ones((n, 1)))] * 2
    model = POMDP.from_arrays(T, O, np.zeros((2, n)), 0.95)
    need = dense_bytes(model)
    assert need == 8 * (2 * n * n + 2 * n + 2 * 2 * n * n)
    with pytest.raises(InputError, match=r"needs at least 447\.0 GiB .* point-based solver"):
        make_solver(name).solve(model)
