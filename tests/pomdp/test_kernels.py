"""Kernels of the exact backup: numba versions against NumPy references, pruning on examples."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from twolayer.pomdp.solvers.kernels import (
    best_at,
    best_at_reference,
    cross_sum,
    cross_sum_reference,
    dominated,
    dominated_reference,
    lark_filter,
    lark_filter_reference,
    max_min_distance,
    projection,
    projection_operators,
)
from twolayer.pomdp.solvers.lp import RegionLP


def _upper(vectors: np.ndarray, beliefs: np.ndarray) -> np.ndarray:
    return np.max(beliefs @ vectors.T, axis=1)


def _scipy_advantage(candidate: np.ndarray, others: np.ndarray) -> float:
    """max_b c.b - max_w w.b by scipy's linprog: an oracle independent of RegionLP."""
    n_s = candidate.size
    cost = -np.r_[candidate, -1.0]
    a_ub = np.hstack([others, -np.ones((others.shape[0], 1))])
    res = linprog(
        cost,
        A_ub=a_ub,
        b_ub=np.zeros(others.shape[0]),
        A_eq=np.r_[np.ones(n_s), 0.0][None, :],
        b_eq=[1.0],
        bounds=[(0, None)] * n_s + [(None, None)],
    )
    assert res.status == 0
    return float(-res.fun)


def test_cross_sum_kernel_equals_the_numpy_reference() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(7, 4)), rng.normal(size=(5, 4))
    np.testing.assert_array_equal(cross_sum(a, b), cross_sum_reference(a, b))
    assert cross_sum(a, b)[2 * 5 + 3] == pytest.approx(a[2] + b[3])


def test_dominance_kernel_equals_the_numpy_reference_with_ties_and_duplicates() -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        v = rng.integers(0, 4, size=(30, 3)).astype(float)
        np.testing.assert_array_equal(dominated(v), dominated_reference(v))


def test_dominance_keeps_one_of_equal_vectors_and_drops_pointwise_worse_ones() -> None:
    v = np.array([[1.0, 2.0], [1.0, 2.0], [0.5, 1.0], [2.0, 0.0], [1.0, 2.0 + 1e-12]])
    np.testing.assert_array_equal(dominated(v), [False, True, True, False, True])


def test_best_at_kernel_equals_the_numpy_reference_and_breaks_ties_lexicographically() -> None:
    rng = np.random.default_rng(2)
    for _ in range(10):
        v = rng.integers(0, 3, size=(15, 3)).astype(float)
        beliefs = rng.dirichlet(np.ones(3), size=40)
        beliefs = np.vstack([beliefs, np.eye(3)])
        np.testing.assert_array_equal(best_at(v, beliefs), best_at_reference(v, beliefs))
    # At the uniform belief (1, 0) and (0, 1) tie; (1, 0) is lexicographically larger.
    ties = np.array([[0.0, 1.0], [1.0, 0.0]])
    assert best_at(ties, np.array([[0.5, 0.5]]))[0] == 1


def test_projection_matches_the_definition_state_by_state() -> None:
    rng = np.random.default_rng(4)
    n_a, n_s, n_z, gamma = 2, 3, 2, 0.9
    T = rng.dirichlet(np.ones(n_s), size=(n_a, n_s))
    O = rng.dirichlet(np.ones(n_z), size=(n_a, n_s))
    R = rng.normal(size=(n_a, n_s))
    alphas = rng.normal(size=(4, n_s))
    got = projection(projection_operators(T, O, gamma), R, alphas)
    for a in range(n_a):
        for o in range(n_z):
            for k in range(4):
                for s in range(n_s):
                    want = R[a, s] / n_z + gamma * sum(
                        T[a, s, t] * O[a, t, o] * alphas[k, t] for t in range(n_s)
                    )
                    assert got[a, o, k, s] == pytest.approx(want)


