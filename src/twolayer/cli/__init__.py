"""The ``twolayer`` command line.

Each command group lives in its own module and registers its sub-parsers through a
``register(subparsers)`` function; :func:`main` dispatches to the ``func`` each parser sets.
Any :class:`~twolayer.errors.InputError` (or a missing file) becomes one line on stderr and
exit code 2; an interrupt exits 130 after the command has saved what it had.
"""

from __future__ import annotations

import argparse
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


def build_parser() -> argparse.ArgumentParser:
    from twolayer.cli import pomdp as pomdp_cli
    from twolayer.cli import reproduce as reproduce_cli
    from twolayer.cli import run as run_cli
    from twolayer.cli import sim as sim_cli

    parser = _Parser(
        prog="twolayer",
        description="Robust two-layer robot control: Khepera simulator, POMDP planner, RL.",
    )
    parser.add_argument("--version", action="version", version=f"twolayer {__version__}")
    groups = parser.add_subparsers(dest="group", metavar="COMMAND")
    groups.required = True
    run_cli.register(groups)
    sim_cli.register(groups)
    pomdp_cli.register(groups)
    reproduce_cli.register(groups)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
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
