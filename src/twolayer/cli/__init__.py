"""The ``twolayer`` command line.

Each command group lives in its own module and registers its sub-parsers through a
``register(subparsers)`` function; :func:`main` dispatches to the ``func`` each parser sets.
:func:`main` imports only the module of the command given (``_MODULES``), so that
``twolayer pomdp info`` does not load the simulator's command module (and ``cli/pomdp.py``
imports numpy, scipy and numba inside the commands that use them); ``--help``, ``--version``
and a command missing from ``_MODULES`` build the whole parser.
Any :class:`~twolayer.errors.InputError` (or a missing file) becomes one line on stderr and
exit code 2; an interrupt exits 130 after the command has saved what it had.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import NoReturn

from twolayer import __version__
from twolayer.errors import InputError

__all__ = ["build_parser", "main"]


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line on stderr and exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


_MODULES = {
    "run": "run",
    "collect": "run",
    "plan": "run",
    "train": "run",
    "evaluate": "run",
    "compile": "run",
    "sim": "sim",
    "pomdp": "pomdp",
    "reproduce": "reproduce",
    "report": "reproduce",
}
"""The module of :mod:`twolayer.cli` that registers each top-level command."""

_ORDER = ("run", "sim", "pomdp", "reproduce")
"""The command modules in the order their commands are listed by ``--help``."""


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The ``twolayer`` parser; with ``only``, just the commands of the module ``only``."""
    parser = _Parser(
        prog="twolayer",
        description="Robust two-layer robot control: Khepera simulator, POMDP planner, RL.",
    )
    parser.add_argument("--version", action="version", version=f"twolayer {__version__}")
    groups = parser.add_subparsers(dest="group", metavar="COMMAND")
    groups.required = True
    for name in _ORDER if only is None else (only,):
        importlib.import_module(f"twolayer.cli.{name}").register(groups)
    return parser


def _command_module(argv: Sequence[str]) -> str | None:
    """The module that registers the command in ``argv`` (None: help, version or unknown)."""
    for token in argv:
        if token == "--":
            return None
        if not token.startswith("-"):
            return _MODULES.get(token)
        if token in ("-h", "--help", "--version"):
            return None
    return None


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_command_module(argv))
    args = parser.parse_args(argv)
    try:
        code = args.func(args)
    except InputError as exc:
        print(f"twolayer: error: {exc}", file=sys.stderr)
        return 2
    except (FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        name = exc.filename if exc.filename is not None else ""
        print(f"twolayer: error: {name}: {exc.strerror}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("twolayer: interrupted", file=sys.stderr)
        return 130
    return int(code or 0)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
