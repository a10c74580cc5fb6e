"""SARSOP's trial and sweep kernels against their Python references, and their parts."""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from pomdp_oracle import random_sparse, tiger

from twolayer.pomdp import reference
from twolayer.pomdp.io import ProbabilityNormalisedWarning, read_pomdp
from twolayer.pomdp.model import POMDP
from twolayer.pomdp.solvers import make_solver
from twolayer.pomdp.solvers._lookahead import _points_by_state
from twolayer.pomdp.solvers._pointbased import (
    AlphaSet,
    PointSet,
    belief_matrix,
    blind_lower_bound,
    fib_upper_bound,
    prepare,
    sparse_belief,
)
from twolayer.pomdp.solvers._trials import SearchState, Tree, _pairwise_sum


def _state(model: POMDP) -> SearchState:
    pm = prepare(model)
    fib, _, _ = fib_upper_bound(pm, epsilon=1e-4)
    return SearchState(pm, fib, AlphaSet(blind_lower_bound(pm), np.arange(pm.n_actions)))


def _random_model(seed: int, n_s: int = 6, n_a: int = 3, n_z: int = 3) -> POMDP:
    return random_sparse(seed, n_s, n_a, n_z)


def _assert_same_search(got: SearchState, want: SearchState) -> None:
    assert len(got.tree) == len(want.tree)
    for node in range(len(want.tree)):
        g_idx, g_val = got.tree[node]
        w_idx, w_val = want.tree[node]
        np.testing.assert_array_equal(g_idx, w_idx)
        np.testing.assert_allclose(g_val, w_val, rtol=1e-12, atol=1e-15)
    for node in range(len(want.tree)):
        for j in range(want.tree.n_children):
            assert got.tree.child(node, j) == want.tree.child(node, j)
    assert got.alphas.k == want.alphas.k
    np.testing.assert_allclose(got.alphas.active, want.alphas.active, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(
        got.alphas.actions[: got.alphas.k], want.alphas.actions[: want.alphas.k]
    )
    assert got.points.n == want.points.n
    np.testing.assert_array_equal(
        got.points.of_node[: len(want.tree)], want.points.of_node[: len(want.tree)]
    )
    np.testing.assert_allclose(
        got.points.delta[: got.points.n], want.points.delta[: want.points.n], rtol=1e-9, atol=1e-9
    )
    assert len(got.visited) == len(want.visited)
    for i in range(len(want.visited)):
        np.testing.assert_array_equal(got.visited[i][0], want.visited[i][0])
        np.testing.assert_allclose(got.visited[i][1], want.visited[i][1], rtol=1e-12)
    assert got.backups == want.backups
    # The reference looks afresh where the kernel refreshes a snapshot.
    assert got.looks + got.refreshes == want.looks


def _run_both(model: POMDP, trials: int, share: float, seed: int) -> SearchState:
    got, want = _state(model), _state(model)
    lo, up = got.backup_root(1e-3)
    assert (lo, up) == want.backup_root(1e-3)
    eps, depth = 1e-3, 60
    rng_got, rng_want = np.random.default_rng(seed), np.random.default_rng(seed)
    for _ in range(trials):
        n, lo_g, up_g = got.trial(lo + eps, depth, eps)
        m, lo_w, up_w = reference.sarsop_trial(want, lo + eps, depth, eps)
        assert n == m
        np.testing.assert_array_equal(got.path[:n], want.path)
        assert np.isclose(lo_g, lo_w, rtol=1e-12) and np.isclose(up_g, up_w, rtol=1e-12)
        lo = max(lo, lo_g)
        done = got.sweep(2.5, share, depth, rng_got)
        assert done == reference.sarsop_sweep(want, 2.5, share, depth, rng_want)
        _assert_same_search(got, want)
    return got


@pytest.mark.parametrize("share", [1.0, 0.5, 0.0])
def test_trials_and_sweeps_on_tiger_equal_the_python_reference(share: float) -> None:
    # Tiger's beliefs recur along a trial, so most look-aheads are refreshed snapshots.
    got = _run_both(tiger(), trials=8, share=share, seed=3)
    assert got.refreshes > got.looks


def test_trials_and_sweeps_on_4x3_equal_the_python_reference(shared_pomdp_dir: Path) -> None:
    # 4x3: snapshots refreshed by new vectors and by logged points, and by a full sawtooth
    # pass once the log since outgrows the point set.
    got = _run_both(read_pomdp(shared_pomdp_dir / "4x3.95.POMDP"), trials=12, share=1.0, seed=5)
    assert got.refreshes > 0


@pytest.mark.parametrize("seed", [0, 1])
def test_trials_and_sweeps_on_random_models_equal_the_python_reference(seed: int) -> None:
    _run_both(_random_model(seed), trials=6, share=0.5, seed=seed)


def test_the_sum_of_a_slice_is_numpys_to_the_bit() -> None:
    rng = np.random.default_rng(0)
    for n in [*range(0, 300), 1000, 1029, 4099]:
        x = rng.random(n + 5) * rng.random(n + 5) ** 6
        assert _pairwise_sum(x, 5, n) == x[5:].sum()


def test_the_tree_merges_beliefs_equal_to_11_digits_and_only_those() -> None:
    tree = Tree(4, (np.array([0, 2]), np.array([0.25, 0.75])))
    rng = np.random.default_rng(1)
    made = [tree[0]]
    for _ in range(300):  # past several growths of the tables
        idx = np.sort(rng.choice(9, size=rng.integers(1, 5), replace=False))
        val = rng.dirichlet(np.ones(idx.shape[0]))
        node = tree.add(idx, val)
        if node == len(made):
            made.append((idx, val))
    assert len(tree) == len(made)
    for node, (idx, val) in enumerate(made):
        assert tree.find(idx, val.copy()) == node
        # Some entry is at least 1/4, so this moves its 11th digit.
        assert tree.find(idx, val * (1 + 1e-9)) == -1
    assert tree.find(np.array([0, 1]), np.array([0.25, 0.75])) == -1
    assert tree.add(np.array([0, 2]), np.array([0.25, 0.75 + 1e-14])) == 0
    tree.set_child(3, 2, 5)
    assert tree.child(3, 2) == 5 and tree.child(3, 1) == -1 and tree.child(2, 3) == -1


def test_pruning_the_lower_bound_keeps_what_the_scipy_product_keeps() -> None:
    model = _random_model(7, n_s=8)
    state = _state(model)
    rng = np.random.default_rng(8)
    for i in range(60):
        state.alphas.add(rng.normal(size=8), i % 3)
    beliefs = [sparse_belief(b) for b in rng.dirichlet(np.full(8, 0.4), size=30)]
    for b in beliefs[:12]:
        state.tree.add(*b)
    for b in beliefs[12:]:
        state.visited.append(*b)
    twin = AlphaSet(state.alphas.active.T.copy(), state.alphas.actions[: state.alphas.k])
    listed = [state.tree[i] for i in range(len(state.tree))] + beliefs[12:]
    twin.prune(belief_matrix(listed, 8))
    state.prune_lower()
    assert state.alphas.k == twin.k < 63
    np.testing.assert_array_equal(state.alphas.active, twin.active)


@pytest.mark.parametrize("horizon", [None, 7])
def test_the_informed_bound_iterates_as_its_sweeps_one_by_one(horizon: int | None) -> None:
    pm = prepare(_random_model(9, n_s=7))
    got, sweeps, residual = fib_upper_bound(pm, epsilon=1e-5, horizon=horizon)
    start = 0.0 if horizon is not None else max(float(pm.R.max()), 0.0) / (1.0 - pm.discount)
    want = np.full((pm.n_actions, pm.n_states), start)
    count, step = 0, np.inf
    while (horizon is None and step >= 1e-5) or count < (horizon or 0):
        new = reference.fib_backup(pm, want)
        step = float(np.max(np.abs(new - want)))
        want = new
        count += 1
    assert sweeps == count
    assert np.isclose(residual, step, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_the_points_by_state_are_the_transpose_of_the_point_rows() -> None:
    rng = np.random.default_rng(10)
    ps = PointSet(rng.uniform(5, 10, size=9))
    for i, p in enumerate(rng.dirichlet(np.full(9, 0.3), size=20)):
        p[p < 0.1] = 0.0
        ps.set(i, *sparse_belief(p / p.sum()), 1.0)
    indptr, rows, data = _points_by_state(ps.indptr, ps.indices, ps.data, ps.n, 9)
    csc = sp.csr_array(
        (ps.data[: ps.nnz], ps.indices[: ps.nnz], ps.indptr[: ps.n + 1]), shape=(ps.n, 9)
    ).tocsc()
    np.testing.assert_array_equal(indptr, csc.indptr)
    np.testing.assert_array_equal(rows, csc.indices)
    np.testing.assert_array_equal(data, csc.data)


def test_a_pruning_of_the_points_that_would_end_past_the_deadline_is_skipped() -> None:
    state = _state(tiger())
    lo, _ = state.backup_root(1e-3)
    for _ in range(4):
        state.trial(lo + 1e-3, 30, 1e-3)
    n, delta = state.points.n, state.points.delta[: state.points.n].copy()
    state.points_speed = 1.0  # a second per (point × entry): any pruning is too slow
    assert not state.prune_points(time.perf_counter() + 1.0)
    assert state.points.n == n
    np.testing.assert_array_equal(state.points.delta[:n], delta)
    assert state.prune_points()  # no deadline: it runs, and measures its speed anew
    assert state.points_speed < 1.0


def test_a_time_limited_solve_of_a_larger_model_stops_near_its_limit(
    shared_pomdp_dir: Path,
) -> None:
    # TagAvoid (870 states): each trial and sweep is one kernel call, given a number of
    # look-aheads from the speed of the last call; the prunings are skipped when they would
    # end past the limit. Loose bound here; the benchmark note has the precise overshoot.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ProbabilityNormalisedWarning)  # rows at 1 ± 1e-6
        model = read_pomdp(shared_pomdp_dir / "TagAvoid.pomdp")
    # the kernels compiled (or loaded) for this model before timing: on a cold cache the
    # compilation would count against the limit
    make_solver("sarsop", max_trials=2).solve(model)
    limit = 1.5
    start = time.perf_counter()
    sol = make_solver("sarsop", time_limit=limit).solve(model)
    assert time.perf_counter() - start < limit + 0.5
    assert not sol.stats.converged
    assert sol.lower is not None and sol.upper is not None and sol.lower <= sol.upper
