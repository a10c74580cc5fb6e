"""Policy files: APPL's .policy XML, the policy .npz, and the choice of format by suffix."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from twolayer.cli import pomdp as pomdp_cli
from twolayer.errors import InputError
from twolayer.pomdp import AlphaVectorPolicy, make_solver
from twolayer.pomdp.io import (
    POLICY_SUFFIXES,
    default_policy_suffix,
    load_npz,
    read_policy,
    read_pomdp,
    save_npz,
    write_policy,
)
from twolayer.pomdp.io.appl import PolicyXMLError, format_appl_policy, parse_appl_policy

POMDPSOL_TIGER = """\
<?xml version="1.0" encoding="ISO-8859-1"?>
<Policy version="0.1" type="value" model="tiger.95.POMDP" \
xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="policyx.xsd">
<AlphaVector vectorLength="2" numObsValue="1" numVectors="3">
<Vector action="0" obsValue="0">-81.5975 3.01448 </Vector>
<Vector action="1" obsValue="0">3.01448 -81.5975 </Vector>
<SparseVector action="2" obsValue="0"><Entry>1 19.3713</Entry></SparseVector>
</AlphaVector> </Policy>
"""
"""The layout pomdpsol 0.96 writes (six significant digits), with one sparse row added."""

SMALL_FILES = [
    "tiger.95.POMDP",
    "shuttle.95.POMDP",
    "mini-hall2.POMDP",
    "4x3.95.POMDP",
    "cheese.95.POMDP",
    "network.POMDP",
    "hallway.POMDP",
    "TagAvoid.pomdp",
]


def test_a_policy_written_by_pomdpsol_is_read_with_its_actions_and_sparse_rows() -> None:
    policy = parse_appl_policy(POMDPSOL_TIGER, "out.policy")
    np.testing.assert_array_equal(
        policy.vectors, [[-81.5975, 3.01448], [3.01448, -81.5975], [0.0, 19.3713]]
    )
    np.testing.assert_array_equal(policy.actions, [0, 1, 2])


def test_the_written_document_has_pomdpsols_layout_and_reads_back_bit_for_bit() -> None:
    policy = AlphaVectorPolicy([[0.1, -2.5e-7], [1 / 3, 4.0]], [2, 0])
    text = format_appl_policy(policy, "tiger.95.POMDP")
    assert text.startswith('<?xml version="1.0" encoding="ISO-8859-1"?>\n<Policy version="0.1"')
    assert '<AlphaVector vectorLength="2" numObsValue="1" numVectors="2">' in text
    assert '<Vector action="2" obsValue="0">0.1 -2.5e-07 </Vector>' in text
    assert 'model="tiger.95.POMDP"' in text
    back = parse_appl_policy(text)
    np.testing.assert_array_equal(back.vectors, policy.vectors)
    np.testing.assert_array_equal(back.actions, policy.actions)


@pytest.mark.parametrize(
    ("change", "line", "message"),
    [
        (
            ("-81.5975 3.01448 </Vector>", "-81.5975 </Vector>"),
            4,
            "has 1 values, vectorLength is 2",
        ),
        (('action="1"', 'action="x"'), 5, "action='x' is not a whole number"),
        (('numVectors="3"', 'numVectors="4"'), 1, "numVectors is 4 but the file has 3"),
        (('numObsValue="1"', 'numObsValue="3"'), 3, "factored (MOMDP) model"),
        (("<Entry>1 19.3713", "<Entry>7 19.3713"), 6, "state 7 is out of range"),
        (("3.01448 -81.5975", "3.01448 -8x"), 5, "bad value in <Vector>"),
        (("</AlphaVector> </Policy>", "</AlphaVector>"), 8, "not well-formed XML"),
        (('<Vector action="0"', '<Row action="0"'), 4, "unexpected <Row>"),
    ],
)
def test_a_malformed_policy_document_names_its_line(
    change: tuple[str, str], line: int, message: str
) -> None:
    text = POMDPSOL_TIGER.replace(*change)
    with pytest.raises(PolicyXMLError) as err:
        parse_appl_policy(text, "bad.policy")
    assert err.value.path == "bad.policy" and err.value.line == line
    assert message in err.value.message


@pytest.mark.filterwarnings("ignore:.*normalised to sum to 1")
@pytest.mark.parametrize("name", SMALL_FILES)
@pytest.mark.parametrize("suffix", POLICY_SUFFIXES)
def test_a_solved_benchmark_policy_survives_every_format_bit_for_bit(
    shared_pomdp_dir: Path, tmp_path: Path, name: str, suffix: str
) -> None:
    model = read_pomdp(shared_pomdp_dir / name)
    policy = make_solver("fib", epsilon=1e-2).solve(model).policy
    path = tmp_path / f"p{suffix}"
    write_policy(policy, path, model=name)
    back = read_policy(path)
    np.testing.assert_array_equal(back.vectors, policy.vectors)
    np.testing.assert_array_equal(back.actions, policy.actions)


def test_the_format_comes_from_the_suffix_in_any_case_and_else_from_the_content(
    tmp_path: Path,
) -> None:
    policy = AlphaVectorPolicy([[1.0, 2.0]], [1])
    for name in ("a.ALPHA", "b.Policy", "c.NPZ"):
        write_policy(policy, tmp_path / name)
    assert (tmp_path / "b.Policy").read_bytes().startswith(b"<?xml")
    assert (tmp_path / "c.NPZ").read_bytes().startswith(b"PK")
    for name, renamed in (("a.ALPHA", "a.txt"), ("b.Policy", "b.out"), ("c.NPZ", "c.bin")):
        (tmp_path / name).rename(tmp_path / renamed)
        np.testing.assert_array_equal(read_policy(tmp_path / renamed).vectors, [[1.0, 2.0]])
    with pytest.raises(InputError, match="unknown policy format"):
        write_policy(policy, tmp_path / "p.txt")


def test_a_pg_file_is_refused_as_a_policy_because_it_has_no_vectors(tmp_path: Path) -> None:
    (tmp_path / "p.PG").write_text("0 1 0 0\n")
    with pytest.raises(InputError) as err:
        read_policy(tmp_path / "p.PG")
    assert err.value.path == str(tmp_path / "p.PG")
    assert "no alpha vectors" in err.value.message and ".alpha" in err.value.message
    with pytest.raises(InputError, match="a policy alone has no successors"):
        write_policy(AlphaVectorPolicy([[1.0, 2.0]], [1]), tmp_path / "q.pg")
    assert not (tmp_path / "q.pg").exists()


def test_large_models_get_the_binary_format_by_default() -> None:
    assert default_policy_suffix(2_000) == ".alpha"
    assert default_policy_suffix(2_001) == ".npz"


def test_a_model_npz_is_not_taken_for_a_policy_nor_the_other_way_round(
    shared_pomdp_dir: Path, tmp_path: Path
) -> None:
    model = read_pomdp(shared_pomdp_dir / "tiger.95.POMDP")
    save_npz(model, tmp_path / "m.npz")
    write_policy(AlphaVectorPolicy([[1.0, 2.0]], [1]), tmp_path / "p.npz")
    with pytest.raises(InputError, match="holds a model, not a policy"):
        read_policy(tmp_path / "m.npz")
    with pytest.raises(InputError, match="holds a policy, not a model"):
        load_npz(tmp_path / "p.npz")


def test_the_command_lines_suffix_list_is_the_librarys() -> None:
    assert pomdp_cli._POLICY_SUFFIXES == POLICY_SUFFIXES


def test_a_policy_keeps_a_read_only_float_array_and_copies_any_other() -> None:
    frozen = np.arange(6, dtype=np.float64).reshape(2, 3)
    frozen.flags.writeable = False
    assert AlphaVectorPolicy(frozen, [0, 1]).vectors is frozen
    mine = np.arange(6, dtype=np.float64).reshape(2, 3)
    policy = AlphaVectorPolicy(mine, [0, 1])
    assert policy.vectors is not mine and mine.flags.writeable
    assert not policy.vectors.flags.writeable
    np.testing.assert_array_equal(policy.vectors, mine)
