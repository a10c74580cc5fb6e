"""The .POMDP reader and writer: every form of the format, errors, and the shared files."""

from __future__ import annotations

import gzip
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from twolayer.errors import InputError
from twolayer.pomdp import POMDP
from twolayer.pomdp.io import (
    POMDPFormatError,
    ProbabilityNormalisedWarning,
    format_pomdp,
    parse_pomdp,
    read_pomdp,
    write_pomdp,
)

TIGER = """\
# the tiger problem
discount: 0.95
values: reward
states: tiger-left tiger-right
actions: listen open-left open-right
observations: tiger-left tiger-right

start:
0.5 0.5

T:listen
identity

T:open-left
uniform

T:open-right
uniform

O:listen
0.85 0.15
0.15 0.85

O:open-left
uniform

O:open-right
uniform

R:listen : * : * : * -1
R:open-left : tiger-left : * : * -100
R:open-left : tiger-right : * : * 10
R:open-right : tiger-left : * : * 10
R:open-right : tiger-right : * : * -100
"""

SHARED_POMDP_DIR = Path(__file__).resolve().parents[2] / "data" / "pomdp"
"""The benchmark files (as in conftest.py; needed here at collection time)."""


def shared_pomdp_files() -> list[Path]:
    """Model files in the shared folder; empty if it is missing (then
    ``test_shared_folder_holds_every_benchmark_file`` fails and says so)."""
    if not SHARED_POMDP_DIR.is_dir():
        return []
    return sorted(
        p for p in SHARED_POMDP_DIR.iterdir() if p.name.lower().endswith((".pomdp", ".pomdp.gz"))
    )


PREAMBLE2 = "discount: 0.9\nvalues: reward\nstates: 2\nactions: 1\nobservations: 2\n"
"""Two states, one action, two observations; T and O below are filled by each test."""

IDENTITY_TO = "T: 0 identity\nO: 0 uniform\n"


def dense(m: POMDP, which: str) -> np.ndarray:
    stack = getattr(m, which)
    return np.stack([x.toarray() if sp.issparse(x) else np.asarray(x) for x in stack])


def parse_quiet(text: str) -> POMDP:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return parse_pomdp(text)


# ---- hand-checked values ------------------------------------------------------------------


def test_tiger_reads_as_written_in_the_file() -> None:
    m = parse_quiet(TIGER)
    assert m.states == ("tiger-left", "tiger-right")
    assert m.actions == ("listen", "open-left", "open-right")
    assert m.discount == 0.95
    np.testing.assert_array_equal(m.start, [0.5, 0.5])
    np.testing.assert_array_equal(dense(m, "T")[0], np.eye(2))
    np.testing.assert_array_equal(dense(m, "T")[1], np.full((2, 2), 0.5))
    np.testing.assert_array_equal(dense(m, "O")[0], [[0.85, 0.15], [0.15, 0.85]])
    np.testing.assert_array_equal(m.R, [[-1, -1], [-100, 10], [10, -100]])


def test_expected_reward_weights_next_state_and_observation_rewards() -> None:
    text = (
        PREAMBLE2
        + "T: 0 : 0\n0.25 0.75\nT: 0 : 1\n1.0 0.0\n"
        + "O: 0 : 0\n0.5 0.5\nO: 0 : 1\n0.2 0.8\n"
        + "R: 0 : 0 : 0 : * 4\n"  # s'=0 (p 0.25): 4 for both observations
        + "R: 0 : 0 : 1 : 0 10\n"  # s'=1 (p 0.75), o=0 (p 0.2): 10
        + "R: 0 : 0 : 1 : 1 -5\n"  # s'=1, o=1 (p 0.8): -5
        + "R: 0 : 1 : * : * 7\n"
    )
    m = parse_quiet(text)
    assert m.R[0, 0] == pytest.approx(0.25 * 4 + 0.75 * (0.2 * 10 + 0.8 * -5))
    assert m.R[0, 1] == 7.0


