"""Argument types shared by the command groups: each turns a bad value into argparse's
one-line usage error (exit code 2)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

__all__ = ["at_least", "number", "positive_number", "seed", "whole"]


def whole(text: str) -> int:
    """An integer."""
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def at_least(low: int, high: int | None = None) -> Callable[[str], int]:
    """An integer type in ``low..high`` (``high=None``: no upper bound)."""

    def parse(text: str) -> int:
        value = whole(text)
        if value < low or (high is not None and value > high):
            bound = f">= {low}" if high is None else f"in {low}..{high}"
            raise argparse.ArgumentTypeError(f"expected a number {bound}, got {value}")
        return value

    return parse


def number(text: str) -> float:
    """A finite float."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def positive_number(text: str) -> float:
    """A finite float > 0."""
    value = number(text)
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {value}")
    return value


def seed(text: str) -> int:
    """A random seed: a whole number >= 0 (what :class:`numpy.random.SeedSequence` takes)."""
    value = whole(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a seed >= 0, got {value}")
    return value
