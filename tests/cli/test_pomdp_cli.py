"""``twolayer pomdp ...``: every command in-process, plus one real subprocess."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from twolayer.cli import main
from twolayer.pomdp.io import read_alpha, read_pg, read_policy, read_pomdp

TIGER = """\
discount: 0.95
values: reward
states: tiger-left tiger-right
actions: listen open-left open-right
observations: tiger-left tiger-right
start: uniform
T: listen identity
T: open-left uniform
T: open-right uniform
O: listen
0.85 0.15
0.15 0.85
O: open-left uniform
O: open-right uniform
R: listen : * : * : * -1
R: open-left : tiger-left : * : * -100
R: open-left : tiger-right : * : * 10
R: open-right : tiger-left : * : * 10
R: open-right : tiger-right : * : * -100
"""

SOLVE_KEYS = {
    "vectors",
    "value",
    "lower",
    "upper",
    "seconds",
    "write_seconds",
    "lps",
    "iterations",
}


@pytest.fixture
def tiger(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """tiger.95.POMDP in a fresh working directory."""
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "tiger.95.POMDP"
    path.write_text(TIGER)
    return path


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def test_info_reports_sizes_and_storage(tiger: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "pomdp", "info", str(tiger))
    assert code == 0
    assert "2 states, 3 actions, 2 observations" in out and "dense" in out
    code, out, _ = run(capsys, "pomdp", "info", str(tiger), "--json")
    info = last_json(out)
    assert (info["states"], info["actions"], info["observations"]) == (2, 3, 2)
    assert info["discount"] == 0.95 and info["storage"] == "dense"
    assert info["normalised_rows"] == [] and info["reward_min"] == -100.0


def test_info_lists_normalised_rows_with_their_lines(
    tiger: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    tiger.write_text(TIGER.replace("0.85 0.15\n", "0.849999 0.15\n"))
    code, out, _ = run(capsys, "pomdp", "info", str(tiger), "--json")
    assert code == 0
    (row,) = last_json(out)["normalised_rows"]
    assert "O[action 0, next state 0] (line 11)" in row


def test_a_broken_file_is_one_line_on_stderr_and_exit_2(
    tiger: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    tiger.write_text(TIGER.replace("0.15 0.85", "0.15 0.95"))
    code, out, err = run(capsys, "pomdp", "info", str(tiger))
    assert code == 2 and out == ""
    assert err.count("\n") == 1
    assert err.startswith(f"twolayer: error: {tiger}:12:1: O: the row")
    code, _, err = run(capsys, "pomdp", "info", "missing.POMDP")
    assert code == 2 and "missing.POMDP" in err and err.count("\n") == 1


def test_solve_writes_the_alpha_file_and_reports_the_start_value(
    tiger: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = run(capsys, "pomdp", "solve", str(tiger), "--method", "qmdp", "--json")
    assert code == 0
    result = last_json(out)
    assert set(result) == SOLVE_KEYS
    policy = read_alpha(Path("tiger.95.alpha"))
    assert result["vectors"] == len(policy)
    model = read_pomdp(tiger)
    assert result["value"] == pytest.approx(float(np.max(policy.vectors @ model.start)))
    code, out, _ = run(capsys, "pomdp", "solve", str(tiger), "--method", "qmdp", "-o", "q")
    assert code == 0 and Path("q.alpha").is_file()
    assert "V(b0)" in out and "q.alpha" in out


def test_exact_solve_with_a_horizon_writes_a_policy_graph(
    tiger: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = run(
        capsys, "pomdp", "solve", str(tiger), "--method", "incprune", "--horizon", "4", "--json"
    )
    assert code == 0
    result = last_json(out)
    assert set(result) == SOLVE_KEYS and result["lps"] > 0 and result["iterations"] == 4
    lines = Path("tiger.95.pg").read_text().splitlines()
    assert len(lines) == result["vectors"]
    assert all(len(line.split()) == 2 + 2 for line in lines)  # node, action, 2 observations
    graph = read_pg("tiger.95.pg", read_alpha("tiger.95.alpha"))
    assert graph.successors.shape == (result["vectors"], 2)


def test_simulate_and_convert_refuse_a_pg_file_and_ask_for_its_policy(
    tiger: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    Path("p.pg").write_text("0 0 0 0\n")
    for argv in (("simulate", str(tiger), "p.pg"), ("convert", "p.pg", "p.alpha")):
        code, _, err = run(capsys, "pomdp", *argv)
        assert code == 2 and err.startswith("twolayer: error: p.pg: a .pg file holds")
        assert "no alpha vectors" in err and len(err.strip().splitlines()) == 1
    assert not Path("p.alpha").exists()


def test_simulate_is_reproducible_and_takes_runs_steps_and_seed(
    tiger: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    Path("p.alpha").write_text("0\n0.0 0.0\n\n2\n-60.0 12.0\n\n1\n12.0 -60.0\n")
    argv = ["pomdp", "simulate", str(tiger), "p.alpha", "--runs", "50", "--steps", "20"]
    code, out, _ = run(capsys, *argv, "--seed", "3", "--json")
    first = last_json(out)
    assert code == 0 and (first["runs"], first["steps"], first["seed"]) == (50, 20, 3)
    _, out, _ = run(capsys, *argv, "--seed", "3", "--json")
    assert last_json(out) == first
    _, out, _ = run(capsys, *argv, "--seed", "4", "--json")
    assert last_json(out)["mean"] != first["mean"]
    code, out, _ = run(capsys, *argv)
    assert code == 0 and "95 % CI" in out


def test_simulate_refuses_a_policy_of_the_wrong_size(
    tiger: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    Path("p.alpha").write_text("0\n0.0 0.0 0.0\n")
    code, _, err = run(capsys, "pomdp", "simulate", str(tiger), "p.alpha")
    assert code == 2 and "3 entries" in err
    assert err.startswith("twolayer: error: p.alpha: ")


def test_convert_goes_to_npz_and_back_without_loss(
    tiger: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert run(capsys, "pomdp", "convert", str(tiger), "t.npz")[0] == 0
    assert run(capsys, "pomdp", "convert", "t.npz", "back.POMDP.gz")[0] == 0
    assert read_pomdp("back.POMDP.gz") == read_pomdp(tiger)
    code, _, err = run(capsys, "pomdp", "convert", str(tiger), "t.txt")
    assert code == 2 and "unknown output format" in err


@pytest.mark.parametrize("command", ["info", "solve", "simulate", "convert"])
def test_every_command_has_help(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["pomdp", command, "--help"])
    assert exit_.value.code == 0
    assert f"twolayer pomdp {command}" in capsys.readouterr().out


def test_an_unknown_method_is_a_usage_error(
    tiger: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["pomdp", "solve", str(tiger), "--method", "magic"])
    assert exit_.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def test_python_dash_m_runs_pomdp_info(tmp_path: Path) -> None:
    (tmp_path / "t.POMDP").write_text(TIGER)
    res = subprocess.run(
        [sys.executable, "-m", "twolayer", "pomdp", "info", "t.POMDP", "--json"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["states"] == 2


def test_solve_takes_a_blind_start_and_monotone_iteration(
    tiger: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["pomdp", "solve", str(tiger), "--method", "incprune", "--json"]
    code, out, _ = run(capsys, *argv, "--initial", "blind", "--monotone")
    assert code == 0
    assert last_json(out)["value"] == pytest.approx(19.371368, abs=1e-5)
    code, _, err = run(capsys, *argv, "--monotone")
    assert code == 2
    assert "monotone=True needs initial='blind'" in err
    argv = ["pomdp", "solve", str(tiger), "--method", "qmdp", "--initial", "blind"]
    code, _, err = run(capsys, *argv)
    assert code == 2
    assert "does not take option(s) initial" in err


def test_solve_writes_the_format_that_the_output_suffix_names(
    tiger: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for name in ("p.policy", "p.npz", "p.ALPHA"):
        code, out, _ = run(capsys, "pomdp", "solve", str(tiger), "--method", "fib", "-o", name)
        assert code == 0 and f"wrote         {name} (" in out
    xml = read_policy(Path("p.policy"))
    np.testing.assert_array_equal(read_policy(Path("p.npz")).vectors, xml.vectors)
    np.testing.assert_array_equal(read_policy(Path("p.ALPHA")).vectors, xml.vectors)
    assert 'model="tiger.95.POMDP"' in Path("p.policy").read_text()


def test_solve_refuses_an_output_through_a_file_before_solving(
    tiger: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = run(capsys, "pomdp", "solve", str(tiger), "--method", "fib", "-o", "x/p")
    assert code == 2 and out == ""
    assert err == "twolayer: error: cannot write x/p.alpha: x does not exist\n"
    Path("f").write_text("")
    code, _, err = run(capsys, "pomdp", "solve", str(tiger), "--method", "fib", "-o", "f/p")
    assert code == 2 and "f is not a folder" in err


def test_a_policy_converts_between_alpha_policy_and_npz_and_simulates_from_each(
    tiger: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    Path("p.alpha").write_text("0\n0.0 0.0\n\n2\n-60.0 12.0\n\n1\n12.0 -60.0\n")
    assert run(capsys, "pomdp", "convert", "p.alpha", "p.policy", "--model", "t.POMDP")[0] == 0
    assert run(capsys, "pomdp", "convert", "p.policy", "p.npz")[0] == 0
    assert run(capsys, "pomdp", "convert", "p.npz", "back.alpha")[0] == 0
    assert Path("back.alpha").read_text() == Path("p.alpha").read_text()
    results = []
    for name in ("p.alpha", "p.policy", "p.npz"):
        argv = ["pomdp", "simulate", str(tiger), name, "--runs", "30", "--json"]
        code, out, _ = run(capsys, *argv)
        assert code == 0
        results.append(last_json(out))
    assert results[0] == results[1] == results[2]
    code, _, err = run(capsys, "pomdp", "convert", "p.alpha", "p.POMDP")
    assert code == 2 and "unknown policy format" in err


def test_simulate_names_the_policy_file_whose_actions_the_model_lacks(
    tiger: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    Path("p.alpha").write_text("5\n0.0 0.0\n")
    code, _, err = run(capsys, "pomdp", "simulate", str(tiger), "p.alpha")
    assert code == 2
    assert err.startswith("twolayer: error: p.alpha: the policy uses action 5")


def test_each_command_is_registered_by_the_module_main_imports_for_it() -> None:
    from twolayer.cli import _MODULES, _command_module, build_parser

    full = build_parser()._subparsers._group_actions[0].choices
    assert set(_MODULES) <= set(full)
    for command, module in _MODULES.items():
        assert _command_module([command, "--help"]) == module
        only = build_parser(module)._subparsers._group_actions[0].choices
        assert command in only
    assert _command_module(["--help"]) is None and _command_module(["unknown"]) is None


def test_pomdp_info_of_a_small_model_loads_neither_scipy_nor_numba_nor_the_simulator(
    tmp_path: Path,
) -> None:
    (tmp_path / "t.POMDP").write_text(TIGER)
    code = (
        "import sys; from twolayer.cli import main; main(['pomdp', 'info', 't.POMDP']); "
        "print(sorted(m for m in ('scipy.sparse', 'numba', 'twolayer.sim', 'twolayer.cli.sim') "
        "if m in sys.modules))"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True
    )
    assert res.stdout.strip().splitlines()[-1] == "[]"