def test_last_matching_reward_entry_wins_for_each_cell() -> None:
    text = PREAMBLE2 + IDENTITY_TO + "R: * : * : * : * 3\nR: 0 : 1 : * : 1 -1\n"
    m = parse_quiet(text)
    # state 1 stays in 1; o uniform: half the time 3 (o=0), half -1 (o=1)
    assert m.R[0, 0] == 3.0
    assert m.R[0, 1] == pytest.approx(1.0)
    m2 = parse_quiet(PREAMBLE2 + IDENTITY_TO + "R: 0 : 1 : * : 1 -1\nR: * : * : * : * 3\n")
    np.testing.assert_array_equal(m2.R, [[3.0, 3.0]])


def test_constant_reward_over_a_row_is_kept_exactly() -> None:
    text = PREAMBLE2 + "T: 0\n0.1 0.9\n0.7 0.3\nO: 0 uniform\nR: 0 : 0 : * : * 0.3\n"
    m = parse_quiet(text)
    assert m.R[0, 0] == 0.3


def test_costs_are_negated_into_rewards() -> None:
    text = PREAMBLE2.replace("reward", "cost") + IDENTITY_TO + "R: 0 : 0 : * : * 5\n"
    assert parse_quiet(text).R[0, 0] == -5.0


def test_missing_discount_defaults_to_one_and_rewards_keyword_is_accepted() -> None:
    text = "values: rewards\nstates: 2\nactions: 1\nobservations: 2\n" + IDENTITY_TO
    assert parse_quiet(text).discount == 1.0


def test_preamble_lines_may_come_in_any_order() -> None:
    text = "observations: 2\nstates: a b\nvalues: reward\nactions: go\ndiscount: 0.5\n"
    m = parse_quiet(text + IDENTITY_TO)
    assert (m.states, m.actions, m.discount) == (("a", "b"), ("go",), 0.5)


# ---- start forms --------------------------------------------------------------------------

S3 = "discount: 0.9\nstates: x y z\nactions: 1\nobservations: 1\n"
BODY3 = "T: 0 identity\nO: 0 uniform\n"


@pytest.mark.parametrize(
    ("start", "expected"),
    [
        ("", [1 / 3, 1 / 3, 1 / 3]),
        ("start: uniform", [1 / 3, 1 / 3, 1 / 3]),
        ("start: 0.2 0.3 0.5", [0.2, 0.3, 0.5]),
        ("start:\n0.0\n1e-0\n0.0", [0, 1, 0]),
        ("start: z", [0, 0, 1]),
        ("start: 1", [0, 1, 0]),
        ("start include: x z", [0.5, 0, 0.5]),
        ("start include: 0 1", [0.5, 0.5, 0]),
        ("start exclude: y", [0.5, 0, 0.5]),
    ],
)
def test_every_start_form_gives_its_belief(start: str, expected: list[float]) -> None:
    m = parse_quiet(S3 + start + "\n" + BODY3)
    np.testing.assert_allclose(m.start, expected, rtol=0, atol=1e-15)


# ---- T and O forms ------------------------------------------------------------------------


def test_single_entries_rows_and_matrices_all_set_the_same_transitions() -> None:
    want = np.array([[0.1, 0.9], [0.6, 0.4]])
    tail = "O: * uniform\n"
    single = "T: a : x : x 0.1\nT: a : x : y 0.9\nT: a : y : x 0.6\nT: a : y : y 0.4\n"
    rows = "T: a : x\n0.1 0.9\nT: a : 1 0.6 0.4\n"
    matrix = "T: a\n0.1 0.9\n0.6 0.4\n"
    head = "discount: 0.9\nstates: x y\nactions: a\nobservations: 3\n"
    for body in (single, rows, matrix):
        np.testing.assert_array_equal(dense(parse_quiet(head + body + tail), "T")[0], want)


def test_wildcards_cover_every_action_and_state() -> None:
    head = "discount: 0.9\nstates: 3\nactions: 2\nobservations: 2\n"
    m = parse_quiet(head + "T: * : * : 2 1.0\nO: * : * : 1 1.0\n")
    T, O = dense(m, "T"), dense(m, "O")
    assert np.all(T[:, :, 2] == 1.0) and np.all(T[:, :, :2] == 0.0)
    assert np.all(O[:, :, 1] == 1.0)


