"""Fuzzing the file readers with mutated and truncated versions of the shipped files: every
input either loads or raises :class:`~twolayer.errors.InputError` naming the file (and, for
the line formats, the line, when the error is about the text rather than the model).

Readers: ``.POMDP`` (:func:`twolayer.pomdp.io.read_pomdp`), ``.alpha``
(:func:`~twolayer.pomdp.io.read_alpha`), ``.pg`` (:func:`~twolayer.pomdp.io.read_pg`, on its
own: every error of it names a line), map TOML (:func:`twolayer.sim.load_map`) and the four
``.npz`` archives (``load_npz``, ``load_runs``, ``QTables.load``, ``load_model``'s
``dwell.npz``). This suite runs a short budget;
``benchmarks/fuzz_readers.py`` runs the same check on 10^5 inputs and reports what it found.
"""

from __future__ import annotations

import functools
import shutil
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twolayer.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data" / "pomdp"
MAPS = ROOT / "src" / "twolayer" / "sim" / "maps"

POMDP_FILES = ("tiger.95.POMDP", "4x3.95.POMDP", "cheese.95.POMDP", "1d.noisy.POMDP")
PG_FILES = ("tiger.95.incprune.pg", "paint.95.h6.incprune.pg", "cheese.95.h4.witness.pg")
"""Policy graphs written by ``twolayer pomdp solve`` (how, in ``data/pomdp/SOURCES.md``)."""


@functools.cache
def _npz_samples() -> dict[str, bytes]:
    """Archives as the project writes them (a small collection, its model, Q-tables)."""
    from twolayer.arch.collect import RunData, save_runs
    from twolayer.arch.estimate import estimate, save_model
    from twolayer.pomdp.io import read_pomdp, save_npz
    from twolayer.rl.qlearning import QConfig, QTables

    folder = Path(tempfile.mkdtemp(prefix="fuzz-samples-"))
    try:
        rng = np.random.default_rng(0)
        n, s = 96, 16
        data = RunData(
            action=rng.integers(0, 3, n),
            start=rng.integers(0, s, n),
            end=rng.integers(0, s, n),
            ticks=rng.integers(1, 50, n),
            timed_out=np.zeros(n, dtype=bool),
            bit_ones=rng.integers(0, 20, (s, 4)),
            bit_ticks=np.full(s, 40),
            n_states=s,
            timeout=400,
            meta={"trials": 2, "seed": 0, "map": "fuzz"},
        )
        save_runs(data, folder / "runs.npz")
        save_model(estimate(data, 13), folder)
        QTables.initial(QConfig()).save(folder / "qtables.npz")
        save_npz(read_pomdp(DATA / "tiger.95.POMDP"), folder / "tiger.npz")
        names = ("runs.npz", "dwell.npz", "qtables.npz", "tiger.npz", "model.POMDP")
        return {name: (folder / name).read_bytes() for name in names}
    finally:
        shutil.rmtree(folder)


def _read_pomdp(path: Path) -> Any:
    from twolayer.pomdp.io import read_pomdp

    return read_pomdp(path)


def _read_alpha(path: Path) -> Any:
    from twolayer.pomdp.io import read_alpha

    return read_alpha(path)


def _read_pg(path: Path) -> Any:
    from twolayer.pomdp.io import read_pg

    return read_pg(path)


def _read_map(path: Path) -> Any:
    from twolayer.sim import load_map

    return load_map(path, resolution_mm=10.0)


def _load_npz(path: Path) -> Any:
    from twolayer.pomdp.io import load_npz

    return load_npz(path)


def _load_runs(path: Path) -> Any:
    from twolayer.arch.collect import load_runs

    return load_runs(path)


def _load_qtables(path: Path) -> Any:
    from twolayer.rl.qlearning import QTables

    return QTables.load(path)


def _load_dwell(path: Path) -> Any:
    from twolayer.arch.estimate import load_model

    folder = path.parent / "model"
    folder.mkdir(exist_ok=True)
    (folder / "model.POMDP").write_bytes(_npz_samples()["model.POMDP"])
    shutil.copy(path, folder / "dwell.npz")
    return load_model(folder)


def _text(path: Path) -> bytes:
    return path.read_bytes()


READERS: dict[str, tuple[Callable[[Path], Any], str, Callable[[], list[bytes]]]] = {
    "pomdp": (_read_pomdp, ".POMDP", lambda: [_text(DATA / n) for n in POMDP_FILES]),
    "alpha": (
        _read_alpha,
        ".alpha",
        lambda: [_text(DATA / "ejs1.initial.alpha"), _text(DATA / "ejs4.initial.alpha")],
    ),
    "pg": (_read_pg, ".pg", lambda: [_text(DATA / n) for n in PG_FILES]),
    "map": (_read_map, ".toml", lambda: [_text(p) for p in sorted(MAPS.glob("*.toml"))]),
    "npz-model": (_load_npz, ".npz", lambda: [_npz_samples()["tiger.npz"]]),
    "npz-runs": (_load_runs, ".npz", lambda: [_npz_samples()["runs.npz"]]),
    "npz-qtables": (_load_qtables, ".npz", lambda: [_npz_samples()["qtables.npz"]]),
    "npz-dwell": (_load_dwell, ".npz", lambda: [_npz_samples()["dwell.npz"]]),
}
"""Reader name: (reader of a path, file suffix, the shipped or written files to mutate)."""

