"""SARSOP's kernels compiled ahead of time (``twolayer pomdp compile``) against numba's JIT.

The module is built once (about 40 s of CPU) into a folder of this test module; solves run
in child processes, so that each chooses its kernels afresh: with the module present they
import neither numba nor scipy's sparse matrices and give the JIT's numbers to the last
bit; with the module missing, stale (built from other sources) or unloadable, they use the
JIT.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from twolayer.cli import main
from twolayer.pomdp.io import read_pomdp
from twolayer.pomdp.model import POMDP
from twolayer.pomdp.solvers import _compiled, sarsop
from twolayer.pomdp.solvers._pointbased import prepare

SRC = Path(__file__).resolve().parents[2] / "src"
DATA = Path(__file__).resolve().parents[2] / "data" / "pomdp"
FILES = ("tiger.95", "shuttle.95", "mini-hall2", "4x3.95")

_SOLVE = """
import json, sys
from twolayer.pomdp import make_solver
from twolayer.pomdp.io import read_pomdp
from twolayer.pomdp.solvers import _compiled, sarsop

out = {}
for path in sys.argv[1:]:
    sol = make_solver("sarsop").solve(read_pomdp(path))
    out[path] = {
        "lower": float(sol.lower).hex(),
        "upper": float(sol.upper).hex(),
        "vectors": [float(x).hex() for x in sol.policy.vectors.ravel()],
        "actions": sol.policy.actions.tolist(),
        "extra": sol.stats.extra,
        "trials": sol.stats.iterations,
    }
signatures = {}
if _compiled.mode() == "jit":
    from numba.core import types

    def canon(t):
        if isinstance(t, types.Array):
            return f"{t.dtype}{t.ndim}{t.layout}"
        if isinstance(t, types.BaseNamedTuple):
            return "(" + " ".join(canon(x) for x in t.types) + ")"
        if isinstance(t, types.NumPyRandomGeneratorType):
            return "generator"
        return str(t)

    for name in _compiled.EXPORTS:
        sigs = _compiled._KERNELS[name].dispatcher.signatures
        signatures[name] = [" ".join(canon(t) for t in sig) for sig in sigs]
print(json.dumps({
    "mode": _compiled.mode(),
    "loaded": sorted(m for m in sys.modules if m.split(".")[0] in ("numba", "scipy")),
    "solves": out,
    "signatures": signatures,
}))
"""


def _run(cache: Path, *files: str) -> dict:
    env = {**os.environ, "TWOLAYER_CACHE_DIR": str(cache), "PYTHONPATH": str(SRC)}
    res = subprocess.run(
        [sys.executable, "-c", _SOLVE, *(str(DATA / f"{f}.POMDP") for f in files)],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    return json.loads(res.stdout)


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory, c_compiler: str) -> Path:
    """A folder holding the module compiled ahead of time, built by the command line."""
    folder = tmp_path_factory.mktemp("aot")
    old = os.environ.get("TWOLAYER_CACHE_DIR")
    os.environ["TWOLAYER_CACHE_DIR"] = str(folder)
    try:
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            assert main(["pomdp", "compile"]) == 0
        assert "wrote" in out.getvalue()
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            assert main(["pomdp", "compile"]) == 0
        assert out.getvalue().startswith("up to date: ")
    finally:
        if old is None:
            del os.environ["TWOLAYER_CACHE_DIR"]
        else:
            os.environ["TWOLAYER_CACHE_DIR"] = old
    assert _compiled.module_path(folder).is_file()
    return folder


def _canon(spec: str) -> str:
    """An :data:`_compiled.EXPORTS` argument list as the child's ``canon`` writes types."""
    names = {"i": "int64", "f": "float64", "b": "bool", "g": "generator"}
    dtypes = {"i": "int64", "f": "float64", "b": "bool"}

    def one(code: str) -> str:
        if code in names:
            return names[code]
        if code == "m":
            return "(" + " ".join(one(c) for c in _compiled._MODEL.split()) + ")"
        return f"{dtypes[code[0]]}{code[1:]}C"

    return " ".join(one(c) for c in spec.split("->")[0].split())


