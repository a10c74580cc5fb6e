"""Map files: a TOML description of an arena, parsed, validated and rasterised into a `World`.

The format is documented field by field in ``docs/maps.md``. In short (all lengths in mm, all
points ``[x, y]`` in the world frame: origin at the arena's lower-left corner, x east,
y north)::

    name = "office"
    description = "..."
    [arena]                      # width_mm, height_mm, border_mm (default 10)
    [states]                     # origin_mm, cell_mm, rows, cols, goal (default 13)
    [[walls]]                    # from_mm, to_mm, thickness_mm: thick line segments
    [[rectangles]]               # min_mm, max_mm: axis-aligned boxes
    [[circles]]                  # centre_mm, radius_mm

Reading goes in three steps: `tomllib` turns the text into plain values; `parse_map` checks
every key and value and returns a `MapSpec` (:mod:`twolayer.sim.mapspec`; errors name the
file and the line of the offending key, found in the source text by
`twolayer.sim.toml_keys.KeyLocator`); `build_world` rasterises the spec into the occupancy
grid and checks that every state cell has room for the robot. `load_map` does all three for
a preset name or a path.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Callable, Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twolayer.errors import InputError
from twolayer.sim.mapspec import (
    Circle,
    MapError,
    MapSpec,
    Point,
    Rectangle,
    StateGrid,
    Wall,
)
from twolayer.sim.states import N_HEADINGS, Heading
from twolayer.sim.toml_keys import KeyLocator, KeyPath, locate
from twolayer.sim.world import ROBOT_RADIUS_MM, World

__all__ = [
    "MAX_WORLD_BYTES",
    "PRESETS",
    "Circle",
    "MapError",
    "MapSpec",
    "Rectangle",
    "StateGrid",
    "Wall",
    "build_world",
    "dump_map",
    "load_map",
    "parse_map",
    "rasterise",
    "read_map",
    "world_bytes",
]

FORMAT_VERSION = 1
"""The map format version that this module reads and writes."""

DEFAULT_GOAL_STATE = 13
"""Goal state when a map does not name one (position 3, heading E on a 4 × 4 grid)."""

DEFAULT_BORDER_MM = 10.0
"""Thickness [mm] of the arena's border walls when a map does not give one."""

PRESETS: Mapping[str, str] = {
    "default": "office.toml",
    "office": "office.toml",
    "large": "large.toml",
    "empty": "empty.toml",
}
"""Shipped maps by preset name → file in the package's ``sim/maps`` folder."""

_EPS = 1e-9


# ---- validation ---------------------------------------------------------------------------


def _describe(path: KeyPath) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else part)
    return out or "the top level"


def _type_name(value: object) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}.get(
        type(value), "an array" if isinstance(value, list) else "a table"
    )