def test_lark_filter_drops_a_vector_dominated_only_by_a_convex_combination() -> None:
    corners = np.eye(3)
    low = np.vstack([corners, [0.3, 0.3, 0.3]])  # below the surface (1/3 at the centre)
    high = np.vstack([corners, [0.4, 0.4, 0.4]])  # above it near the centre
    assert dominated(low).sum() == 0  # not pointwise dominated by any single corner
    np.testing.assert_array_equal(lark_filter(low, RegionLP(3)).kept, [0, 1, 2])
    np.testing.assert_array_equal(lark_filter(high, RegionLP(3)).kept, [0, 1, 2, 3])


def test_lark_filter_keeps_exactly_the_vectors_with_a_positive_advantage() -> None:
    rng = np.random.default_rng(5)
    lp = RegionLP(4)
    for _ in range(3):
        v = rng.normal(size=(40, 4))
        kept = set(lark_filter(v, lp).kept.tolist())
        for i in range(v.shape[0]):
            others = np.delete(v, i, axis=0)
            useful = _scipy_advantage(v[i], others) > 1e-7
            assert (i in kept) == useful, i


def test_lark_filter_preserves_the_value_function() -> None:
    rng = np.random.default_rng(6)
    v = rng.normal(size=(60, 3))
    kept = lark_filter(v, RegionLP(3)).kept
    beliefs = rng.dirichlet(np.ones(3), size=2000)
    np.testing.assert_allclose(_upper(v[kept], beliefs), _upper(v, beliefs), atol=1e-12)


def test_epsilon_pruning_loses_at_most_epsilon_anywhere() -> None:
    rng = np.random.default_rng(7)
    # Directions on the positive unit sphere: every one is best near its own belief, by a
    # small margin, so epsilon-pruning has much to drop.
    u = np.abs(rng.normal(size=(80, 3)))
    v = u / np.linalg.norm(u, axis=1, keepdims=True)
    eps = 0.01
    kept = lark_filter(v, RegionLP(3), epsilon=eps).kept
    exact = lark_filter(v, RegionLP(3)).kept
    assert len(kept) < len(exact)
    # The worst loss is attained at a vertex of the kept surface; check every dropped vector
    # by LP as well as on random beliefs.
    for i in set(range(v.shape[0])) - set(kept.tolist()):
        assert _scipy_advantage(v[i], v[kept]) <= eps + 1e-9
    beliefs = rng.dirichlet(np.ones(3), size=5000)
    loss = _upper(v, beliefs) - _upper(v[kept], beliefs)
    assert loss.min() >= -1e-12
    assert loss.max() <= eps + 1e-9


def test_max_min_distance_bounds_the_difference_of_two_value_functions() -> None:
    rng = np.random.default_rng(8)
    a = rng.normal(size=(10, 3))
    b = a[:7] + rng.normal(scale=0.01, size=(7, 3))
    bound = max(max_min_distance(a, b), max_min_distance(b, a))
    beliefs = rng.dirichlet(np.ones(3), size=3000)
    gap = np.abs(_upper(a, beliefs) - _upper(b, beliefs))
    assert gap.max() <= bound + 1e-12
    assert max_min_distance(a, a) == 0.0


def test_lark_filter_equals_its_highs_reference_with_probes_ties_and_epsilon() -> None:
    rng = np.random.default_rng(21)
    for trial in range(40):
        n_s = int(rng.integers(2, 6))
        v = rng.normal(size=(int(rng.integers(2, 60)), n_s))
        if trial % 3 == 0:
            v = np.vstack([v, v[:5], np.round(v[5:10])])  # duplicates and flat ties
        points = rng.dirichlet(np.ones(n_s), size=int(rng.integers(0, 20)))
        eps = 0.0 if trial % 2 else 0.05
        fast = lark_filter(v, RegionLP(n_s), epsilon=eps, points=points)
        ref = lark_filter_reference(v, RegionLP(n_s), epsilon=eps, points=points)
        np.testing.assert_array_equal(fast.kept, ref.kept)
        # Each kept vector is best (within the tolerance) at the belief reported for it.
        values = fast.beliefs @ v.T
        best = values.max(axis=1)
        np.testing.assert_array_less(best - values[np.arange(fast.kept.size), fast.kept], 1e-9)
