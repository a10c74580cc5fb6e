"""A map as plain values: the arena, its obstacles and the state grid (lengths in mm).

What ``parse_map`` (:mod:`twolayer.sim.maps`) returns and a `World` keeps; this module
imports nothing of the world, so the world can refer to its map.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from twolayer.errors import InputError
from twolayer.sim.states import N_HEADINGS
from twolayer.sim.toml_keys import KeyPath, locate

__all__ = ["Circle", "MapError", "MapSpec", "Point", "Rectangle", "StateGrid", "Wall"]

Point = tuple[float, float]
"""(x [mm], y [mm]) in the world frame."""


class MapError(InputError):
    """A map file that cannot be read: the message names the file, line and problem."""


# ---- the map as plain values --------------------------------------------------------------


@dataclass(frozen=True)
class Wall:
    """A thick straight wall: the segment ``start_mm → end_mm`` widened to ``thickness_mm``.

    The wall is the rectangle of points within ``thickness_mm / 2`` of the segment's line,
    extended by ``thickness_mm / 2`` beyond both ends (square caps, so walls that meet at a
    corner close it).
    """

    start_mm: Point
    end_mm: Point
    thickness_mm: float

    def corners(self) -> NDArray[np.float64]:
        """The wall's four corners [mm], shape ``(4, 2)`` (x, y), counter-clockwise."""
        p = np.asarray(self.start_mm, dtype=np.float64)
        q = np.asarray(self.end_mm, dtype=np.float64)
        u = (q - p) / np.hypot(*(q - p))
        n = np.array([-u[1], u[0]])
        h = 0.5 * self.thickness_mm
        a, b = p - h * u, q + h * u
        return np.array([a - h * n, b - h * n, b + h * n, a + h * n])


@dataclass(frozen=True)
class Rectangle:
    """An axis-aligned box obstacle (or wall) ``[min_mm, max_mm]`` [mm], closed."""

    min_mm: Point
    max_mm: Point


@dataclass(frozen=True)
class Circle:
    """A disc obstacle of ``radius_mm`` around ``centre_mm`` [mm], closed."""

    centre_mm: Point
    radius_mm: float


@dataclass(frozen=True)
class StateGrid:
    """The grid of positions: ``rows × cols`` squares of ``cell_mm``, south-west corner
    ``origin_mm``; ``goal`` is the goal state (``4·position + heading``)."""

    origin_mm: Point
    cell_mm: float
    rows: int
    cols: int
    goal: int

    @property
    def n_states(self) -> int:
        """Number of abstract states, ``4 · rows · cols``."""
        return N_HEADINGS * self.rows * self.cols


@dataclass(frozen=True)
class MapSpec:
    """A validated map: everything a map file says, as plain values (lengths in mm).

    ``source`` (the file it came from) and ``locations`` (key path → (line, column) in that
    file) serve error messages only and take no part in equality.
    """

    name: str
    description: str
    width_mm: float
    height_mm: float
    border_mm: float
    states: StateGrid
    walls: tuple[Wall, ...] = ()
    rectangles: tuple[Rectangle, ...] = ()
    circles: tuple[Circle, ...] = ()
    source: str = field(default="<map>", compare=False)
    locations: Mapping[KeyPath, tuple[int, int]] = field(
        default_factory=dict, compare=False, repr=False
    )

    def error(self, path: KeyPath, message: str) -> MapError:
        """A `MapError` at the line of ``path`` (or of its nearest located parent)."""
        line, col = locate(self.locations, path)
        return MapError(message, path=self.source, line=line, column=col)