LINE_FORMATS = ("pomdp", "alpha", "pg", "map")

ALWAYS_LINED = ("pg",)
"""Readers whose every InputError names the line (the file has no other kind of error)."""

_TOKENS = [b"", b" ", b"\n", b":", b"*", b"#", b"=", b"[", b"]", b'"', b"0", b"1", b"-1"]
_TOKENS += [b"0.5", b"1e999", b"nan", b"inf", b"-", b".", b"states:", b"T:", b"uniform"]
_TOKENS += [b"\x00", b"\xff", b"\xc3(", b"99999999999999999999", b"[[wall]]", b"cell_mm"]


@st.composite
def mutated(draw: st.DrawFn, samples: list[bytes]) -> bytes:
    """A shipped file after a few random edits: truncation, byte flips, deletions,
    insertions of format-like tokens, duplicated or swapped lines."""
    data = bytearray(draw(st.sampled_from(samples)))
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(("truncate", "flip", "delete", "insert", "line")))
        at = draw(st.integers(0, max(0, len(data) - 1)))
        if kind == "truncate":
            del data[at:]
        elif kind == "flip" and data:
            data[at] = draw(st.integers(0, 255))
        elif kind == "delete":
            del data[at : at + draw(st.integers(1, 64))]
        elif kind == "insert":
            data[at:at] = draw(st.sampled_from(_TOKENS))
        else:
            lines = bytes(data).split(b"\n")
            i, j = draw(st.integers(0, len(lines) - 1)), draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i] + b"\n" + lines[i]
            data = bytearray(b"\n".join(lines))
    return bytes(data)


def check(name: str, data: bytes, folder: Path) -> InputError | None:
    """Read ``data`` with reader ``name``: None when it loads, the InputError otherwise;
    anything else escapes (a bug)."""
    reader, suffix, _ = READERS[name]
    path = folder / f"fuzz{suffix}"
    path.write_bytes(data)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            reader(path)
    except InputError as exc:
        assert exc.path is not None or str(path) in str(exc), f"{name}: {exc} names no file"
        assert exc.line is not None or name not in ALWAYS_LINED, f"{name}: {exc} names no line"
        return exc
    return None


FUZZ = settings(
    max_examples=40,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


def _fuzz(name: str) -> None:
    samples = READERS[name][2]()

    @FUZZ
    @given(mutated(samples))
    def run(data: bytes) -> None:
        with tempfile.TemporaryDirectory() as folder:
            check(name, data, Path(folder))

    run()


def test_mutated_pomdp_files_load_or_raise_an_input_error() -> None:
    _fuzz("pomdp")


def test_mutated_alpha_files_load_or_raise_an_input_error() -> None:
    _fuzz("alpha")


def test_mutated_pg_files_load_or_raise_an_input_error_with_its_line() -> None:
    _fuzz("pg")


def test_mutated_map_files_load_or_raise_an_input_error() -> None:
    _fuzz("map")


def test_mutated_npz_archives_load_or_raise_an_input_error() -> None:
    for name in READERS:
        if name.startswith("npz"):
            _fuzz(name)


def test_a_truncated_file_is_an_input_error_with_its_line(tmp_path: Path) -> None:
    text = (DATA / "tiger.95.POMDP").read_bytes()
    cut = text.index(b"O:")  # before the observation matrices
    exc = check("pomdp", text[: cut + 20] + b"\nT: listen : 9 : 0 0.5\n", tmp_path)
    assert exc is not None and exc.line is not None
    for name in READERS:
        sample = READERS[name][2]()[0]
        assert check(name, sample, tmp_path) is None, name
        if name != "alpha":  # the first third of an .alpha file is a (shorter) .alpha file
            assert check(name, sample[: len(sample) // 3], tmp_path) is not None, name


def test_an_archive_with_a_garbled_array_header_is_an_input_error(tmp_path: Path) -> None:
    """numpy's header parser raises tokenize's TokenError on an unbalanced header (found by
    benchmarks/fuzz_readers.py on mutated Q-tables)."""
    import io
    import zipfile

    buf = io.BytesIO()
    np.save(buf, np.arange(3))
    garbled = buf.getvalue().replace(b"'descr': '<i8', ", b"'descr': ('<i8', ")
    with zipfile.ZipFile(tmp_path / "q.npz", "w") as archive:
        archive.writestr("q.npy", garbled)
    for name in ("npz-qtables", "npz-runs", "npz-model"):
        exc = check(name, (tmp_path / "q.npz").read_bytes(), tmp_path)
        assert exc is not None and "not a readable .npz archive" in str(exc)
