"""Bad input of every command gets one line and exit code 2, found before any work; one
writer per output folder; a later stage refuses inputs made for another seed or model."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import twolayer.arch.pipeline as pipeline
from twolayer.arch.collect import available_cores
from twolayer.cli import build_parser, main
from twolayer.cli.run import config_from_args
from twolayer.errors import InputError
from twolayer.rl.qlearning import QTables

DATA = Path(__file__).resolve().parents[2] / "data" / "pomdp"


def _one_line(capsys: pytest.CaptureFixture[str]) -> str:
    captured = capsys.readouterr()
    text = (captured.err + captured.out).strip()
    assert "Traceback" not in text
    assert len(text.splitlines()) == 1, text
    return text


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("quick")
    for stage in ("collect", "plan", "train"):
        assert main([stage, "--quick", "-o", str(out), "--no-progress"]) == 0
    return out


def _copy(src: Path, dst: Path, *names: str) -> Path:
    dst.mkdir(parents=True, exist_ok=True)
    for name in names:
        shutil.copy(src / name, dst / name)
    return dst


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "--seed", "-5"],
        ["sim", "drive", "--left", "1", "--right", "1", "--ticks", "1", "--seed", "-5"],
        ["sim", "demo", "--seed", "-5"],
        ["pomdp", "simulate", "m.POMDP", "m.alpha", "--seed", "-5"],
    ],
)
def test_a_negative_seed_is_a_usage_error_that_creates_nothing(
    argv: list[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main([*argv, "-o", "out"] if argv[0] == "run" else argv)
    assert exc.value.code == 2
    assert "expected a seed >= 0, got -5" in _one_line(capsys)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "--quick", "-o", "{out}"],
        ["collect", "--quick", "-o", "{out}"],
        ["sim", "demo", "-o", "{out}"],
        ["sim", "show", "default", "-o", "{out}/map.png"],
        ["pomdp", "solve", str(DATA / "tiger.95.POMDP"), "--method", "enum", "-o", "{out}/t"],
    ],
)
def test_an_output_through_an_existing_file_is_refused_before_any_work(
    argv: list[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    blocker = tmp_path / "notes.txt"
    blocker.write_text("mine")

    def no_work(*args: object, **kwargs: object) -> None:
        raise AssertionError("the work started before the output was checked")

    monkeypatch.setattr(pipeline, "collect", no_work)
    monkeypatch.setattr("twolayer.sim.load_map", no_work)
    code = main([a.replace("{out}", str(blocker / "out")) for a in argv])
    assert code == 2
    line = _one_line(capsys)
    assert "notes.txt is a file" in line or (argv[0] == "pomdp" and "notes.txt/out" in line)
    assert blocker.read_text() == "mine"


def test_sim_show_refuses_a_format_it_cannot_draw(tmp_path: Path, capsys) -> None:
    assert main(["sim", "show", "default", "-o", str(tmp_path / "map.txt")]) == 2
    assert "map.txt: cannot draw a .txt file" in _one_line(capsys)
    assert list(tmp_path.iterdir()) == []


def test_sim_show_into_a_folder_prints_the_file_it_wrote(tmp_path: Path, capsys) -> None:
    assert main(["sim", "show", "empty", "-o", str(tmp_path)]) == 0
    printed = capsys.readouterr().out.split(":")[0]
    assert printed == str(tmp_path / "map.png")
    assert Path(printed).read_bytes()[:4] == b"\x89PNG"
    assert main(["sim", "show", "empty", "-o", str(tmp_path / "plain")]) == 0
    assert capsys.readouterr().out.startswith(str(tmp_path / "plain.png") + ":")


def test_more_workers_than_cores_are_capped_with_a_message(capsys) -> None:
    args = build_parser().parse_args(["collect", "--workers", "1000"])
    cfg = config_from_args(args)
    assert cfg.collect.workers == available_cores()
    assert f"--workers 1000 is more than the {available_cores()} cores" in capsys.readouterr().err


def test_plan_of_a_truncated_dwell_archive_names_the_file(
    quick_run: Path, tmp_path: Path, capsys
) -> None:
    out = _copy(quick_run, tmp_path, "model.POMDP")
    (out / "dwell.npz").write_bytes((quick_run / "dwell.npz").read_bytes()[:200])
    assert main(["plan", "--quick", "-o", str(out)]) == 2
    line = _one_line(capsys)
    assert f"{out / 'dwell.npz'}: not a dwell-time archive" in line


def test_qtables_without_a_key_say_which_array_is_missing(quick_run: Path, tmp_path: Path) -> None:
    with np.load(quick_run / "qtables.npz") as z:
        arrays = {k: z[k] for k in z.files if k != "alpha"}
    np.savez(tmp_path / "q.npz", **arrays)
    with pytest.raises(InputError, match=r"q.npz: not a Q-table archive: it has no array 'alpha'$"):
        QTables.load(tmp_path / "q.npz")


def test_a_junk_archive_never_gets_advice_to_load_pickles(tmp_path: Path) -> None:
    from twolayer.arch.collect import load_runs
    from twolayer.pomdp.io import load_npz

    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"\x80\x04junk that numpy would take for a pickle")
    for reader in (QTables.load, load_runs, load_npz):
        with pytest.raises(InputError) as exc:
            reader(junk)
        assert "pickle" not in str(exc.value) and "junk.npz" in str(exc.value)


def test_a_later_stage_refuses_inputs_made_for_another_seed(
    quick_run: Path, tmp_path: Path, capsys
) -> None:
    out = _copy(quick_run, tmp_path, "model.POMDP", "dwell.npz", "runs.npz", "stages.json")
    assert main(["plan", "--quick", "--seed", "3", "-o", str(out)]) == 2
    line = _one_line(capsys)
    assert "model.POMDP was made by 'twolayer collect'" in line and "seed 0" in line
    assert not (out / "policy.alpha").exists()


def test_a_policy_solved_from_an_older_model_is_refused(
    quick_run: Path, tmp_path: Path, capsys
) -> None:
    names = ("model.POMDP", "dwell.npz", "runs.npz", "policy.alpha", "plan.json", "stages.json")
    out = _copy(quick_run, tmp_path, *names)
    record = json.loads((out / "stages.json").read_text())
    (out / "model.POMDP").write_text((out / "model.POMDP").read_text() + "\n")
    record["collect"]["outputs"]["model.POMDP"] = pipeline._digest(out / "model.POMDP")
    (out / "stages.json").write_text(json.dumps(record))
    assert main(["train", "--quick", "-o", str(out), "--no-progress"]) == 2
    assert "policy.alpha was made by 'twolayer plan' from another model.POMDP" in _one_line(capsys)


def test_a_users_own_file_is_read_as_it_is(quick_run: Path, tmp_path: Path, capsys) -> None:
    names = ("model.POMDP", "dwell.npz", "stages.json")
    out = _copy(quick_run, tmp_path, *names)
    (out / "model.POMDP").write_text("# my own model\n" + (out / "model.POMDP").read_text())
    with np.load(out / "dwell.npz") as z:
        np.savez(out / "dwell.npz", **{k: z[k] for k in z.files})
    assert main(["plan", "--quick", "--seed", "3", "-o", str(out)]) == 0
    assert (out / "policy.alpha").is_file()
    assert json.loads((out / "stages.json").read_text())["plan"]["seed"] == 3


def test_an_unknown_map_is_reported_before_any_work_and_leaves_no_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    def no_work(*args: object, **kwargs: object) -> None:
        raise AssertionError("the kernels were compiled before the map was read")

    monkeypatch.setattr("twolayer.arch.warmup.compile_kernels", no_work)
    assert main(["run", "--map", "nosuch", "-o", str(tmp_path / "out")]) == 2
    assert "unknown map 'nosuch'" in _one_line(capsys)
    assert not (tmp_path / "out").exists()