def test_later_entries_override_earlier_ones_including_zeros() -> None:
    head = "discount: 0.9\nstates: 2\nactions: 1\nobservations: 2\n"
    body = "T: 0 uniform\nT: 0 : 0 : 1 0.0\nT: 0 : 0 : 0 1.0\nO: 0 : * : 0 1\nO: 0 identity\n"
    m = parse_quiet(head + body)
    np.testing.assert_array_equal(dense(m, "T")[0], [[1.0, 0.0], [0.5, 0.5]])
    np.testing.assert_array_equal(dense(m, "O")[0], np.eye(2))


def test_row_uniform_and_reset_rows() -> None:
    head = "discount: 0.9\nstates: 3\nactions: 1\nobservations: 1\nstart: 0.0 0.25 0.75\n"
    body = "T: 0 : 0 uniform\nT: 0 : 1 reset\nT: 0 : 2 : 2 1.0\nO: 0 uniform\n"
    T = dense(parse_quiet(head + body), "T")[0]
    np.testing.assert_array_equal(T, [[1 / 3, 1 / 3, 1 / 3], [0, 0.25, 0.75], [0, 0, 1]])


def test_reward_rows_and_matrices_are_read() -> None:
    head = "discount: 0.9\nstates: 2\nactions: 1\nobservations: 2\n" + IDENTITY_TO
    row = parse_quiet(head + "R: 0 : 0 : 0\n2 4\n")
    assert row.R[0, 0] == pytest.approx(3.0)
    matrix = parse_quiet(head + "R: 0 : 1\n9 9\n1 3\n")
    np.testing.assert_allclose(matrix.R, [[0.0, 2.0]])


def test_comments_exponents_and_colons_without_spaces() -> None:
    text = (
        "discount:9.5e-1 # comment\nvalues:reward\nstates:2#two\nactions:1\nobservations:1\n"
        "T:0:0:0 1E0\nT:0:1:1 10.0e-1\nO:0 uniform\nR:0:*:*:* 5E+2\n"
    )
    m = parse_quiet(text)
    assert m.discount == 0.95
    np.testing.assert_array_equal(m.R, [[500.0, 500.0]])


# ---- normalisation and errors -------------------------------------------------------------


def test_rows_within_tolerance_are_normalised_with_a_warning_naming_them() -> None:
    text = PREAMBLE2 + "T: 0 : 0\n0.333333 0.666666\nT: 0 : 1 : 1 1.0\nO: 0 uniform\n"
    with pytest.warns(ProbabilityNormalisedWarning) as record:
        m = parse_pomdp(text, "tiny.POMDP")
    warning = record[0].message
    assert isinstance(warning, ProbabilityNormalisedWarning)
    (row,) = warning.rows
    assert (row.kind, row.action, row.state, row.line) == ("T", 0, 0, 6)
    assert "tiny.POMDP" in str(warning) and "line 6" in str(warning)
    assert dense(m, "T")[0, 0].sum() == pytest.approx(1.0, abs=1e-15)


def test_rows_off_by_more_than_tolerance_are_an_error_naming_the_line() -> None:
    text = PREAMBLE2 + "T: 0 identity\nO: 0 : 0\n0.5 0.5\nO: 0 : 1\n0.5 0.6\n"
    with pytest.raises(POMDPFormatError) as err:
        parse_pomdp(text, "bad.POMDP")
    assert err.value.path == "bad.POMDP" and err.value.line == 9
    assert "sums to 1.1" in str(err.value)


def test_a_bad_row_of_a_matrix_is_located_at_its_own_line() -> None:
    text = PREAMBLE2 + "O: 0 uniform\nT: 0\n0.5 0.5\n  0.5 0.6\n"
    with pytest.raises(POMDPFormatError) as err:
        parse_pomdp(text)
    assert (err.value.line, err.value.column) == (9, 3)


def test_missing_rows_are_an_error() -> None:
    with pytest.raises(POMDPFormatError, match="no probabilities are given"):
        parse_pomdp(PREAMBLE2 + "T: 0 : 0 : 0 1.0\nO: 0 uniform\n")


