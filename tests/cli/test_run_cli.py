"""Smoke tests of ``twolayer run``, ``collect``, ``plan``, ``train`` and ``evaluate`` with
``--quick``; the stage commands one after the other give the numbers of ``run``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from twolayer.cli import _Parser
from twolayer.cli import run as run_cli
from twolayer.errors import InputError


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="twolayer")
    groups = parser.add_subparsers(dest="group", metavar="COMMAND")
    groups.required = True
    run_cli.register(groups)
    return parser


def _main(argv: list[str]) -> int:
    """What ``twolayer.cli.main`` does, with only this module's commands."""
    args = _parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"twolayer: error: {exc}")
        return 2


@pytest.fixture(scope="module")
def whole_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("run")
    assert _main(["run", "--quick", "--seed", "5", "-o", str(out), "--no-progress"]) == 0
    return out


def test_run_quick_writes_every_output(whole_run: Path) -> None:
    names = {p.name for p in whole_run.iterdir()}
    assert names >= {
        "model.POMDP",
        "dwell.npz",
        "policy.alpha",
        "qtables.npz",
        "metrics.json",
        "trajectories.png",
        "episode.gif",
    }
    metrics = json.loads((whole_run / "metrics.json").read_text())
    assert set(metrics) >= {"rl", "hand", "seed", "map", "solver", "solve_seconds"}
    assert metrics["seed"] == 5
    assert (whole_run / "trajectories.png").read_bytes()[:4] == b"\x89PNG"
    assert (whole_run / "episode.gif").read_bytes()[:3] == b"GIF"


def test_the_stage_commands_reproduce_the_run(
    whole_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    common = ["--quick", "--seed", "5", "-o", str(tmp_path), "--no-progress"]
    for command in ("collect", "plan", "train"):
        assert _main([command, *common]) == 0, command
    assert _main(["evaluate", *common, "--no-figures"]) == 0
    table = capsys.readouterr().out
    assert "localisation accuracy" in table and "hand-coded" in table
    ours = json.loads((tmp_path / "metrics.json").read_text())
    theirs = json.loads((whole_run / "metrics.json").read_text())
    assert ours["rl"] == theirs["rl"]
    assert ours["hand"] == theirs["hand"]


def test_evaluate_with_faults_records_them(
    whole_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for name in ("model.POMDP", "dwell.npz", "policy.alpha", "qtables.npz"):
        (tmp_path / name).write_bytes((whole_run / name).read_bytes())
    argv = ["evaluate", "--quick", "-o", str(tmp_path), "--no-progress", "--no-figures"]
    assert _main([*argv, "--impairment", "0.2", "--actuator-delta", "2"]) == 0
    faults = json.loads((tmp_path / "metrics.json").read_text())["faults"]
    assert faults["impairment"] == 0.2 and faults["actuator_delta"] == [0, 2]


def test_a_stage_without_its_inputs_fails_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _main(["plan", "--quick", "-o", str(tmp_path), "--no-progress"]) == 2
    out = capsys.readouterr().out.strip()
    assert out.startswith("twolayer: error:") and "model.POMDP is missing" in out
    assert len(out.splitlines()) == 1


def test_bad_options_are_usage_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        _main(["run", "--trials", "0", "-o", str(tmp_path)])
    assert exc.value.code == 2
    assert "expected a number >= 1" in capsys.readouterr().err
    assert _main(["evaluate", "-o", str(tmp_path), "--impairment", "0.9"]) == 2
    assert _main(["plan", "-o", str(tmp_path), "--solver", "magic"]) == 2


def test_the_paper_profile_is_the_published_system_and_default_the_measured_one() -> None:
    paper = run_cli.config_from_args(_parser().parse_args(["run", "--profile", "paper"]))
    default = run_cli.config_from_args(_parser().parse_args(["run"]))
    assert str(paper.controller.tracker.kind) == "event"
    assert str(default.controller.tracker.kind) == "particles"
    assert paper.controller.q.trace_decay == 0.0 and paper.controller.q.step_cost == 0.0
    assert default.controller.q.trace_decay > 0.0 and default.controller.q.step_cost > 0.0
    # the paper's one-step rule uses the standard operator; the default the consistent one
    assert not paper.controller.q.consistent and default.controller.q.consistent
    # the paper profile reads each sensor at three levels, the default at two (256 rows)
    assert paper.controller.q.n_rows == 3**8 and default.controller.q.n_rows == 2**8
    assert not paper.estimate.shaping and paper.plan.epsilon == 1.0
    # the paper rewards at the change; the default confirms the new state first
    assert paper.controller.tracker.confirm_ticks == 0
    assert default.controller.tracker.confirm_ticks > 0
    quick = run_cli.config_from_args(_parser().parse_args(["run", "--profile", "paper", "--quick"]))
    assert str(quick.controller.tracker.kind) == "event"
    assert quick.train.passes < paper.train.passes
