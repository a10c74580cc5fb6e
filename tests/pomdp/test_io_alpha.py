"""pomdp-solve's .alpha and .pg files, and the .npz model archive."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from twolayer.errors import InputError
from twolayer.pomdp import POMDP, AlphaVectorPolicy, PolicyGraph, make_solver
from twolayer.pomdp.io import (
    PGFormatError,
    load_npz,
    read_alpha,
    read_pg,
    read_pomdp,
    save_npz,
    write_alpha,
    write_pg,
)
from twolayer.pomdp.io.alpha import AlphaFormatError, parse_alpha, parse_pg


def test_alpha_round_trip_keeps_every_bit(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    policy = AlphaVectorPolicy(rng.normal(size=(5, 7)) * 1e3, [0, 2, 1, 1, 3])
    write_alpha(policy, tmp_path / "p.alpha")
    back = read_alpha(tmp_path / "p.alpha")
    np.testing.assert_array_equal(back.vectors, policy.vectors)
    np.testing.assert_array_equal(back.actions, policy.actions)


def test_alpha_file_layout_is_action_line_values_line_blank_line(tmp_path: Path) -> None:
    write_alpha(AlphaVectorPolicy([[1.5, -2.0], [0.25, 3.0]], [1, 0]), tmp_path / "p.alpha")
    assert (tmp_path / "p.alpha").read_text() == "1\n1.5 -2.0\n\n0\n0.25 3.0\n"


def test_pomdp_solve_alpha_file_is_read(shared_pomdp_dir: Path) -> None:
    policy = read_alpha(shared_pomdp_dir / "ejs1.initial.alpha")
    np.testing.assert_array_equal(policy.vectors, [[2.0, 1.0, 0.0]])
    np.testing.assert_array_equal(policy.actions, [0])


@pytest.mark.parametrize(
    ("text", "line", "message"),
    [
        ("", 1, "no alpha vectors"),
        ("0\n1.0 2.0\n\n1\n", 4, "without its line of values"),
        ("0 1\n1.0 2.0\n", 1, "action index alone"),
        ("0\n1.0 x\n", 2, "bad value"),
        ("0\n1.0 2.0\n\n1\n1.0\n", 5, "first vector has 2"),
        ("0\n1.0 nan\n", 2, "finite"),
        ("99999999999999999999\n1.0\n", 1, "action index alone"),
    ],
)
def test_malformed_alpha_files_name_the_line(text: str, line: int, message: str) -> None:
    with pytest.raises(AlphaFormatError) as err:
        parse_alpha(text, "p.alpha")
    assert (err.value.path, err.value.line) == ("p.alpha", line)
    assert message in err.value.message


def test_policy_graph_file_has_one_line_per_node_with_dashes_for_no_successor(
    tmp_path: Path,
) -> None:
    policy = AlphaVectorPolicy(np.zeros((3, 2)), [2, 0, 1])
    graph = PolicyGraph(policy, [[1, 2], [-1, 0], [2, -1]])
    write_pg(graph, tmp_path / "p.pg")
    assert (tmp_path / "p.pg").read_text() == "0 2 1 2\n1 0 - 0\n2 1 2 -\n"


SOLVED_GRAPHS = [
    ("tiger.95.POMDP", "incprune", {}),
    ("paint.95.POMDP", "incprune", {"horizon": 6}),
    ("cheese.95.POMDP", "witness", {"horizon": 4}),
    ("shuttle.95.POMDP", "incprune", {"horizon": 4}),
    ("4x3.95.POMDP", "witness", {"horizon": 3}),
]
"""Benchmark models and the exact solvers (with options) whose policy graphs are written."""


@pytest.mark.parametrize(
    ("name", "method", "options"), SOLVED_GRAPHS, ids=[g[0] for g in SOLVED_GRAPHS]
)
def test_a_solved_benchmark_graph_reads_back_with_and_without_its_policy(
    shared_pomdp_dir: Path, tmp_path: Path, name: str, method: str, options: dict[str, int]
) -> None:
    model = read_pomdp(shared_pomdp_dir / name)
    graph = make_solver(method, **options).solve(model).graph
    assert graph is not None
    write_pg(graph, tmp_path / "p.pg")
    nodes = read_pg(tmp_path / "p.pg")
    np.testing.assert_array_equal(nodes.actions, graph.policy.actions)
    np.testing.assert_array_equal(nodes.successors, graph.successors)
    assert nodes.successors.shape == (len(graph.policy), model.n_observations)
    assert nodes.successors.dtype == np.int64
    back = read_pg(tmp_path / "p.pg", graph.policy)
    assert isinstance(back, PolicyGraph) and back.policy is graph.policy
    np.testing.assert_array_equal(back.successors, graph.successors)


def test_the_shipped_tiger_graph_is_a_controller_whose_value_is_its_policy(
    shared_pomdp_dir: Path,
) -> None:
    model = read_pomdp(shared_pomdp_dir / "tiger.95.POMDP")
    policy = read_alpha(shared_pomdp_dir / "tiger.95.incprune.alpha")
    graph = read_pg(shared_pomdp_dir / "tiger.95.incprune.pg", policy)
    succ = graph.successors
    assert succ.shape == (9, 2) and np.all(succ >= 0)
    T, O, R, g = np.asarray(model.T), np.asarray(model.O), model.R, model.discount
    x = np.zeros_like(policy.vectors)
    for _ in range(800):  # 0.95^800 < 1e-17
        x = np.array(
            [
                R[a] + g * sum(T[a] @ (O[a][:, o] * x[succ[k, o]]) for o in range(2))
                for k, a in enumerate(policy.actions)
            ]
        )
    np.testing.assert_allclose(x, policy.vectors, atol=1e-6)


@pytest.mark.parametrize(
    ("stem", "nodes", "observations", "nones"),
    [("paint.95.h6.incprune", 24, 2, 3), ("cheese.95.h4.witness", 6, 7, 0)],
)
def test_the_shipped_finite_horizon_graphs_read_with_their_policies(
    shared_pomdp_dir: Path, stem: str, nodes: int, observations: int, nones: int
) -> None:
    policy = read_alpha(shared_pomdp_dir / f"{stem}.alpha")
    graph = read_pg(shared_pomdp_dir / f"{stem}.pg", policy)
    assert graph.successors.shape == (nodes, observations)
    assert int(np.count_nonzero(graph.successors == -1)) == nones
    text = (shared_pomdp_dir / f"{stem}.pg").read_text()
    assert text.count(" -") == nones


def test_node_ids_may_start_anywhere_and_skip_and_successors_become_rows() -> None:
    nodes = parse_pg("# a graph\n10 0 10 30\n\n  30 1 - 10  # the second node\n\n")
    np.testing.assert_array_equal(nodes.actions, [0, 1])
    np.testing.assert_array_equal(nodes.successors, [[0, 1], [-1, 0]])
    actions, successors = nodes
    assert not actions.flags.writeable and not successors.flags.writeable


@pytest.mark.parametrize(
    ("text", "line", "message"),
    [
        ("", 1, "no policy graph nodes in the file"),
        ("\n\n# only a comment\n", 1, "no policy graph nodes in the file"),
        ("0 1 0 0\n\n0 1\n", 3, "expected a node id, its action and a successor"),
        ("0 1 0 0\n1 1 0\n", 2, "1 successors, but the first node (line 1) has 2"),
        ("\n0 1 0 0\n1 1 1 1\n\n2 0 - 0 1\n", 5, "3 successors, but the first node (line 2)"),
        ("0 1 0 0\n1 1 0 5\n", 2, "successor 5 (observation 1) of node 1 is not a node id"),
        ("3 1 0 3\n", 1, "successor 0 (observation 0) of node 3 is not a node id"),
        ("0 1 0 x\n", 1, "successor 'x' (observation 1) of node 0 is neither a node id nor '-'"),
        ("0 1 -1 0\n", 1, "successor '-1' (observation 0) of node 0 is neither"),
        ("0 1 0 " + "9" * 19 + "\n", 1, "is neither a node id nor '-'"),
        ("0 -1 0 0\n", 1, "the action must be a non-negative integer"),
        ("0 - 0 0\n", 1, "the action must be a non-negative integer"),
        ("0 1.5 0 0\n", 1, "found '1.5'"),
        ("0 9999999999 0 0\n", 1, "at most 9 digits"),
        ("0 \u0661 0 0\n", 1, "the action must be a non-negative integer"),
        ("x 1 0 0\n", 1, "the node id must be a non-negative integer"),
        ("-1 1 0 0\n", 1, "the node id must be a non-negative integer"),
        ("0 1 0 0\n1 1 0 0\n1 0 1 1\n", 3, "duplicate node id 1 (also on line 2)"),
        ("0 1 0 0\n5 1 0 0\n2 0 5 2\n", 3, "node id 2 after node 5: the ids must increase"),
        ("0 1 0 0\n1 1\x000 0\n", 2, "the action must be a non-negative integer"),
    ],
)
def test_malformed_pg_files_name_the_line(text: str, line: int, message: str) -> None:
    with pytest.raises(PGFormatError) as err:
        parse_pg(text, "p.pg")
    assert (err.value.path, err.value.line) == ("p.pg", line)
    assert message in err.value.message
    assert str(err.value).startswith(f"p.pg:{line}: ")


def test_a_pg_file_that_is_not_utf8_names_the_line_of_the_first_bad_byte(
    tmp_path: Path,
) -> None:
    (tmp_path / "p.pg").write_bytes(b"0 1 0 0\n\n1 1 \xff 0\n")
    with pytest.raises(PGFormatError) as err:
        read_pg(tmp_path / "p.pg")
    assert (err.value.path, err.value.line) == (str(tmp_path / "p.pg"), 3)
    assert "not UTF-8" in err.value.message


def test_a_pg_file_must_fit_the_policy_read_with_it(tmp_path: Path) -> None:
    path = tmp_path / "p.pg"
    path.write_text("0 2 1 2\n1 0 - 0\n\n2 1 2 -\n")
    policy = AlphaVectorPolicy(np.zeros((3, 2)), [2, 0, 1])
    graph = read_pg(path, policy)
    np.testing.assert_array_equal(graph.successors, [[1, 2], [-1, 0], [2, -1]])
    with pytest.raises(PGFormatError) as err:
        read_pg(path, AlphaVectorPolicy(np.zeros((2, 2)), [2, 0]))
    assert err.value.line == 4 and "the file has 3 nodes, but the policy has 2" in str(err.value)
    with pytest.raises(PGFormatError) as err:
        read_pg(path, AlphaVectorPolicy(np.zeros((4, 2)), [2, 0, 1, 1]))
    assert err.value.path == str(path) and err.value.line is None
    assert "the file has 3 nodes, but the policy has 4 vectors" in err.value.message
    with pytest.raises(PGFormatError) as err:
        read_pg(path, AlphaVectorPolicy(np.zeros((3, 2)), [2, 1, 1]))
    assert err.value.line == 2
    assert "this node does action 0, but vector 1 of the policy does action 1" in str(err.value)


@settings(max_examples=100, deadline=None, database=None)
@given(st.lists(st.sampled_from(["0", "1", "2", "-", "-1", "x", "99" * 12, " ", "\n", "#"])))
def test_pg_reader_only_returns_graphs_or_input_errors(words: list[str]) -> None:
    try:
        nodes = parse_pg("".join(w if w == "\n" else w + " " for w in words), "f.pg")
    except InputError as exc:
        assert str(exc).startswith("f.pg:") and exc.line is not None
    else:
        k, z = nodes.successors.shape
        assert k == len(nodes.actions) >= 1 and z >= 1
        assert np.all((nodes.successors >= -1) & (nodes.successors < k))


def small_model(sparse: bool) -> POMDP:
    T = np.stack([np.eye(3), np.full((3, 3), 1 / 3)])
    O = np.stack([[[0.9, 0.1], [0.5, 0.5], [0.2, 0.8]]] * 2)
    R = np.array([[1.0, 0.0, -1.0], [0.5, 0.5, 0.5]])
    return POMDP.from_arrays(
        T,
        O,
        R,
        0.9,
        [0.2, 0.3, 0.5],
        states=("a", "b", "c"),
        actions=("stay", "jump"),
        observations=("x", "y"),
        sparse=sparse,
    )


@pytest.mark.parametrize("sparse", [False, True], ids=["dense", "sparse"])
def test_npz_round_trip_keeps_the_model_and_its_storage(tmp_path: Path, sparse: bool) -> None:
    model = small_model(sparse)
    save_npz(model, tmp_path / "m.npz")
    back = load_npz(tmp_path / "m.npz")
    assert back == model and back.is_sparse == sparse
    assert back.states == ("a", "b", "c") and back.observations == ("x", "y")
    assert read_pomdp(tmp_path / "m.npz") == model
    if sparse:
        assert all(sp.issparse(m) for m in back.T)


def test_a_broken_npz_is_an_input_error_naming_the_file(tmp_path: Path) -> None:
    (tmp_path / "m.npz").write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(InputError) as err:
        load_npz(tmp_path / "m.npz")
    assert err.value.path == str(tmp_path / "m.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(InputError, match="lacks the array"):
        load_npz(tmp_path / "other.npz")


@settings(max_examples=100, deadline=None, database=None)
@given(
    st.lists(st.sampled_from(["0", "1", "-1", "2.5", "x", "nan", "1e999", "99" * 12, " ", "\n"]))
)
def test_alpha_reader_only_returns_policies_or_input_errors(words: list[str]) -> None:
    try:
        policy = parse_alpha("".join(w if w == "\n" else w + " " for w in words), "f.alpha")
    except InputError as exc:
        assert str(exc).startswith("f.alpha")
    else:
        assert len(policy) >= 1
