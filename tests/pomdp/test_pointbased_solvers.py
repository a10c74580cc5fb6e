"""PBVI, Perseus and the SARSOP-style solver: valid bounds, convergence, sparse models."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from pomdp_oracle import SMALL_PROBLEMS, TIGER_BRACKET, tiger

from twolayer.errors import InputError
from twolayer.pomdp.model import POMDP
from twolayer.pomdp.policy import AlphaVectorPolicy
from twolayer.pomdp.solvers import make_solver

LOWER_SOLVERS = {
    "pbvi": {"expansions": 4},
    "perseus": {"n_beliefs": 200},
    "sarsop": {"epsilon": 0.05},
}


@pytest.mark.parametrize(
    ("name", "model", "bracket"), SMALL_PROBLEMS, ids=[s[0] for s in SMALL_PROBLEMS]
)
@pytest.mark.parametrize("solver", sorted(LOWER_SOLVERS))
def test_lower_bounds_never_exceed_the_exact_value(
    solver: str, name: str, model: POMDP, bracket: tuple[float, float]
) -> None:
    sol = make_solver(solver, **LOWER_SOLVERS[solver]).solve(model)
    assert sol.lower is not None
    assert sol.lower <= bracket[1] + 1e-9
    assert np.isclose(sol.policy.value(model.start), sol.lower)
    assert isinstance(sol.policy, AlphaVectorPolicy)
    # Not trivially low: within a few units of the optimum on these small problems.
    assert sol.lower >= bracket[0] - 0.5


@pytest.mark.parametrize(
    ("name", "model", "bracket"), SMALL_PROBLEMS, ids=[s[0] for s in SMALL_PROBLEMS]
)
def test_sarsop_upper_bound_never_falls_below_the_exact_value(
    name: str, model: POMDP, bracket: tuple[float, float]
) -> None:
    for trials in (0, 3, 30):
        sol = make_solver("sarsop", max_trials=trials).solve(model)
        assert sol.upper is not None and sol.lower is not None
        assert sol.upper >= bracket[0] - 1e-9
        assert sol.lower <= bracket[1] + 1e-9


@pytest.mark.parametrize(
    ("name", "model", "bracket"), SMALL_PROBLEMS, ids=[s[0] for s in SMALL_PROBLEMS]
)
@pytest.mark.parametrize("mode", ["tree", "policy", "mixed"])
def test_sarsop_lower_sweeps_keep_both_bounds_valid(
    mode: str, name: str, model: POMDP, bracket: tuple[float, float]
) -> None:
    for sweep in (0.0, 3.0):
        sol = make_solver("sarsop", max_trials=20, lower_sweep=sweep, sweep_mode=mode).solve(model)
        assert sol.upper is not None and sol.lower is not None
        assert sol.lower <= bracket[1] + 1e-9
        assert sol.upper >= bracket[0] - 1e-9
        assert np.isclose(sol.policy.value(model.start), sol.lower)


def test_sarsop_closes_the_gap_on_tiger_and_brackets_the_optimum() -> None:
    sol = make_solver("sarsop", epsilon=1e-3, max_trials=20_000).solve(tiger())
    assert sol.stats.converged
    assert sol.upper is not None and sol.lower is not None
    assert sol.upper - sol.lower <= 1e-3
    low, high = TIGER_BRACKET
    assert sol.lower <= high + 1e-9 and sol.upper >= low - 1e-9
    assert sol.stats.residual == pytest.approx(sol.upper - sol.lower)
    assert sol.stats.extra["belief_points"] >= 1


def test_sarsop_gap_shrinks_with_more_trials() -> None:
    gaps = []
    for trials in (1, 10, 40):
        sol = make_solver("sarsop", max_trials=trials).solve(tiger())
        assert sol.upper is not None and sol.lower is not None
        gaps.append(sol.upper - sol.lower)
    assert gaps[0] > gaps[1] > gaps[2]


def test_tiger_policy_listens_at_the_start_and_opens_when_sure() -> None:
    policy = make_solver("sarsop", epsilon=0.01).solve(tiger()).policy
    assert policy.action(np.array([0.5, 0.5])) == 0
    assert policy.action(np.array([0.001, 0.999])) == 1
    assert policy.action(np.array([0.999, 0.001])) == 2


def test_shared_tiger_file_solves_to_the_known_optimum(shared_pomdp_dir: Path) -> None:
    from twolayer.pomdp.io import read_pomdp

    sol = make_solver("sarsop").solve(read_pomdp(shared_pomdp_dir / "tiger.95.POMDP"))
    assert sol.lower is not None and sol.upper is not None
    assert sol.lower <= 19.3714 <= sol.upper + 1e-3
    assert sol.upper - sol.lower <= 1e-3


def _sparse_chain(n: int) -> POMDP:
    """A noisy corridor of ``n`` cells (move left/right, slip 0.1; goal at the right end
    pays 1 and restarts; a noisy 'at goal' sensor), stored sparse."""
    rows, cols, vals = [], [], []
    mats = []
    for step in (-1, 1):
        rows, cols, vals = [], [], []
        for s in range(n):
            if s == n - 1:
                rows.append(s), cols.append(0), vals.append(1.0)
                continue
            t = min(max(s + step, 0), n - 1)
            rows += [s, s]
            cols += [t, s]
            vals += [0.9, 0.1]
        mats.append(sp.csr_array((vals, (rows, cols)), shape=(n, n)))
    obs = np.full((n, 2), [0.8, 0.2])
    obs[-1] = [0.2, 0.8]
    O = [sp.csr_array(obs) for _ in range(2)]
    R = np.zeros((2, n))
    R[:, -1] = 1.0
    start = np.zeros(n)
    start[: n // 4] = 1.0 / (n // 4)
    return POMDP(tuple(mats), tuple(O), R, 0.95, start)


def test_sparse_model_solves_without_densifying_a_transition_matrix(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    n = 400
    model = _sparse_chain(n)
    assert model.is_sparse
    real = sp.csr_array.toarray

    def guarded(self: sp.csr_array, *args: object, **kwargs: object) -> np.ndarray:
        assert self.shape != (n, n), "an (S, S) matrix was made dense"
        return real(self, *args, **kwargs)

    monkeypatch.setattr(sp.csr_array, "toarray", guarded)
    monkeypatch.setattr(sp.csr_array, "todense", guarded)
    results = {}
    for name, opts in (
        ("sarsop", {"max_trials": 20}),
        ("pbvi", {"expansions": 2}),
        ("perseus", {"n_beliefs": 50}),
    ):
        sol = make_solver(name, **opts).solve(model)
        assert sol.lower is not None
        results[name] = sol
    fib = make_solver("fib", epsilon=1e-4).solve(model)  # as SARSOP's own start
    sarsop = results["sarsop"]
    assert fib.upper is not None and sarsop.upper is not None and sarsop.lower is not None
    assert sarsop.lower <= sarsop.upper <= fib.upper + 1e-9
    for sol in results.values():
        assert sol.lower is not None and sol.lower <= sarsop.upper + 1e-9


def test_sparse_and_dense_models_give_the_same_sarsop_bounds() -> None:
    dense = _sparse_chain(30).to_dense()
    a = make_solver("sarsop", max_trials=15).solve(dense)
    b = make_solver("sarsop", max_trials=15).solve(dense.to_sparse())
    assert a.lower == pytest.approx(b.lower)
    assert a.upper == pytest.approx(b.upper)


@pytest.mark.parametrize("name", ["pbvi", "perseus", "sarsop"])
def test_same_seed_gives_the_same_policy(name: str) -> None:
    model = SMALL_PROBLEMS[1][1]
    opts = {"pbvi": {"expansions": 3}, "perseus": {"n_beliefs": 60}, "sarsop": {"max_trials": 15}}[
        name
    ]
    a = make_solver(name, seed=3, **opts).solve(model)
    b = make_solver(name, seed=3, **opts).solve(model)
    assert np.array_equal(a.policy.vectors, b.policy.vectors)


def test_pbvi_improves_as_the_belief_set_grows() -> None:
    small = make_solver("pbvi", expansions=0).solve(tiger())
    large = make_solver("pbvi", expansions=5).solve(tiger())
    assert small.lower is not None and large.lower is not None
    assert large.stats.extra["belief_points"] > small.stats.extra["belief_points"]
    assert large.lower > small.lower


def test_perseus_values_never_decrease_over_stages() -> None:
    values = [
        make_solver("perseus", n_beliefs=100, horizon=h).solve(tiger()).lower for h in (1, 5, 20)
    ]
    assert values[0] is not None and values[1] is not None and values[2] is not None
    assert values[0] <= values[1] <= values[2]
    assert values[2] > values[0]


@pytest.mark.parametrize(
    ("name", "options", "message"),
    [
        ("sarsop", {"epsilon": -1.0}, "epsilon"),
        ("sarsop", {"time_limit": 0.0}, "time_limit"),
        ("sarsop", {"lower_sweep": -1.0}, "lower_sweep"),
        ("sarsop", {"sweep_mode": "random"}, "sweep_mode"),
        ("sarsop", {"corner_ratio": -1.0}, "corner_ratio"),
        ("pbvi", {"horizon": 0}, "horizon"),
        ("perseus", {"n_beliefs": 0}, "n_beliefs"),
    ],
)
def test_bad_options_are_input_errors(name: str, options: dict, message: str) -> None:
    with pytest.raises(InputError, match=message):
        make_solver(name, **options).solve(tiger())


@pytest.mark.parametrize("name", sorted(LOWER_SOLVERS))
def test_undiscounted_models_are_refused(name: str) -> None:
    with pytest.raises(InputError, match="discount"):
        make_solver(name).solve(tiger().replace(discount=1.0))