@pytest.mark.parametrize(
    ("text", "line", "column", "message"),
    [
        (PREAMBLE2 + "T: 0 : 0 : 3 1.0\n", 6, 12, "out of range"),
        (PREAMBLE2 + "T: 0 : 0 : 1 x\n", 6, 14, "expected a number"),
        (PREAMBLE2 + "T: 0\n0.5 0.5\n0.5\n", 8, 4, "end of file"),
        (PREAMBLE2 + "T: 0 : 0\n0.5 0.5 0.5\n", 7, 9, "more numbers than it takes"),
        (
            PREAMBLE2 + "T: 0\n0.5 0.5 0.5\n0.5 0.5\n",
            7,
            9,
            "3 numbers on this line, but a row has 2",
        ),
        ("states:: 2\n", 1, 8, "states: a second ':'; expected a count or names"),
        (PREAMBLE2 + "T: go identity\n", 6, 4, "unknown action 'go'"),
        (PREAMBLE2 + "T: 0 : 0 : 1 1.5\n", 6, 14, "not a probability"),
        (PREAMBLE2 + "X: 0\n", 6, 1, "or a T:, O: or R: entry, found 'X'"),
        (PREAMBLE2 + "T 0 identity\n", 6, 1, "or a T:, O: or R: entry, found 'T'"),
        ("states: 2\nactions: 1\nT: 0 identity\n", 3, 1, "no 'observations:'"),
        ("discount: 2\n", 1, 11, "not in (0, 1]"),
        ("states: 2\nactions: 1\nobservations: 1\nstart: 0.5 0.6\n", 4, 1, "sum to 1.1"),
        (PREAMBLE2 + "discount: 0.5\n", 6, 1, "given twice"),
        (PREAMBLE2 + IDENTITY_TO + "discount: 0.5\n", 8, 1, "must come before"),
        ("states: a a\n", 1, 11, "given twice"),
        (PREAMBLE2 + "O: 0 : 0 reset\n", 6, 10, "only allowed in a T: row"),
    ],
)
def test_malformed_files_name_file_line_and_column(
    text: str, line: int, column: int, message: str
) -> None:
    with pytest.raises(POMDPFormatError) as err:
        parse_pomdp(text, "m.POMDP")
    assert (err.value.path, err.value.line, err.value.column) == ("m.POMDP", line, column)
    assert message in err.value.message
    assert str(err.value).startswith(f"m.POMDP:{line}:{column}: ")


def test_read_accepts_gzip_and_reports_a_broken_one(tmp_path: Path) -> None:
    (tmp_path / "t.POMDP.gz").write_bytes(gzip.compress(TIGER.encode()))
    assert read_pomdp(tmp_path / "t.POMDP.gz") == parse_quiet(TIGER)
    (tmp_path / "b.POMDP.gz").write_bytes(gzip.compress(TIGER.encode())[:40])
    with pytest.raises(POMDPFormatError, match="gzip"):
        read_pomdp(tmp_path / "b.POMDP.gz")


# ---- writer -------------------------------------------------------------------------------


def random_model(rng: np.random.Generator, n_s: int, n_a: int, n_z: int, sparse: bool) -> POMDP:
    def stochastic(rows: int, cols: int, keep: float) -> np.ndarray:
        m = rng.random((rows, cols)) * (rng.random((rows, cols)) < keep)
        m[np.arange(rows), rng.integers(0, cols, rows)] += 0.1
        return m / m.sum(axis=1, keepdims=True)

    T = np.stack([stochastic(n_s, n_s, 0.3) for _ in range(n_a)])
    O = np.stack([stochastic(n_s, n_z, 0.7) for _ in range(n_a)])
    R = rng.normal(size=(n_a, n_s)) * (rng.random((n_a, n_s)) < 0.8)
    start = stochastic(1, n_s, 0.5)[0]
    return POMDP.from_arrays(T, O, R, 0.9, start, sparse=sparse)