@pytest.mark.slow
def test_compiled_kernels_match_the_jit_to_the_last_bit_without_numba_or_scipy(
    built: Path, tmp_path: Path
) -> None:
    aot = _run(built, *FILES)
    jit = _run(tmp_path, *FILES)
    assert aot["mode"] == "aot" and jit["mode"] == "jit"
    assert aot["solves"] == jit["solves"]
    # No numba at all, and of scipy only its BLAS module (for the product of dense children).
    assert not [m for m in aot["loaded"] if m.startswith("numba")]
    assert "scipy.linalg.cython_blas" in aot["loaded"]
    assert "scipy.sparse" not in aot["loaded"] and "scipy.linalg" not in aot["loaded"]
    # The module takes exactly the argument types that the JIT compiles on these solves.
    for name, spec in _compiled.EXPORTS.items():
        for sig in jit["signatures"][name]:
            assert sig == _canon(spec), name
    seen = {name for name, sigs in jit["signatures"].items() if sigs}
    assert {"_trial_entry", "_sweep_entry", "_blind_kernel", "_fib_sweeps"} <= seen
    assert len(seen) >= 10


@pytest.mark.slow
def test_the_command_line_solve_writes_the_same_policy_with_the_compiled_kernels(
    built: Path, tmp_path: Path
) -> None:
    written = []
    for cache in (built, tmp_path / "empty"):
        cache.mkdir(exist_ok=True)
        out = tmp_path / f"{cache.name}.alpha"
        env = {**os.environ, "TWOLAYER_CACHE_DIR": str(cache), "PYTHONPATH": str(SRC)}
        cmd = [sys.executable, "-m", "twolayer", "pomdp", "solve", str(DATA / "4x3.95.POMDP")]
        subprocess.run([*cmd, "--method", "sarsop", "-o", str(out)], env=env, check=True)
        written.append(out.read_bytes())
    assert written[0] == written[1]


