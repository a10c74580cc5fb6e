"""Every command of the README runs as printed, in a scratch folder beside the repository's
``data/``: the ``twolayer`` commands in-process, in the README's order (one uses the file an
earlier one wrote), and the Python examples.

Three kinds of line are not run as printed: the install-and-test lines of the quick start
(the suite is what runs this test; their ``twolayer run`` is the pipeline section's
``twolayer run -o out`` with the default folder, run once), the stage commands
``collect``, ``plan``, ``train`` and ``evaluate``, which get ``--quick`` (the full budget is
the one ``twolayer run`` has just run), ``reproduce``, which gets ``--quick --seeds 1``, and
the benchmark scripts, which get ``--help``
(their figures take minutes: they belong to benchmarks/, not the suite).
"""

from __future__ import annotations

import contextlib
import io
import re
import shlex
import sys
from pathlib import Path

import pytest

from twolayer.cli import main

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
BLOCKS = re.findall(r"```(bash|python)\n(.*?)```", README, flags=re.DOTALL)
STAGES = ("collect", "plan", "train", "evaluate")


def _lines(kind: str) -> list[str]:
    found = []
    for block_kind, text in BLOCKS:
        if block_kind != kind:
            continue
        for line in text.splitlines():
            command = line.split("  #")[0].strip()
            if command:
                found.append(command)
    return found


def _argv(line: str) -> list[str] | None:
    """The ``twolayer`` arguments of a README line (None: not a twolayer command)."""
    words = shlex.split(line)
    if "twolayer" not in words or "install" in words:
        return None
    argv = words[words.index("twolayer") + 1 :]
    if argv and argv[0] in STAGES:
        argv.append("--quick")
    if argv and argv[0] == "reproduce":  # its full budget takes minutes per seed
        argv.extend(["--quick", "--seeds", "1", "--no-progress"])
    return argv


def test_the_readme_has_the_commands_this_test_runs() -> None:
    commands = [_argv(line) for line in _lines("bash")]
    groups = {argv[0] for argv in commands if argv}
    assert groups == {
        "run",
        "collect",
        "plan",
        "train",
        "evaluate",
        "sim",
        "pomdp",
        "reproduce",
        "report",
    }
    assert len(_lines("python")) >= 8


@pytest.fixture
def scratch(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    (tmp_path / "data").symlink_to(ROOT / "data", target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    # `twolayer pomdp compile` builds into the scratch folder, not the user's cache.
    monkeypatch.setenv("TWOLAYER_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path


def test_every_twolayer_command_of_the_readme_runs(scratch: Path, has_c_compiler: bool) -> None:
    ran = 0
    for line in _lines("bash"):
        argv = _argv(line)
        if argv is None:
            continue
        if argv[-1] == "compile" and not has_c_compiler:
            continue  # building ahead of time needs a C compiler (the README says so)
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            code = main([*argv, "--no-progress"] if argv[0] in ("run", *STAGES) else argv)
        assert code == 0, f"{line}: exit {code}\n{out.getvalue()}"
        ran += 1
    assert (scratch / "out" / "metrics.json").is_file()
    assert (scratch / "stages" / "episode.gif").is_file()
    assert (scratch / "demo" / "episode.gif").is_file()
    assert (scratch / "rs78.npz").is_file()
    assert (scratch / "repro" / "report.md").is_file()
    assert list((scratch / "cache").glob("sarsop_*")) or not has_c_compiler
    assert ran >= (15 if has_c_compiler else 14)


def test_every_benchmark_of_the_readme_exists_and_answers_help(scratch: Path) -> None:
    import subprocess

    scripts = [shlex.split(line)[1] for line in _lines("bash") if line.startswith("python ")]
    assert len(scripts) >= 6
    for script in scripts:
        res = subprocess.run(
            [sys.executable, str(ROOT / script), "--help"],
            capture_output=True,
            text=True,
            check=False,
        )
        assert res.returncode == 0 and "usage" in res.stdout, script


def test_the_python_examples_of_the_readme_run(scratch: Path) -> None:
    for kind, text in BLOCKS:
        if kind == "python":
            exec(compile(text, "README.md", "exec"), {})
