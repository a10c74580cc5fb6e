"""The simulated world: an occupancy grid of the arena plus the state grid laid over it.

A `World` is a value (a frozen dataclass) built from a map file by `twolayer.sim.maps`; it can
also be built by hand from any occupancy grid. Frame and units (the simulator's contract):
millimetres, origin at the arena's lower-left corner, x east, y north; angles in radians
counter-clockwise from +x. The grid has shape ``(ny, nx)`` (row index = y, column index = x);
cell ``(iy, ix)`` covers ``x ∈ [ix·r, (ix+1)·r)``, ``y ∈ [iy·r, (iy+1)·r)`` for the
resolution ``r`` mm, 1 means occupied, and every point outside the grid counts as occupied.
The state numbering is the one of `twolayer.sim.states`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray
from scipy import ndimage

from twolayer.errors import InputError
from twolayer.sim._compiled import entry
from twolayer.sim.mapspec import MapSpec
from twolayer.sim.states import COMPASS_ANGLES, N_HEADINGS, position_indices

__all__ = ["ROBOT_RADIUS_MM", "World"]

ROBOT_RADIUS_MM = 30.0
"""Radius (mm) of the robot's collision ring, the default clearance for free poses."""

_HALF_HEADING = math.pi / 4.0
_THREE_QUARTERS = 3.0 * math.pi / 4.0
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, eq=False)
class World:
    """An arena's occupancy grid and its state grid.

    A value: frozen, with read-only arrays; compared by identity (it holds arrays).
    """

    grid: NDArray[np.uint8]
    """Occupancy, ``uint8`` (1 = occupied), C-contiguous, read-only, shape ``(ny, nx)``."""
    resolution_mm: float
    """Side of one grid cell [mm]."""
    width_mm: float
    """Arena width [mm]; the grid covers it (``nx = ceil(width / r)``)."""
    height_mm: float
    """Arena height [mm] (``ny = ceil(height / r)``)."""
    x0_mm: float
    """x of the state grid's south-west corner [mm]."""
    y0_mm: float
    """y of the state grid's south-west corner [mm]."""
    cell_mm: float
    """Side of one state cell (position) [mm]."""
    rows: int
    """Rows of the state grid (row 0 is the northernmost)."""
    cols: int
    """Columns of the state grid (column 0 is the westernmost)."""
    goal_state: int
    """The goal's state index, ``0 ≤ goal_state < n_states``."""
    name: str = ""
    """The map's name."""
    map: MapSpec | None = field(default=None, repr=False)
    """The map this world was built from (None when built by hand)."""
    clearance_mm: NDArray[np.float64] = field(init=False, repr=False)
    """Derived, shape ``(ny, nx)`` float64: distance [mm] from each grid cell's centre to the
    centre of the nearest occupied cell, the grid being surrounded by a ring of occupied cells
    (a Euclidean distance transform; a quick filter for `is_free` and the free space of
    `reachable_positions`)."""

    def __post_init__(self) -> None:
        grid = np.asarray(self.grid)
        if grid.ndim != 2 or grid.dtype != np.uint8:
            raise ValueError(f"grid must be a 2-D uint8 array, got {grid.dtype} {grid.shape}")
        if not self.resolution_mm > 0:
            raise ValueError(f"resolution_mm must be > 0, got {self.resolution_mm}")
        expected = (
            math.ceil(self.height_mm / self.resolution_mm - 1e-9),
            math.ceil(self.width_mm / self.resolution_mm - 1e-9),
        )
        if grid.shape != expected:
            raise ValueError(
                f"grid shape {grid.shape} does not cover the arena "
                f"{self.width_mm} × {self.height_mm} mm at {self.resolution_mm} mm: "
                f"expected {expected}"
            )
        if self.rows < 1 or self.cols < 1 or not self.cell_mm > 0:
            raise ValueError(
                f"state grid must have rows, cols ≥ 1 and cell_mm > 0, got "
                f"{self.rows} × {self.cols} of {self.cell_mm} mm"
            )
        if not 0 <= self.goal_state < self.n_states:
            raise ValueError(f"goal_state {self.goal_state} is not in 0..{self.n_states - 1}")
        grid = np.ascontiguousarray(grid != 0, dtype=np.uint8)
        grid.setflags(write=False)
        object.__setattr__(self, "grid", grid)
        object.__setattr__(self, "clearance_mm", _clearance(grid, self.resolution_mm))

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle the constructor's arguments only: the derived arrays are rebuilt on load."""
        return (_make_world, ({f.name: getattr(self, f.name) for f in fields(self) if f.init},))

    # ---- sizes ---------------------------------------------------------------------------

    @property
    def n_positions(self) -> int:
        """Number of positions (state-grid cells), ``rows · cols``."""
        return self.rows * self.cols

    @property
    def n_states(self) -> int:
        """Number of abstract states, ``4 · n_positions``."""
        return N_HEADINGS * self.n_positions

    @property
    def state_grid(self) -> tuple[float, float, float, int, int]:
        """``(x0_mm, y0_mm, cell_mm, rows, cols)``: the trailing arguments of `state_index`."""
        return (self.x0_mm, self.y0_mm, self.cell_mm, self.rows, self.cols)

    # ---- the state abstraction -----------------------------------------------------------

    def state_of(self, x: float, y: float, theta: float) -> int:
        """The abstract state of the pose ``(x, y, theta)`` (mm, mm, rad), or −1 off the grid.

        The same arithmetic as `twolayer.sim.states.state_index`, in plain Python: calling
        a compiled function from Python costs more than the work itself.
        """
        position = self.position_of(x, y)
        if position < 0:
            return -1
        heading = _heading_py(theta)
        return -1 if heading < 0 else N_HEADINGS * position + heading

    def position_of(self, x: float, y: float) -> int:
        """The position (state-grid cell) holding the point ``(x, y)`` mm, or −1."""
        if not (math.isfinite(x) and math.isfinite(y)):
            return -1
        u = (x - self.x0_mm) / self.cell_mm
        v = (y - self.y0_mm) / self.cell_mm
        if u < 0.0 or v < 0.0 or u >= self.cols or v >= self.rows:
            return -1
        return (self.rows - 1 - math.floor(v)) * self.cols + math.floor(u)

    @staticmethod
    def heading_index(theta: float) -> int:
        """The compass heading (0 = N, 1 = E, 2 = S, 3 = W) nearest ``theta`` (rad)."""
        return _heading_py(theta)

    def cell_bounds(self, position: int) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` [mm] of a position's cell (half-open at the max)."""
        self._check_position(position)
        row, col = divmod(position, self.cols)
        xmin = self.x0_mm + col * self.cell_mm
        ymin = self.y0_mm + (self.rows - 1 - row) * self.cell_mm
        return (xmin, ymin, xmin + self.cell_mm, ymin + self.cell_mm)

    def cell_centre(self, position: int) -> tuple[float, float]:
        """The geometric centre ``(x, y)`` [mm] of a position's cell."""
        xmin, ymin, xmax, ymax = self.cell_bounds(position)
        return (0.5 * (xmin + xmax), 0.5 * (ymin + ymax))

    def state_pose(self, state: int) -> tuple[float, float, float]:
        """The canonical pose of a state: its cell's centre [mm] and compass angle [rad]."""
        self._check_state(state)
        position, heading = divmod(state, N_HEADINGS)
        x, y = self.cell_centre(position)
        return (x, y, COMPASS_ANGLES[heading])

    # ---- free space ----------------------------------------------------------------------

    def is_occupied(self, x: float, y: float) -> bool:
        """Whether the point ``(x, y)`` mm lies in an occupied grid cell or outside the grid."""
        if not (math.isfinite(x) and math.isfinite(y)):
            return True
        ix = math.floor(x / self.resolution_mm)
        iy = math.floor(y / self.resolution_mm)
        ny, nx = self.grid.shape
        if not (0 <= ix < nx and 0 <= iy < ny):
            return True
        return bool(self.grid[iy, ix])

    def is_free(self, x: float, y: float, radius_mm: float = ROBOT_RADIUS_MM) -> bool:
        """Whether the closed disc of ``radius_mm`` around ``(x, y)`` mm is free.

        Free means: no occupied grid cell and no point outside the grid lies within
        ``radius_mm`` of the centre. This is the robot's whole body disc, so a free pose is
        also free for the collision ring of that radius.
        """
        if not (math.isfinite(x) and math.isfinite(y)):
            return False
        r = self.resolution_mm
        ny, nx = self.grid.shape
        ix0 = math.floor((x - radius_mm) / r)
        ix1 = math.floor((x + radius_mm) / r)
        iy0 = math.floor((y - radius_mm) / r)
        iy1 = math.floor((y + radius_mm) / r)
        if ix0 < 0 or iy0 < 0 or ix1 >= nx or iy1 >= ny:
            return False
        if self.clearance_mm[math.floor(y / r), math.floor(x / r)] > radius_mm + 1.5 * r:
            return True  # every occupied cell is well beyond the disc
        return bool(_disc_is_free_entry(self.grid, r, float(x), float(y), float(radius_mm)))

    def free_cell_centre(
        self, position: int, radius_mm: float = ROBOT_RADIUS_MM
    ) -> tuple[float, float]:
        """The free point of a position's cell nearest its centre, ``(x, y)`` mm.

        The cell centre itself if the disc of ``radius_mm`` around it is free; otherwise the
        nearest grid-cell centre inside the position's cell for which it is.

        Raises:
            InputError: no point of the cell is free for a disc of ``radius_mm``.
        """
        cx, cy = self.cell_centre(position)
        if self.is_free(cx, cy, radius_mm):
            return (cx, cy)
        xmin, ymin, xmax, ymax = self.cell_bounds(position)
        r = self.resolution_mm
        ix = np.arange(max(0, math.floor(xmin / r)), min(self.grid.shape[1], math.ceil(xmax / r)))
        iy = np.arange(max(0, math.floor(ymin / r)), min(self.grid.shape[0], math.ceil(ymax / r)))
        px = (ix + 0.5) * r
        py = (iy + 0.5) * r
        keep_x = (px >= xmin) & (px < xmax)
        keep_y = (py >= ymin) & (py < ymax)
        ix, px, iy, py = ix[keep_x], px[keep_x], iy[keep_y], py[keep_y]
        clear = self.clearance_mm[np.ix_(iy, ix)] > radius_mm
        rows, cols = np.nonzero(clear)
        dist = (py[rows] - cy) ** 2 + (px[cols] - cx) ** 2
        for k in np.argsort(dist, kind="stable"):
            x, y = float(px[cols[k]]), float(py[rows[k]])
            if self.is_free(x, y, radius_mm):
                return (x, y)
        raise InputError(
            f"position {position} (cell x {xmin:g}–{xmax:g} mm, y {ymin:g}–{ymax:g} mm) has no "
            f"collision-free point for a robot of radius {radius_mm:g} mm"
        )

    def sample_pose(
        self,
        state: int,
        rng: np.random.Generator,
        *,
        radius_mm: float = ROBOT_RADIUS_MM,
        max_draws: int = 20_000,
    ) -> tuple[float, float, float]:
        """A random collision-free pose ``(x, y, theta)`` (mm, mm, rad) whose state is ``state``.

        The position is uniform over the free part of the state's cell (rejection sampling:
        the disc of ``radius_mm`` must be free), the orientation uniform within ±45° of the
        state's compass direction (restricted to the half-open quarter turn of that heading).

        Raises:
            InputError: the state is out of range, or no free pose was found in ``max_draws``
                draws.
        """
        self._check_state(state)
        position, heading = divmod(state, N_HEADINGS)
        xmin, ymin, xmax, ymax = self.cell_bounds(position)
        centre = COMPASS_ANGLES[heading]
        batch = 64
        for _ in range(0, max_draws, batch):
            xs = rng.uniform(xmin, xmax, batch)
            ys = rng.uniform(ymin, ymax, batch)
            ts = rng.uniform(centre - _HALF_HEADING, centre + _HALF_HEADING, batch)
            for x, y, t in zip(xs.tolist(), ys.tolist(), ts.tolist(), strict=True):
                theta = _wrap_py(t)
                if self.state_of(x, y, theta) == state and self.is_free(x, y, radius_mm):
                    return (x, y, float(theta))
        raise InputError(
            f"no collision-free pose found for state {state} (position {position}) in "
            f"{max_draws} draws with a robot of radius {radius_mm:g} mm"
        )

    def reachable_positions(
        self, position: int, radius_mm: float = ROBOT_RADIUS_MM
    ) -> frozenset[int]:
        """The positions a robot of ``radius_mm`` can drive to from ``position``'s free centre.

        A flood fill (4-connected) over the grid cells whose clearance exceeds
        ``radius_mm`` plus one grid cell — a slightly conservative configuration space of the
        disc robot — from the cell of `free_cell_centre` (or the nearest such cell inside
        the position's cell). A position is reachable when any part of its cell is.

        Raises:
            InputError: the position is out of range or has no free point.
        """
        x, y = self.free_cell_centre(position, radius_mm)
        r = self.resolution_mm
        labels, _ = ndimage.label(self.clearance_mm > radius_mm + r)
        ny, nx = labels.shape
        yc = (np.arange(ny) + 0.5) * r
        xc = (np.arange(nx) + 0.5) * r
        gx, gy = np.meshgrid(xc, yc)
        cells = position_indices(gx, gy, *self.state_grid)
        candidates = (cells == position) & (labels > 0)
        if not candidates.any():
            return frozenset({position})
        iy, ix = np.nonzero(candidates)
        nearest = np.argmin((yc[iy] - y) ** 2 + (xc[ix] - x) ** 2)
        start = labels[iy[nearest], ix[nearest]]
        reached = np.unique(cells[(labels == start) & (cells >= 0)])
        return frozenset(int(p) for p in reached) | {position}

    # ---- checks --------------------------------------------------------------------------

    def _check_position(self, position: int) -> None:
        if not 0 <= position < self.n_positions:
            raise InputError(f"position {position} is not in 0..{self.n_positions - 1}")

    def _check_state(self, state: int) -> None:
        if not 0 <= state < self.n_states:
            raise InputError(f"state {state} is not in 0..{self.n_states - 1}")


def _make_world(kwargs: dict[str, Any]) -> World:
    return World(**kwargs)


@njit(cache=True)
def _disc_is_free(
    grid: NDArray[np.uint8], resolution: float, x: float, y: float, radius: float
) -> bool:
    """Whether no occupied cell of ``grid`` lies within ``radius`` of ``(x, y)`` (all mm).

    The caller has checked that the disc's bounding box lies inside the grid. The distance
    from the point to a cell is the distance to the nearest point of the cell's square.
    """
    ix0 = math.floor((x - radius) / resolution)
    ix1 = math.floor((x + radius) / resolution)
    iy0 = math.floor((y - radius) / resolution)
    iy1 = math.floor((y + radius) / resolution)
    r2 = radius * radius
    for iy in range(iy0, iy1 + 1):
        lo = iy * resolution
        dy = max(max(lo - y, 0.0), y - (lo + resolution))
        dy2 = dy * dy
        if dy2 > r2:
            continue
        for ix in range(ix0, ix1 + 1):
            if grid[iy, ix] != 0:
                left = ix * resolution
                dx = max(max(left - x, 0.0), x - (left + resolution))
                if dy2 + dx * dx <= r2:
                    return False
    return True


def _wrap_py(theta: float) -> float:
    """`twolayer.sim.states.wrap_angle` in plain Python (the same operations)."""
    if -math.pi < theta <= math.pi:
        return theta
    shifted = theta + math.pi
    t = shifted - _TWO_PI * math.floor(shifted / _TWO_PI) - math.pi
    if t <= -math.pi:
        t += _TWO_PI
    elif t > math.pi:
        t -= _TWO_PI
    return t


def _heading_py(theta: float) -> int:
    """`twolayer.sim.states.heading_index` in plain Python (the same operations)."""
    if not math.isfinite(theta):
        return -1
    t = _wrap_py(theta)
    if t > _THREE_QUARTERS or t <= -_THREE_QUARTERS:
        return 3
    if t > _HALF_HEADING:
        return 0
    if t > -_HALF_HEADING:
        return 1
    return 2


def _clearance(grid: NDArray[np.uint8], resolution_mm: float) -> NDArray[np.float64]:
    """Distance [mm] from each cell centre to the nearest occupied cell centre or the outside.

    The grid is padded with one ring of occupied cells so that the outside counts as occupied.
    """
    free = np.pad(grid == 0, 1, constant_values=False)
    dist = ndimage.distance_transform_edt(free, sampling=resolution_mm)
    out = np.ascontiguousarray(np.asarray(dist, dtype=np.float64)[1:-1, 1:-1])
    out.setflags(write=False)
    return out


# The Python callers of these kernels call them through their entries (numba's dispatcher, or
# the module compiled ahead of time by `twolayer compile`: twolayer/sim/_compiled.py).
_disc_is_free_entry = entry(_disc_is_free)
