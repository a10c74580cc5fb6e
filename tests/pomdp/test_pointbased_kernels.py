"""The numba kernels of the point-based solvers against plain-NumPy references."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from pomdp_oracle import random_sparse

from twolayer.pomdp import reference
from twolayer.pomdp.model import POMDP
from twolayer.pomdp.reference import fib_backup, sawtooth_reference
from twolayer.pomdp.solvers._lookahead import Lookahead
from twolayer.pomdp.solvers._pointbased import (
    AlphaSet,
    PointSet,
    Scratch,
    _blind_kernel,
    _fib_kernel,
    _respace_rows,
    backed_vector,
    belief_matrix,
    blind_lower_bound,
    expand,
    fib_upper_bound,
    l1_distances,
    prepare,
    sawtooth,
    sparse_belief,
)


def _random_model(
    seed: int, n_s: int = 7, n_a: int = 3, n_z: int = 4, sparse: bool = False
) -> POMDP:
    return random_sparse(seed, n_s, n_a, n_z, sparse)


def _dense(model: POMDP) -> tuple[np.ndarray, np.ndarray]:
    T = np.stack([sp.csr_array(model.T[a]).toarray() for a in range(model.n_actions)])
    O = np.stack([sp.csr_array(model.O[a]).toarray() for a in range(model.n_actions)])
    return T, O


def test_numba_sawtooth_equals_the_numpy_reference() -> None:
    rng = np.random.default_rng(1)
    n_s = 6
    corner = rng.uniform(5, 10, size=n_s)
    points = rng.dirichlet(np.full(n_s, 0.4), size=15)
    points[points < 0.1] = 0.0
    points /= points.sum(axis=1, keepdims=True)
    values = points @ corner - rng.uniform(0, 3, size=15)
    beliefs = rng.dirichlet(np.full(n_s, 0.6), size=40) * rng.uniform(0.1, 1, size=(40, 1))
    assert np.allclose(
        sawtooth(beliefs, corner, points, values),
        sawtooth_reference(beliefs, corner, points, values),
    )


def test_sawtooth_is_exact_at_its_points_and_at_the_corners() -> None:
    rng = np.random.default_rng(2)
    corner = np.array([4.0, 6.0, 5.0])
    points = rng.dirichlet(np.ones(3), size=5)
    values = points @ corner - 1.0
    assert np.allclose(sawtooth(points, corner, points, values), values)
    assert np.allclose(sawtooth(np.eye(3), corner, points, values), corner)


def test_sawtooth_of_an_unnormalised_belief_scales_with_its_mass() -> None:
    corner = np.array([2.0, 3.0])
    points = np.array([[0.5, 0.5]])
    values = np.array([1.0])
    b = np.array([0.3, 0.7])
    assert np.allclose(
        sawtooth(0.4 * b, corner, points, values), 0.4 * sawtooth(b, corner, points, values)
    )


@pytest.mark.parametrize("sparse", [False, True])
def test_expand_gives_the_unnormalised_successors(sparse: bool) -> None:
    model = _random_model(3, sparse=sparse)
    pm = prepare(model)
    T, O = _dense(model)
    b = np.random.default_rng(4).dirichlet(np.ones(model.n_states))
    ch = expand(pm, *sparse_belief(b), Scratch(pm))
    for a in range(model.n_actions):
        for o in range(model.n_observations):
            tau = (b @ T[a]) * O[a][:, o]
            got = np.zeros(model.n_states)
            got[ch.states] = ch.weights[:, a * model.n_observations + o]
            assert np.allclose(got, tau)
    assert np.allclose(ch.probs.sum(axis=1), 1.0)
    assert np.allclose(ch.rewards, model.R @ b)


@pytest.mark.parametrize("sparse", [False, True])
def test_fused_lookahead_equals_the_numpy_path(sparse: bool) -> None:
    model = _random_model(5, sparse=sparse)
    pm = prepare(model)
    rng = np.random.default_rng(6)
    n_s, n_z = model.n_states, model.n_observations
    alphas = AlphaSet(rng.normal(size=(9, n_s)), rng.integers(0, 3, size=9))
    fib, _, _ = fib_upper_bound(pm, epsilon=1e-6)
    look = Lookahead(pm, alphas, fib)
    corner = fib.max(axis=0)
    pts = rng.dirichlet(np.full(n_s, 0.5), size=6)
    vals = pts @ corner - rng.uniform(0.5, 2, size=6)
    for i, (p, v) in enumerate(zip(pts, vals, strict=True)):
        look.points.set(i, *sparse_belief(p), float(v))
    b = rng.dirichlet(np.ones(n_s))
    lo, up, best, probs, rewards, q_lo, q_up = look(*sparse_belief(b))
    ref_lo, ref_up, ref_probs = reference.lookahead(pm, alphas.active, fib, pts, vals, b)
    ch = expand(pm, *sparse_belief(b), Scratch(pm))
    taus = np.zeros((ch.weights.shape[1], n_s))
    taus[:, ch.states] = ch.weights.T
    live = ref_probs > 0
    assert np.allclose(lo[:-1][live], ref_lo[live])
    assert np.allclose(up[:-1][live], ref_up[live])
    assert np.isclose(lo[-1], np.max(alphas.active.T @ b))
    assert np.allclose(probs, ref_probs)
    assert np.allclose(q_lo, rewards + 0.9 * lo[:-1].reshape(-1, n_z).sum(axis=1))
    assert np.allclose(q_up, rewards + 0.9 * up[:-1].reshape(-1, n_z).sum(axis=1))
    chosen = np.flatnonzero(live)
    assert np.allclose(
        (taus[chosen] * alphas.active.T[best[:-1][chosen]]).sum(axis=1), lo[:-1][chosen]
    )


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_fused_lookahead_sawtooth_with_sparse_points_equals_the_reference(seed: int) -> None:
    # Sparse points far below the corners: the sawtooth binds under the informed cap, and
    # children often have no mass at a point's heaviest state.
    model = _random_model(seed, n_s=9, n_z=5)
    pm = prepare(model)
    rng = np.random.default_rng(seed)
    n_s = model.n_states
    fib, _, _ = fib_upper_bound(pm, epsilon=1e-6)
    look = Lookahead(pm, AlphaSet(rng.normal(size=(3, n_s)), np.zeros(3, dtype=np.int64)), fib)
    corner = fib.max(axis=0)
    pts = rng.dirichlet(np.full(n_s, 0.3), size=25)
    pts[pts < 0.08] = 0.0
    pts /= pts.sum(axis=1, keepdims=True)
    vals = pts @ corner - rng.uniform(2.0, 6.0, size=25)
    for i, (p, v) in enumerate(zip(pts, vals, strict=True)):
        look.points.set(i, *sparse_belief(p), float(v))
    for _ in range(5):
        b = rng.dirichlet(np.full(n_s, 0.5))
        up = look(*sparse_belief(b))[1]
        ch = expand(pm, *sparse_belief(b), Scratch(pm))
        taus = np.zeros((ch.weights.shape[1] + 1, n_s))
        taus[:-1, ch.states] = ch.weights.T
        taus[-1] = b
        saw = sawtooth_reference(taus, corner, pts, vals)
        cap = np.max(taus @ fib.T, axis=1)
        live = np.append(ch.probs.ravel() > 0, True)
        assert np.allclose(up[live], np.minimum(saw, cap)[live])
        assert np.any(saw[live] < cap[live] - 1e-6)


def test_backed_vector_has_the_value_the_backup_promised() -> None:
    model = _random_model(7)
    pm = prepare(model)
    T, O = _dense(model)
    rng = np.random.default_rng(8)
    alphas = AlphaSet(rng.normal(size=(5, model.n_states)), np.zeros(5, dtype=int))
    chosen = rng.integers(0, 5, size=model.n_observations)
    a = 1
    vec = backed_vector(pm, a, chosen, alphas.active)
    manual = model.R[a] + 0.9 * sum(
        T[a] @ (O[a][:, o] * alphas.active[:, k]) for o, k in enumerate(chosen)
    )
    assert np.allclose(vec, manual)


def test_blind_vectors_are_the_fixed_point_of_repeating_one_action() -> None:
    model = _random_model(9)
    pm = prepare(model)
    T, _ = _dense(model)
    alpha = blind_lower_bound(pm, tol=1e-10)
    for a in range(model.n_actions):
        assert np.allclose(alpha[a], model.R[a] + 0.9 * T[a] @ alpha[a], atol=1e-8)


def test_fib_backup_matches_its_formula_written_as_loops() -> None:
    model = _random_model(10, n_s=4, n_a=2, n_z=3)
    pm = prepare(model)
    T, O = _dense(model)
    alpha = np.random.default_rng(11).normal(size=(2, 4))
    want = np.zeros_like(alpha)
    for a in range(2):
        for s in range(4):
            total = 0.0
            for o in range(3):
                total += max(
                    sum(T[a, s, t] * O[a, t, o] * alpha[b, t] for t in range(4)) for b in range(2)
                )
            want[a, s] = model.R[a, s] + 0.9 * total
    assert np.allclose(fib_backup(pm, alpha), want)


@pytest.mark.parametrize("sparse", [False, True])
def test_numba_fib_sweep_equals_the_numpy_backup(sparse: bool) -> None:
    pm = prepare(_random_model(18, n_s=9, n_a=3, n_z=4, sparse=sparse))
    alpha = np.random.default_rng(19).normal(size=(3, 9))
    got = _fib_kernel(pm.kernel, np.ascontiguousarray(alpha.T), 0.9)
    assert np.allclose(got, fib_backup(pm, alpha))


@pytest.mark.parametrize("sparse", [False, True])
def test_numba_blind_sweeps_equal_scipys_products_to_the_last_bit(sparse: bool) -> None:
    pm = prepare(_random_model(20, n_s=9, n_a=3, n_z=4, sparse=sparse))
    alpha = np.random.default_rng(21).normal(size=(3, 9))
    got, sweeps, converged = _blind_kernel(pm.kernel, alpha, pm.discount, 0.0, 25)
    assert (sweeps, converged) == (25, False)
    np.testing.assert_array_equal(got, reference.blind_sweeps(pm, alpha, 25))
    _, sweeps, converged = _blind_kernel(pm.kernel, alpha, pm.discount, 1e-6, 5000)
    assert converged and sweeps < 5000


def test_l1_distance_of_sparse_beliefs() -> None:
    rng = np.random.default_rng(12)
    dense = rng.dirichlet(np.full(8, 0.3), size=5)
    dense[dense < 0.05] = 0.0
    dense /= dense.sum(axis=1, keepdims=True)
    mat = belief_matrix([sparse_belief(b) for b in dense], 8)
    b = rng.dirichlet(np.ones(8))
    assert np.allclose(l1_distances(mat, *sparse_belief(b)), np.abs(dense - b).sum(axis=1))


def test_pruning_keeps_the_value_at_every_listed_belief() -> None:
    rng = np.random.default_rng(13)
    alphas = AlphaSet(rng.normal(size=(40, 5)), np.arange(40) % 3)
    beliefs = [sparse_belief(b) for b in rng.dirichlet(np.ones(5), size=6)]
    before = [alphas.value(*b) for b in beliefs]
    alphas.prune(beliefs)
    assert alphas.k <= 6
    assert np.allclose([alphas.value(*b) for b in beliefs], before)


def _point_set(seed: int, n_s: int = 5, n: int = 30) -> tuple[PointSet, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    corner = rng.uniform(5, 10, size=n_s)
    ps = PointSet(corner)
    points = rng.dirichlet(np.full(n_s, 0.5), size=n)
    values = points @ corner - rng.uniform(0, 4, size=n)
    for i, (p, v) in enumerate(zip(points, values, strict=True)):
        ps.set(i, *sparse_belief(p), float(v))
    return ps, points, values


def _saw(ps: PointSet, beliefs: np.ndarray) -> np.ndarray:
    n_s = beliefs.shape[1]
    rows, cols = np.nonzero(beliefs.T)
    weights = np.zeros((rows.shape[0], beliefs.shape[0]))
    weights[np.arange(rows.shape[0]), cols] = beliefs[cols, rows]

    class _S:
        table = np.zeros((n_s, beliefs.shape[0]))
        ratios = np.zeros(beliefs.shape[0])

    return ps.value(rows.astype(np.int64), weights, _S())  # type: ignore[arg-type]


def test_pruning_upper_points_leaves_the_sawtooth_unchanged() -> None:
    ps, _, _ = _point_set(14)
    beliefs = np.random.default_rng(15).dirichlet(np.ones(5), size=200)
    before = _saw(ps, beliefs)
    dropped = ps.prune(5)
    assert dropped > 0
    assert ps.n == 30 - dropped
    assert np.allclose(_saw(ps, beliefs), before)


def test_lowering_the_corners_keeps_every_point_value() -> None:
    ps, points, values = _point_set(16)
    lower = ps.corner - np.random.default_rng(17).uniform(0, 1, size=5)
    ps.lower_corners(lower)
    assert np.allclose(ps.corner, lower)
    assert np.all(_saw(ps, points) <= values + 1e-9)
    assert np.allclose(_saw(ps, np.eye(5)), lower)


def _lookahead_with_points(seed: int) -> tuple[Lookahead, np.ndarray, np.ndarray]:
    model = _random_model(seed, n_s=8, n_z=4, sparse=True)
    pm = prepare(model)
    rng = np.random.default_rng(seed)
    fib, _, _ = fib_upper_bound(pm, epsilon=1e-6)
    look = Lookahead(pm, AlphaSet(rng.normal(size=(4, 8)), np.zeros(4, dtype=np.int64)), fib)
    pts = rng.dirichlet(np.full(8, 0.4), size=12)
    pts[pts < 0.05] = 0.0
    pts /= pts.sum(axis=1, keepdims=True)
    vals = pts @ look.points.corner - rng.uniform(0.5, 3.0, size=12)
    for i, (p, v) in enumerate(zip(pts, vals, strict=True)):
        look.points.set(i, *sparse_belief(p), float(v))
    return look, pts, vals


def _point_values(ps: PointSet) -> np.ndarray:
    rows = np.repeat(np.arange(ps.n), np.diff(ps.indptr[: ps.n + 1]))
    cb = np.zeros(ps.n)
    np.add.at(cb, rows, ps.corner[ps.indices[: ps.nnz]] * ps.data[: ps.nnz])
    return ps.delta[: ps.n] + cb


def test_corner_round_backs_up_each_corner_in_turn_and_keeps_the_point_values() -> None:
    look, _, vals = _lookahead_with_points(20)
    ps = look.points
    n_s = look.pm.n_states
    # The round in order is the same as one corner backup after another (Gauss-Seidel).
    want = ps.corner.copy()
    twin, _, _ = _lookahead_with_points(20)
    for s in range(n_s):
        q_up = twin(np.array([s]), np.ones(1))[6]
        new = min(twin.points.corner[s], float(q_up.max()))
        corner = twin.points.corner.copy()
        corner[s] = new
        twin.points.lower_corners(corner)
        want[s] = new
    lowered = look.corner_round(np.arange(n_s), deadline=float("inf"))
    assert lowered == int(np.count_nonzero(want < _lookahead_with_points(20)[0].points.corner))
    assert lowered > 0
    assert np.allclose(ps.corner, want)
    assert np.allclose(_point_values(ps), vals)


def test_sampled_successor_is_the_child_of_a_possible_observation() -> None:
    look, _, _ = _lookahead_with_points(21)
    rng = np.random.default_rng(22)
    b = sparse_belief(rng.dirichlet(np.ones(8)))
    probs = look(*b)[3].reshape(look.pm.n_actions, -1)
    counts = np.zeros(probs.shape[1])
    for _ in range(400):
        o, idx, val = look.sample_child(*b, 1, rng)
        counts[o] += 1
        assert probs[1, o] > 0.0
    want_idx, want_val = look.child(*b, 1, o)
    assert np.array_equal(idx, want_idx) and np.allclose(val, want_val)
    assert np.abs(counts / 400 - probs[1]).max() < 0.1


def test_observation_rows_list_exactly_the_possible_observations() -> None:
    pm = prepare(_random_model(23, sparse=True))
    rows = sp.csr_array(
        (pm.o_data, pm.o_indices, pm.o_indptr),
        shape=(pm.n_actions * pm.n_states, pm.n_observations),
    )
    assert np.array_equal(rows.toarray(), pm.O.reshape(-1, pm.n_observations))
    assert np.all(pm.o_data > 0.0)


@pytest.mark.parametrize(("old", "new", "k"), [(6, 10, 4), (10, 6, 5), (7, 7, 7), (9, 30, 9)])
def test_rows_are_respaced_in_place_as_the_reference_moves_them(old: int, new: int, k: int) -> None:
    n_rows = 8
    flat = np.random.default_rng(old * new).normal(size=n_rows * max(old, new))
    want = reference.respace_rows(flat[: n_rows * old].copy(), n_rows, old, new, k)
    got = flat.copy()
    _respace_rows(got, n_rows, old, new, k)
    np.testing.assert_array_equal(
        got[: n_rows * new].reshape(n_rows, new)[:, :k], want.reshape(n_rows, new)[:, :k]
    )


@pytest.mark.parametrize(("n_s", "extra"), [(4, 60), (3000, 2990)])
def test_the_lower_bound_set_grows_keeps_and_hands_over_its_vectors_unchanged(
    n_s: int, extra: int
) -> None:
    rng = np.random.default_rng(n_s)
    alphas = AlphaSet(rng.normal(size=(3, n_s)), np.zeros(3, dtype=np.int64))
    vectors = list(alphas.active.T.copy())
    for i in range(extra):
        vectors.append(rng.normal(size=n_s))
        alphas.add(vectors[-1], i % 4)
    assert alphas.vt.flags.owndata
    np.testing.assert_array_equal(alphas.active, np.array(vectors).T)
    which = np.sort(rng.choice(alphas.k, size=alphas.k - 7, replace=False))
    alphas.keep(which)
    got, actions = alphas.policy_arrays(release=True)
    np.testing.assert_array_equal(got, np.array(vectors)[which])
    np.testing.assert_array_equal(actions, (which - 3) % 4 * (which >= 3))
    assert not got.flags.writeable
    # A large set (above 8e6 entries) hands over its own storage: no copy is made.
    assert got.flags.f_contiguous == (n_s * which.shape[0] > 8_000_000)