class _Checker:
    """Checks the plain values of a map file against the format, raising `MapError`s."""

    def __init__(self, source: str, locations: Mapping[KeyPath, tuple[int, int]]) -> None:
        self.source = source
        self.locations = locations

    def fail(self, path: KeyPath, message: str) -> MapError:
        line, col = locate(self.locations, path)
        return MapError(f"{_describe(path)}: {message}", path=self.source, line=line, column=col)

    def table(
        self, path: KeyPath, value: object, required: set[str], optional: set[str]
    ) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(path, f"expected a table, got {_type_name(value)}")
        for key in value:
            if key not in required | optional:
                allowed = ", ".join(sorted(required | optional))
                raise self.fail((*path, key), f"unknown key {key!r} (allowed: {allowed})")
        for key in sorted(required):
            if key not in value:
                raise self.fail(path, f"missing required key {key!r}")
        return value

    def number(self, path: KeyPath, value: object, *, minimum: float | None = None) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(path, f"expected a number, got {_type_name(value)}")
        x = float(value)
        if not math.isfinite(x):
            raise self.fail(path, f"expected a finite number, got {x}")
        if minimum is not None and x < minimum:
            raise self.fail(path, f"must be ≥ {minimum:g}, got {x:g}")
        return x

    def positive(self, path: KeyPath, value: object) -> float:
        x = self.number(path, value)
        if x <= 0:
            raise self.fail(path, f"must be > 0, got {x:g}")
        return x

    def integer(self, path: KeyPath, value: object, *, minimum: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(path, f"expected an integer, got {_type_name(value)}")
        if value < minimum:
            raise self.fail(path, f"must be ≥ {minimum}, got {value}")
        return value

    def string(self, path: KeyPath, value: object) -> str:
        if not isinstance(value, str):
            raise self.fail(path, f"expected a string, got {_type_name(value)}")
        return value

    def point(self, path: KeyPath, value: object) -> Point:
        if not isinstance(value, list):
            raise self.fail(path, f"expected a point [x, y] in mm, got {_type_name(value)}")
        if len(value) != 2:
            raise self.fail(path, f"expected a point [x, y] in mm, got {len(value)} values")
        x, y = (self.number((*path, k), v) for k, v in enumerate(value))
        return (x, y)

    def items(self, path: KeyPath, value: object) -> list[object]:
        if not isinstance(value, list):
            raise self.fail(path, f"expected an array of tables, got {_type_name(value)}")
        return value


def parse_map(text: str, *, source: str = "<map>") -> MapSpec:
    """Parse and validate the text of a map file (``source`` names it in errors).

    Raises:
        MapError: a TOML syntax error, an unknown key, a value of the wrong type or range, an
            obstacle outside the arena, a state grid that does not fit, a goal out of range.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _syntax_error(exc, source, text) from None
    locations = KeyLocator(text).locations
    check = _Checker(source, locations)
    top = check.table(
        (),
        data,
        required={"name", "arena", "states"},
        optional={"format", "description", "walls", "rectangles", "circles"},
    )
    if "format" in top:
        version = check.integer(("format",), top["format"], minimum=1)
        if version != FORMAT_VERSION:
            raise check.fail(("format",), f"unsupported format {version} (this reads 1)")
    name = check.string(("name",), top["name"])
    description = check.string(("description",), top.get("description", ""))

    arena = check.table(("arena",), top["arena"], {"width_mm", "height_mm"}, {"border_mm"})
    width = check.positive(("arena", "width_mm"), arena["width_mm"])
    height = check.positive(("arena", "height_mm"), arena["height_mm"])
    border = check.number(
        ("arena", "border_mm"), arena.get("border_mm", DEFAULT_BORDER_MM), minimum=0.0
    )
    if 2 * border >= min(width, height):
        raise check.fail(("arena", "border_mm"), f"{border:g} mm leaves no room inside the arena")

    states = _check_states(check, top["states"], width, height)
    walls = tuple(
        _check_wall(check, ("walls", i), item, width, height)
        for i, item in enumerate(check.items(("walls",), top.get("walls", [])))
    )
    rectangles = tuple(
        _check_rectangle(check, ("rectangles", i), item, width, height)
        for i, item in enumerate(check.items(("rectangles",), top.get("rectangles", [])))
    )
    circles = tuple(
        _check_circle(check, ("circles", i), item, width, height)
        for i, item in enumerate(check.items(("circles",), top.get("circles", [])))
    )
    return MapSpec(
        name=name,
        description=description,
        width_mm=width,
        height_mm=height,
        border_mm=border,
        states=states,
        walls=walls,
        rectangles=rectangles,
        circles=circles,
        source=source,
        locations=locations,
    )


def _syntax_error(exc: tomllib.TOMLDecodeError, source: str, text: str) -> MapError:
    message = str(exc)
    m = re.search(r"\s*\(at line (\d+), column (\d+)\)$", message)
    if m is not None:
        line, col = int(m.group(1)), int(m.group(2))
        message = message[: m.start()]
    else:  # "(at end of document)": point at the last line
        message = re.sub(r"\s*\(at end of document\)$", "", message)
        lines = text.splitlines() or [""]
        line, col = len(lines), len(lines[-1]) + 1
    return MapError(f"TOML syntax error: {message}", path=source, line=line, column=col)


def _check_states(check: _Checker, value: object, width: float, height: float) -> StateGrid:
    path: KeyPath = ("states",)
    t = check.table(path, value, {"origin_mm", "cell_mm", "rows", "cols"}, {"goal"})
    origin = check.point((*path, "origin_mm"), t["origin_mm"])
    cell = check.positive((*path, "cell_mm"), t["cell_mm"])
    rows = check.integer((*path, "rows"), t["rows"], minimum=1)
    cols = check.integer((*path, "cols"), t["cols"], minimum=1)
    x0, y0 = origin
    if x0 < -_EPS or y0 < -_EPS:
        raise check.fail((*path, "origin_mm"), f"{list(origin)} lies outside the arena")
    if x0 + cols * cell > width + _EPS or y0 + rows * cell > height + _EPS:
        raise check.fail(
            path,
            f"the grid of {rows} × {cols} cells of {cell:g} mm from {list(origin)} reaches "
            f"({x0 + cols * cell:g}, {y0 + rows * cell:g}) mm, beyond the arena "
            f"({width:g} × {height:g} mm)",
        )
    n_states = N_HEADINGS * rows * cols
    goal_path = (*path, "goal") if "goal" in t else path
    value = t.get("goal", DEFAULT_GOAL_STATE)
    if isinstance(value, dict):
        goal = _check_goal_table(check, goal_path, value, rows * cols)
    else:
        goal = check.integer(goal_path, value, minimum=0)
    if goal >= n_states:
        raise check.fail(goal_path, f"goal state {goal} is not in 0..{n_states - 1}")
    return StateGrid(origin_mm=origin, cell_mm=cell, rows=rows, cols=cols, goal=goal)


def _check_goal_table(
    check: _Checker, path: KeyPath, value: dict[str, Any], n_positions: int
) -> int:
    """``goal = { position = 3, heading = "E" }`` → the state ``4·position + heading``."""
    t = check.table(path, value, {"position", "heading"}, set())
    position = check.integer((*path, "position"), t["position"], minimum=0)
    if position >= n_positions:
        raise check.fail((*path, "position"), f"position {position} is not in 0..{n_positions - 1}")
    heading = check.string((*path, "heading"), t["heading"])
    if heading not in Heading.__members__:
        raise check.fail((*path, "heading"), f"heading {heading!r} is not one of N, E, S, W")
    return N_HEADINGS * position + Heading[heading]


def _inside_arena(
    check: _Checker,
    path: KeyPath,
    xs: NDArray[np.float64],
    ys: NDArray[np.float64],
    w: float,
    h: float,
) -> None:
    lo_x, hi_x, lo_y, hi_y = float(xs.min()), float(xs.max()), float(ys.min()), float(ys.max())
    if lo_x < -_EPS or lo_y < -_EPS or hi_x > w + _EPS or hi_y > h + _EPS:
        raise check.fail(
            path,
            f"extends outside the arena (x {lo_x:g}..{hi_x:g}, y {lo_y:g}..{hi_y:g} mm; "
            f"the arena is 0..{w:g} × 0..{h:g} mm)",
        )


def _check_wall(check: _Checker, path: KeyPath, value: object, w: float, h: float) -> Wall:
    t = check.table(path, value, {"from_mm", "to_mm", "thickness_mm"}, set())
    start = check.point((*path, "from_mm"), t["from_mm"])
    end = check.point((*path, "to_mm"), t["to_mm"])
    thickness = check.positive((*path, "thickness_mm"), t["thickness_mm"])
    if math.dist(start, end) <= _EPS:
        raise check.fail((*path, "to_mm"), "a wall needs two different end points")
    wall = Wall(start_mm=start, end_mm=end, thickness_mm=thickness)
    corners = wall.corners()
    _inside_arena(check, path, corners[:, 0], corners[:, 1], w, h)
    return wall


def _check_rectangle(
    check: _Checker, path: KeyPath, value: object, w: float, h: float
) -> Rectangle:
    t = check.table(path, value, {"min_mm", "max_mm"}, set())
    lo = check.point((*path, "min_mm"), t["min_mm"])
    hi = check.point((*path, "max_mm"), t["max_mm"])
    if not (lo[0] < hi[0] and lo[1] < hi[1]):
        raise check.fail((*path, "max_mm"), f"max_mm {list(hi)} must exceed min_mm {list(lo)}")
    _inside_arena(check, path, np.array([lo[0], hi[0]]), np.array([lo[1], hi[1]]), w, h)
    return Rectangle(min_mm=lo, max_mm=hi)


def _check_circle(check: _Checker, path: KeyPath, value: object, w: float, h: float) -> Circle:
    t = check.table(path, value, {"centre_mm", "radius_mm"}, set())
    c = check.point((*path, "centre_mm"), t["centre_mm"])
    r = check.positive((*path, "radius_mm"), t["radius_mm"])
    _inside_arena(check, path, np.array([c[0] - r, c[0] + r]), np.array([c[1] - r, c[1] + r]), w, h)
    return Circle(centre_mm=c, radius_mm=r)


# ---- rasterisation ------------------------------------------------------------------------


BYTES_PER_CELL = 48
"""Peak memory of building a world per grid cell [bytes]: the cell centres' coordinates,
the occupancy and its temporaries, and the clearance transform (43 measured with tracemalloc
on the shipped maps at 1 and 2 mm, rounded up)."""
MAX_WORLD_BYTES = 2 << 30
"""The largest estimated memory a world may take to build [bytes] (2 GiB: at the default
2 mm resolution an arena of about 13 m × 13 m; the Khepera's is 1 m × 1 m)."""


def grid_shape(spec: MapSpec, resolution_mm: float) -> tuple[int, int]:
    """``(ny, nx)``: the occupancy grid's shape for ``resolution_mm`` [mm] cells."""
    nx = math.ceil(spec.width_mm / resolution_mm - 1e-9)
    ny = math.ceil(spec.height_mm / resolution_mm - 1e-9)
    return ny, nx


def world_bytes(spec: MapSpec, resolution_mm: float) -> int:
    """Estimated peak memory of rasterising ``spec`` into a world [bytes]
    (:data:`BYTES_PER_CELL` per grid cell)."""
    ny, nx = grid_shape(spec, resolution_mm)
    return BYTES_PER_CELL * ny * nx


def _check_size(spec: MapSpec, resolution_mm: float) -> None:
    """Refuses, before any allocation, a map whose world would need more than
    :data:`MAX_WORLD_BYTES`."""
    need = world_bytes(spec, resolution_mm)
    if need > MAX_WORLD_BYTES:
        ny, nx = grid_shape(spec, resolution_mm)
        raise spec.error(
            ("arena",),
            f"arena: {spec.width_mm:g} × {spec.height_mm:g} mm at {resolution_mm:g} mm per "
            f"grid cell is a {nx:,} × {ny:,} grid that would need about {need / 2**30:,.1f} GiB "
            f"to build; the limit is {MAX_WORLD_BYTES / 2**30:g} GiB (a smaller arena or a "
            "coarser resolution fits)",
        )


def rasterise(spec: MapSpec, resolution_mm: float = 2.0) -> NDArray[np.uint8]:
    """The occupancy grid of a map, ``uint8`` of shape ``(ny, nx)`` (1 = occupied).

    A grid cell is occupied when its centre lies in a shape (boundaries included) or outside
    the arena (``nx = ceil(width / r)`` may overshoot it). The border walls are the bands of
    ``border_mm`` along the four sides of the arena.

    Raises:
        MapError: the world would need more than :data:`MAX_WORLD_BYTES` (checked before
            anything is allocated; the message gives the estimate).
    """
    if not resolution_mm > 0:
        raise ValueError(f"resolution_mm must be > 0, got {resolution_mm}")
    _check_size(spec, resolution_mm)
    r = resolution_mm
    ny, nx = grid_shape(spec, r)
    xc = (np.arange(nx) + 0.5) * r
    yc = (np.arange(ny) + 0.5) * r
    gx, gy = np.meshgrid(xc, yc)  # (ny, nx)
    b = spec.border_mm
    occ = (gx > spec.width_mm) | (gy > spec.height_mm)
    occ |= (gx <= b + _EPS) | (gy <= b + _EPS)
    occ |= (gx >= spec.width_mm - b - _EPS) | (gy >= spec.height_mm - b - _EPS)
    for rect in spec.rectangles:
        occ |= _box(gx, gy, rect.min_mm, rect.max_mm)
    for circle in spec.circles:
        cx, cy = circle.centre_mm
        occ |= (gx - cx) ** 2 + (gy - cy) ** 2 <= circle.radius_mm**2 + _EPS
    for wall in spec.walls:
        occ |= _wall(gx, gy, wall)
    return np.ascontiguousarray(occ, dtype=np.uint8)


def _box(
    gx: NDArray[np.float64], gy: NDArray[np.float64], lo: Point, hi: Point
) -> NDArray[np.bool_]:
    return (gx >= lo[0] - _EPS) & (gx <= hi[0] + _EPS) & (gy >= lo[1] - _EPS) & (gy <= hi[1] + _EPS)


def _wall(gx: NDArray[np.float64], gy: NDArray[np.float64], wall: Wall) -> NDArray[np.bool_]:
    (px, py), (qx, qy) = wall.start_mm, wall.end_mm
    length = math.hypot(qx - px, qy - py)
    ux, uy = (qx - px) / length, (qy - py) / length
    mx, my = 0.5 * (px + qx), 0.5 * (py + qy)
    h = 0.5 * wall.thickness_mm
    along = (gx - mx) * ux + (gy - my) * uy
    across = -(gx - mx) * uy + (gy - my) * ux
    return (np.abs(along) <= 0.5 * length + h + _EPS) & (np.abs(across) <= h + _EPS)


def build_world(spec: MapSpec, *, resolution_mm: float = 2.0) -> World:
    """Rasterise a map into a `World` and check that every state cell has room for the robot.

    Raises:
        MapError: a position's cell has no collision-free point (a disc of the robot's
            collision radius, 30 mm) at the ``[states]`` table's line, or the world would
            need too much memory (see `rasterise`).
    """
    g = spec.states
    world = World(
        grid=rasterise(spec, resolution_mm),
        resolution_mm=resolution_mm,
        width_mm=spec.width_mm,
        height_mm=spec.height_mm,
        x0_mm=g.origin_mm[0],
        y0_mm=g.origin_mm[1],
        cell_mm=g.cell_mm,
        rows=g.rows,
        cols=g.cols,
        goal_state=g.goal,
        name=spec.name,
        map=spec,
    )
    for position in range(world.n_positions):
        try:
            world.free_cell_centre(position, ROBOT_RADIUS_MM)
        except InputError as exc:
            row, col = divmod(position, g.cols)
            raise spec.error(
                ("states",), f"states: state cell blocked: {exc.message} (row {row}, column {col})"
            ) from None
    return world


# ---- files and presets --------------------------------------------------------------------


def read_map(name_or_path: str | Path) -> MapSpec:
    """Read a map by preset name (see `PRESETS`) or file path, without rasterising it.

    Raises:
        MapError: not a preset and no such file (the message lists the presets), or an
            invalid file (see `parse_map`).
    """
    preset = PRESETS.get(name_or_path) if isinstance(name_or_path, str) else None
    if preset is not None:
        resource = resources.files("twolayer.sim") / "maps" / preset
        return parse_map(resource.read_text(encoding="utf-8"), source=str(resource))
    path = Path(name_or_path)
    if not path.is_file():
        presets = ", ".join(sorted(PRESETS))
        raise MapError(
            f"unknown map {str(name_or_path)!r}: neither a preset ({presets}) nor a file"
        )
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise MapError(f"cannot read the map: {exc}", path=str(path)) from None
    return parse_map(text, source=str(path))


def load_map(name_or_path: str | Path, *, resolution_mm: float = 2.0) -> World:
    """The `World` of a preset (``"default"``, ``"office"``, ``"large"``, ``"empty"``) or file.

    Raises:
        MapError: see `read_map` and `build_world`.
    """
    return build_world(read_map(name_or_path), resolution_mm=resolution_mm)


# ---- writing ------------------------------------------------------------------------------


def _num(x: float) -> str:
    return repr(float(x))


def _pt(p: Point) -> str:
    return f"[{_num(p[0])}, {_num(p[1])}]"


_ESCAPES = {"\\": "\\\\", '"': '\\"', "\n": "\\n", "\t": "\\t", "\r": "\\r"}


def _toml_string(s: str) -> str:
    """``s`` as a TOML basic string (control characters escaped)."""
    out = []
    for ch in s:
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def dump_map(spec: MapSpec) -> str:
    """The text of a map file for ``spec``; ``parse_map(dump_map(spec)) == spec``."""
    g = spec.states
    lines = [
        f"format = {FORMAT_VERSION}",
        f"name = {_toml_string(spec.name)}",
        f"description = {_toml_string(spec.description)}",
        "",
        "[arena]",
        f"width_mm = {_num(spec.width_mm)}",
        f"height_mm = {_num(spec.height_mm)}",
        f"border_mm = {_num(spec.border_mm)}",
        "",
        "[states]",
        f"origin_mm = {_pt(g.origin_mm)}",
        f"cell_mm = {_num(g.cell_mm)}",
        f"rows = {g.rows}",
        f"cols = {g.cols}",
        f"goal = {g.goal}",
    ]
    sections: list[tuple[str, tuple[Any, ...], Callable[[Any], list[str]]]] = [
        (
            "walls",
            spec.walls,
            lambda w: [
                f"from_mm = {_pt(w.start_mm)}",
                f"to_mm = {_pt(w.end_mm)}",
                f"thickness_mm = {_num(w.thickness_mm)}",
            ],
        ),
        (
            "rectangles",
            spec.rectangles,
            lambda r: [f"min_mm = {_pt(r.min_mm)}", f"max_mm = {_pt(r.max_mm)}"],
        ),
        (
            "circles",
            spec.circles,
            lambda c: [f"centre_mm = {_pt(c.centre_mm)}", f"radius_mm = {_num(c.radius_mm)}"],
        ),
    ]
    for title, items, render in sections:
        for item in items:
            lines += ["", f"[[{title}]]", *render(item)]
    return "\n".join(lines) + "\n"