@pytest.mark.slow
def test_a_stale_or_broken_module_falls_back_to_the_jit(built: Path, tmp_path: Path) -> None:
    good = _compiled.module_path(built)
    # Built from other sources: present under another stamp, so not the current one's name.
    stale = tmp_path / "stale"
    stale.mkdir()
    shutil.copy(good, stale / good.name.replace("sarsop_", "sarsop_0"))
    res = _run(stale, "tiger.95")
    assert res["mode"] == "jit" and "numba" in res["loaded"]
    # Under the current name but not loadable: a warning, and the JIT.
    broken = tmp_path / "broken"
    broken.mkdir()
    _compiled.module_path(broken).write_bytes(b"not a shared library")
    env = {**os.environ, "TWOLAYER_CACHE_DIR": str(broken), "PYTHONPATH": str(SRC)}
    proc = subprocess.run(
        [sys.executable, "-c", _SOLVE, str(DATA / "tiger.95.POMDP")],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    assert json.loads(proc.stdout)["mode"] == "jit"
    assert "cannot load the kernels compiled ahead of time" in proc.stderr
    # The same results as from the good module.
    assert (
        res["solves"][str(DATA / "tiger.95.POMDP")]
        == (_run(built, "tiger.95")["solves"][str(DATA / "tiger.95.POMDP")])
    )


def test_the_stamp_changes_with_any_kernel_source_and_only_with_them(tmp_path: Path) -> None:
    here = Path(_compiled.__file__).parent
    root = tmp_path / here.name  # the stamps name each file by its folder and its own name
    root.mkdir()
    for name in (*_compiled.SOURCES, "sarsop.py"):
        shutil.copy(here / name, root / name)
    before = _compiled.stamp(root)
    assert before == _compiled.stamp(here)
    with open(root / "sarsop.py", "a") as f:  # calls the kernels, compiles none
        f.write("\n# a comment\n")
    assert _compiled.stamp(root) == before
    for name in _compiled.SOURCES:
        with open(root / name, "a") as f:
            f.write("\n# a comment\n")
        assert _compiled.stamp(root) != before, name
        shutil.copy(here / name, root / name)
        assert _compiled.stamp(root) == before, name


def test_every_module_with_kernels_is_a_source_of_the_stamp() -> None:
    assert sarsop.SARSOP  # imports every module of the exports
    here = Path(_compiled.__file__).parent
    users = {
        p.name
        for p in here.glob("*.py")
        if "@kernel" in p.read_text() or "numba.njit" in p.read_text()
    }
    compiled_by_others = {"kernels.py", "lp.py"}  # the exact solvers' own numba kernels
    assert users - compiled_by_others <= set(_compiled.SOURCES)
    exported_from = {_compiled._KERNELS[name].py_func.__module__ for name in _compiled.EXPORTS}
    assert {m.rsplit(".", 1)[1] + ".py" for m in exported_from} <= set(_compiled.SOURCES)


def test_a_failed_build_is_one_line_and_exit_code_2(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("TWOLAYER_CACHE_DIR", str(tmp_path))

    def fail(directory: Path | None = None) -> Path:
        raise OSError("gcc: not found")

    monkeypatch.setattr(_compiled, "build", fail)
    monkeypatch.setattr("twolayer.cli._compile.shutil.which", lambda name: f"/usr/bin/{name}")
    assert main(["pomdp", "compile"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "gcc: not found" in err[0] and "JIT" in err[0]
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("argv", [["pomdp", "compile"], ["compile"]])
def test_without_a_c_compiler_both_compile_commands_refuse_in_one_line(
    argv: list[str],
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setenv("TWOLAYER_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr("twolayer.cli._compile.shutil.which", lambda name: None)
    assert main(argv) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and "needs a C compiler" in err[0] and "JIT" in err[0]
    assert "compiling" not in captured.out  # refused before any work
    assert not list(tmp_path.iterdir())


def test_the_blas_module_loaded_alone_is_the_one_scipy_linalg_then_uses() -> None:
    code = (
        "import sys\n"
        "from twolayer.pomdp.solvers import _compiled\n"
        "_compiled._preload_blas()\n"
        "alone = sys.modules['scipy.linalg.cython_blas']\n"
        "assert 'scipy.linalg' not in sys.modules and alone.__pyx_capi__['dgemm']\n"
        "import scipy.linalg\n"
        "from scipy.linalg import cython_blas\n"
        "assert cython_blas is alone\n"
        "assert scipy.linalg.inv([[2.0]])[0, 0] == 0.5\n"
    )
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    subprocess.run([sys.executable, "-c", code], env=env, check=True)


def _sparse_copy(model: POMDP) -> POMDP:
    return POMDP.from_arrays(
        np.asarray(model.T), np.asarray(model.O), model.R, model.discount, model.start, sparse=True
    )


@pytest.mark.parametrize("name", [*FILES, "hallway", "cheese.95"])
def test_prepare_lays_out_a_dense_model_as_scipy_does(name: str) -> None:
    import scipy.sparse as sp

    model = read_pomdp(DATA / f"{name}.POMDP")
    assert not model.is_sparse
    dense, sparse = prepare(model), prepare(_sparse_copy(model))
    for field in ("t_indptr", "t_indices", "t_data", "O", "o_indptr", "o_indices", "o_data"):
        a, b = getattr(dense, field), getattr(sparse, field)
        assert a.dtype == b.dtype and np.array_equal(a, b), field
    assert dense.sparse_T is None and sparse.sparse_T is not None
    for a in range(model.n_actions):
        made, direct = dense.T[a], sp.csr_array(model.T[a])
        assert made.shape == direct.shape
        for part in ("indptr", "indices", "data"):
            x, y = getattr(made, part), getattr(direct, part)
            assert x.dtype == y.dtype and np.array_equal(x, y), (a, part)


def test_prepare_of_a_random_dense_model_with_zeros_matches_scipys_layout() -> None:
    rng = np.random.default_rng(5)
    n_a, n_s, n_z = 3, 9, 4
    T = rng.random((n_a, n_s, n_s)) * (rng.random((n_a, n_s, n_s)) < 0.3)
    T[:, :, 0] += 1e-3
    T /= T.sum(axis=2, keepdims=True)
    O = rng.random((n_a, n_s, n_z)) * (rng.random((n_a, n_s, n_z)) < 0.5)
    O[:, :, 0] += 1e-3
    O /= O.sum(axis=2, keepdims=True)
    model = POMDP.from_arrays(T, O, rng.normal(size=(n_a, n_s)), 0.9, sparse=False)
    dense, sparse = prepare(model), prepare(_sparse_copy(model))
    for field in ("t_indptr", "t_indices", "t_data", "o_indptr", "o_indices", "o_data"):
        assert np.array_equal(getattr(dense, field), getattr(sparse, field)), field