def test_write_then_read_gives_back_the_same_model_exactly(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    for model in (
        parse_quiet(TIGER),
        random_model(rng, 9, 3, 4, sparse=False),
        random_model(rng, 40, 2, 5, sparse=True),
    ):
        write_pomdp(model, tmp_path / "m.POMDP")
        back = read_pomdp(tmp_path / "m.POMDP")
        assert back == model
        assert back.states == model.states and back.actions == model.actions


def test_round_trip_through_gzip_keeps_a_large_sparse_model_sparse(tmp_path: Path) -> None:
    n_s = 2100
    nxt = (np.arange(n_s) + 1) % n_s
    T = [sp.csr_array((np.ones(n_s), (np.arange(n_s), nxt)), shape=(n_s, n_s))]
    O = [sp.csr_array(np.ones((n_s, 1)))]
    R = np.zeros((1, n_s))
    R[0, 5] = 1.25
    model = POMDP.from_arrays(T, O, R, 0.95)
    assert model.is_sparse
    write_pomdp(model, tmp_path / "big.POMDP.gz")
    back = read_pomdp(tmp_path / "big.POMDP.gz")
    assert back.is_sparse and back == model


def test_writer_uses_dense_rows_and_single_entries_by_density() -> None:
    n_s = 12
    T = np.eye(n_s)[None]
    O = np.full((1, n_s, 2), 0.5)
    text = format_pomdp(POMDP.from_arrays(T, O, np.zeros((1, n_s)), 0.9))
    assert "T: 0 : 3 : 3 1.0\n" in text  # one non-zero in twelve: a single entry
    assert "O: 0 : 3\n0.5 0.5\n" in text  # a full row: written as a row


def test_writer_refuses_names_the_format_cannot_hold() -> None:
    m = parse_quiet(TIGER).replace(states=("left side", "right"))
    with pytest.raises(InputError, match="left side"):
        format_pomdp(m)


# ---- the shared benchmark files -----------------------------------------------------------


def _table() -> dict[str, tuple[int, int, int, float]]:
    """S, A, O and discount of each file, from the table in SOURCES.md."""
    text = (SHARED_POMDP_DIR / "SOURCES.md").read_text()
    rows = {}
    for m in re.finditer(
        r"^\| `([^`]+)` \| (\d+) \| (\d+) \| (\d+) \| ([0-9.]+|\(none\)) \|", text, re.M
    ):
        discount = 1.0 if m[5] == "(none)" else float(m[5])
        rows[m[1]] = (int(m[2]), int(m[3]), int(m[4]), discount)
    return rows


def _load(path: Path) -> POMDP:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ProbabilityNormalisedWarning)
        return read_pomdp(path)


BROKEN = {"ejs7.POMDP": (22, "O: the row for action 1, next state 1 sums to 1.1")}
"""Files whose content is inconsistent: line of the error and its message."""


def test_shared_folder_holds_every_benchmark_file(shared_pomdp_dir: Path) -> None:
    names = {p.name for p in shared_pomdp_files()}
    assert len(names) == 61
    assert names == set(_table())


@pytest.mark.parametrize("path", shared_pomdp_files(), ids=lambda p: p.name)
def test_every_shared_file_loads_with_its_published_sizes(path: Path) -> None:
    if path.name in BROKEN:
        line, message = BROKEN[path.name]
        with pytest.raises(POMDPFormatError) as err:
            read_pomdp(path)
        assert err.value.line == line and message in err.value.message
        return
    model = _load(path)
    n_s, n_a, n_z, discount = _table()[path.name]
    assert (model.n_states, model.n_actions, model.n_observations) == (n_s, n_a, n_z)
    assert model.discount == discount
    assert model.is_sparse == (n_s > 2000)
    if path.name == "RockSample_7_8.pomdp.gz":
        # 12 545 states: sparse, a few transitions per row, start known up to the 8 rocks
        assert sum(m.nnz for m in model.T) < 4 * model.n_states * model.n_actions
        assert np.flatnonzero(model.start).size == 2**8


@pytest.mark.parametrize(
    "path",
    [
        p
        for p in shared_pomdp_files()
        if p.suffix != ".gz" and p.stat().st_size < 100_000 and p.name not in BROKEN
    ],
    ids=lambda p: p.name,
)
def test_every_small_shared_file_survives_a_write_and_read_exactly(path: Path) -> None:
    model = _load(path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a written file needs no normalisation
        back = parse_pomdp(format_pomdp(model))
    assert back == model
    assert (back.states, back.actions, back.observations) == (
        model.states,
        model.actions,
        model.observations,
    )


def test_bridge_repair_costs_become_negative_rewards(shared_pomdp_dir: Path) -> None:
    model = read_pomdp(shared_pomdp_dir / "bridge-repair.POMDP")
    assert model.R.max() <= 0.0 < -model.R.min()
