"""The region LP: advantages and witness beliefs on cases worked out by hand, the fast simplex
against its NumPy reference and against HiGHS."""

from __future__ import annotations

import numpy as np
import pytest

from twolayer.pomdp.solvers.kernels import (
    accepted,
    certify,
    game_simplex,
    game_simplex_reference,
)
from twolayer.pomdp.solvers.lp import LPError, RegionLP


def _two_corner_lp() -> RegionLP:
    lp = RegionLP(2)
    lp.add_rows(np.array([[1.0, 0.0], [0.0, 1.0]]))
    return lp


def test_advantage_of_a_vector_above_the_surface_is_found_at_its_best_belief() -> None:
    lp = _two_corner_lp()
    # max_b 0.6 - max(b0, b1) is 0.1, at the uniform belief.
    gain, belief = lp.advantage(np.array([0.6, 0.6]))
    assert gain == pytest.approx(0.1, abs=1e-9)
    np.testing.assert_allclose(belief, [0.5, 0.5], atol=1e-9)


def test_advantage_of_a_dominated_vector_is_negative() -> None:
    lp = _two_corner_lp()
    gain, _ = lp.advantage(np.array([0.4, 0.4]))
    assert gain == pytest.approx(-0.1, abs=1e-9)


def test_added_rows_lower_the_advantage_and_reset_removes_them() -> None:
    lp = _two_corner_lp()
    lp.add_row(np.array([0.55, 0.55]))
    assert lp.n_rows == 3
    assert lp.advantage(np.array([0.6, 0.6]))[0] == pytest.approx(0.05, abs=1e-9)
    lp.reset()
    assert lp.n_rows == 0
    lp.add_row(np.array([0.0, 0.0]))
    assert lp.advantage(np.array([0.6, 0.6]))[0] == pytest.approx(0.6, abs=1e-9)
    assert lp.solves == 2


def test_witness_belief_is_a_probability_distribution() -> None:
    rng = np.random.default_rng(3)
    lp = RegionLP(5)
    lp.add_rows(rng.normal(size=(12, 5)))
    for _ in range(20):
        _, belief = lp.advantage(rng.normal(size=5))
        assert belief.min() >= 0.0
        assert belief.sum() == pytest.approx(1.0)


def test_advantage_over_an_empty_set_is_refused() -> None:
    with pytest.raises(LPError, match="empty"):
        RegionLP(3).advantage(np.ones(3))


def _random_region_lp(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    n_s = int(rng.integers(2, 12))
    w = rng.normal(size=(int(rng.integers(1, 80)), n_s)) * rng.choice([1.0, 30.0])
    if rng.random() < 0.3:
        w = np.round(w)  # ties and degenerate vertices
    c = w[rng.integers(w.shape[0])] + rng.normal(size=n_s) * rng.choice([1e-6, 0.1, 1.0])
    return w, c


def test_fast_simplex_kernel_equals_its_numpy_reference() -> None:
    rng = np.random.default_rng(11)
    for _ in range(150):
        w, c = _random_region_lp(rng)
        status, belief, mix = game_simplex(w, c)
        ref_status, ref_belief, ref_mix = game_simplex_reference(w, c)
        assert status == ref_status
        if status == 0:
            np.testing.assert_allclose(belief, ref_belief, atol=1e-9)
            np.testing.assert_allclose(mix, ref_mix, atol=1e-9)


def test_fast_simplex_strategies_certify_the_highs_advantage() -> None:
    rng = np.random.default_rng(12)
    for _ in range(150):
        w, c = _random_region_lp(rng)
        status, belief, mix = game_simplex(w, c)
        assert status == 0
        assert belief.min() >= 0.0 and belief.sum() == pytest.approx(1.0)
        assert mix.min() >= 0.0 and mix.sum() == pytest.approx(1.0)
        lower, upper = certify(w, c, belief, mix)
        lp = RegionLP(c.size)
        lp.add_rows(w)
        exact, _ = lp.highs_advantage(c)
        scale = 1.0 + np.abs(w).max()
        assert lower - 1e-9 * scale <= exact <= upper + 1e-9 * scale
        assert upper - lower <= 1e-9 * scale


def test_region_lp_answers_without_highs_when_its_bounds_agree() -> None:
    lp = _two_corner_lp()
    gain, belief = lp.advantage(np.array([0.6, 0.6]))
    assert gain == pytest.approx(0.1, abs=1e-12)
    np.testing.assert_allclose(belief, [0.5, 0.5], atol=1e-12)
    assert (lp.solves, lp.fallbacks) == (1, 0)


def test_bounds_that_straddle_the_threshold_are_not_accepted() -> None:
    assert accepted(2e-9, 3e-9, 1e-9)  # wins at a belief by more than the threshold
    assert accepted(-1.0, 1e-9, 1e-9)  # cannot win by more than the threshold
    assert accepted(0.5, 0.5 + 1e-12, np.inf)  # tight enough to be the value itself
    assert not accepted(0.0, 2e-9, 1e-9)


def test_an_advantage_asked_without_a_threshold_is_exact() -> None:
    rng = np.random.default_rng(13)
    for _ in range(50):
        w, c = _random_region_lp(rng)
        lp = RegionLP(c.size)
        lp.add_rows(w)
        gain, _ = lp.advantage(c)
        exact, _ = lp.highs_advantage(c)
        assert gain == pytest.approx(exact, abs=1e-8 * (1.0 + np.abs(w).max()))
