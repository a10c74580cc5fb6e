"""Map files: the format, its errors (file and line), rasterisation and the shipped maps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from twolayer.errors import InputError
from twolayer.sim.maps import (
    PRESETS,
    Circle,
    MapError,
    MapSpec,
    Rectangle,
    StateGrid,
    Wall,
    build_world,
    dump_map,
    load_map,
    parse_map,
    rasterise,
    read_map,
    world_bytes,
)
from twolayer.sim.world import World

# A hand-written map that sets every field. Cells are 80 mm so that the robot (a disc of
# 30 mm) fits in each; the obstacles keep every cell's centre free.
ROOM = """\
format = 1
name = "test room"
description = '''A room for the tests,
with a wall, a box and a pillar.'''

[arena]
width_mm = 252.0
height_mm = 172.0
border_mm = 6.0

[states]
origin_mm = [6.0, 6.0]
cell_mm = 80.0
rows = 2
cols = 3
goal = 9

[[walls]]
from_mm = [86.0, 6.0]
to_mm = [86.0, 50.0]
thickness_mm = 4.0

[[walls]]
from_mm = [130.0, 20.0]
to_mm = [150.0, 40.0]
thickness_mm = 2

[[rectangles]]
min_mm = [230.0, 150.0]
max_mm = [246.0, 166.0]

[[circles]]
centre_mm = [96.0, 156.0]
radius_mm = 5.0
"""


def _line_of(text: str, marker: str = "# <-") -> int:
    """The 1-based number of the line that carries ``marker``."""
    (number,) = [i for i, line in enumerate(text.splitlines(), start=1) if marker in line]
    return number


def test_a_hand_written_map_gives_every_field() -> None:
    spec = parse_map(ROOM, source="room.toml")
    assert spec.name == "test room"
    assert spec.description == "A room for the tests,\nwith a wall, a box and a pillar."
    assert (spec.width_mm, spec.height_mm, spec.border_mm) == (252.0, 172.0, 6.0)
    assert spec.states == StateGrid(origin_mm=(6.0, 6.0), cell_mm=80.0, rows=2, cols=3, goal=9)
    assert spec.walls == (
        Wall(start_mm=(86.0, 6.0), end_mm=(86.0, 50.0), thickness_mm=4.0),
        Wall(start_mm=(130.0, 20.0), end_mm=(150.0, 40.0), thickness_mm=2.0),
    )
    assert spec.rectangles == (Rectangle(min_mm=(230.0, 150.0), max_mm=(246.0, 166.0)),)
    assert spec.circles == (Circle(centre_mm=(96.0, 156.0), radius_mm=5.0),)
    assert spec.source == "room.toml"


def test_optional_fields_take_their_documented_defaults() -> None:
    text = """\
name = "bare"
[arena]
width_mm = 400
height_mm = 400
[states]
origin_mm = [0, 0]
cell_mm = 100
rows = 4
cols = 4
"""
    spec = parse_map(text)
    assert spec.description == ""
    assert spec.border_mm == 10.0
    assert spec.states.goal == 13
    assert spec.walls == spec.rectangles == spec.circles == ()
    world = build_world(spec)
    assert world.grid[:, :5].all() and world.grid[:, -5:].all()  # 10 mm border walls
    assert not world.grid[5:-5, 5:-5].any()


def test_the_goal_may_be_given_as_position_and_heading() -> None:
    text = _replace("goal = 9", 'goal = { position = 5, heading = "W" }')
    assert parse_map(text).states.goal == 4 * 5 + 3
    bad = _replace("goal = 9", 'goal = { position = 5, heading = "NE" }  # <-')
    with pytest.raises(MapError, match="heading 'NE' is not one of N, E, S, W") as info:
        parse_map(bad, source="g.toml")
    assert info.value.line == _line_of(bad)
    bad = _replace("goal = 9", 'goal = { position = 6, heading = "N" }  # <-')
    with pytest.raises(MapError, match=r"goal.position: position 6 is not in 0\.\.5"):
        parse_map(bad, source="g.toml")


def test_writing_and_reading_a_map_gives_the_same_map() -> None:
    spec = parse_map(ROOM, source="room.toml")
    text = dump_map(spec)
    again = parse_map(text, source="again.toml")
    assert again == spec
    assert again.source == "again.toml"


@st.composite
def _maps(draw: st.DrawFn) -> MapSpec:
    """Random valid maps: every shape inside the arena by construction."""
    w = draw(st.floats(50.0, 2000.0))
    h = draw(st.floats(50.0, 2000.0))
    border = draw(st.floats(0.0, min(w, h) / 2 - 1.0))
    rows, cols = draw(st.integers(1, 5)), draw(st.integers(1, 5))
    cell = draw(st.floats(1.0, min(w / cols, h / rows)))
    x0 = draw(st.floats(0.0, w - cols * cell))
    y0 = draw(st.floats(0.0, h - rows * cell))
    goal = draw(st.integers(0, 4 * rows * cols - 1))

    def point(margin: float = 0.0) -> tuple[float, float]:
        return (draw(st.floats(margin, w - margin)), draw(st.floats(margin, h - margin)))

    walls = []
    for _ in range(draw(st.integers(0, 3))):
        t = draw(st.floats(0.5, 10.0))
        a, b = point(t), point(t)
        if abs(a[0] - b[0]) + abs(a[1] - b[1]) > 1.0:
            walls.append(Wall(start_mm=a, end_mm=b, thickness_mm=t / 2))
    rectangles = []
    for _ in range(draw(st.integers(0, 3))):
        (ax, ay), (bx, by) = point(), point()
        if ax != bx and ay != by:
            lo, hi = (min(ax, bx), min(ay, by)), (max(ax, bx), max(ay, by))
            rectangles.append(Rectangle(min_mm=lo, max_mm=hi))
    circles = []
    for _ in range(draw(st.integers(0, 3))):
        r = draw(st.floats(0.5, 20.0))
        circles.append(Circle(centre_mm=point(20.0), radius_mm=r))
    return MapSpec(
        name=draw(st.text(max_size=20)),
        description=draw(st.text(max_size=60)),
        width_mm=w,
        height_mm=h,
        border_mm=border,
        states=StateGrid(origin_mm=(x0, y0), cell_mm=cell, rows=rows, cols=cols, goal=goal),
        walls=tuple(walls),
        rectangles=tuple(rectangles),
        circles=tuple(circles),
    )


@settings(max_examples=80, deadline=None)
@given(spec=_maps())
def test_any_valid_map_survives_a_write_and_read(spec: MapSpec) -> None:
    assert parse_map(dump_map(spec)) == spec


@pytest.mark.parametrize("name", sorted(set(PRESETS.values())))
def test_every_shipped_map_survives_a_write_and_read(name: str) -> None:
    spec = read_map(name.removesuffix(".toml"))
    assert parse_map(dump_map(spec)) == spec


def test_a_map_is_found_by_preset_or_by_path(tmp_path: Path) -> None:
    path = tmp_path / "room.toml"
    path.write_text(ROOM, encoding="utf-8")
    world = load_map(path)
    assert isinstance(world, World) and world.name == "test room"
    assert load_map(str(path)).map == world.map
    assert np.array_equal(load_map("default").grid, load_map("office").grid)


def test_an_unknown_map_name_lists_the_presets() -> None:
    with pytest.raises(MapError) as info:
        load_map("nowhere")
    message = str(info.value)
    assert "'nowhere'" in message
    for preset in PRESETS:
        assert preset in message


# ---- errors name the file and the line ---------------------------------------------------


def _replace(old: str, new: str) -> str:
    assert old in ROOM
    return ROOM.replace(old, new, 1)


ERRORS = {
    "unknown top-level key": (ROOM + "colour = 'red'  # <-\n", "unknown key 'colour'"),
    "unknown key in an arena": (
        _replace("border_mm = 6.0", "border_mm = 6.0\ndepth_mm = 3.0  # <-"),
        "arena.depth_mm: unknown key 'depth_mm'",
    ),
    "unknown key in the second wall": (
        _replace("thickness_mm = 2", "thickness_mm = 2\ncolor = 1  # <-"),
        "walls[1].color: unknown key",
    ),
    "string for a number": (
        _replace("width_mm = 252.0", 'width_mm = "wide"  # <-'),
        "arena.width_mm: expected a number, got a string",
    ),
    "boolean for a number": (
        _replace("radius_mm = 5.0", "radius_mm = true  # <-"),
        "circles[0].radius_mm: expected a number, got a boolean",
    ),
    "float for an integer": (
        _replace("rows = 2", "rows = 2.0  # <-"),
        "states.rows: expected an integer, got a number",
    ),
    "point of three numbers": (
        _replace("origin_mm = [6.0, 6.0]", "origin_mm = [6.0, 6.0, 1.0]  # <-"),
        "expected a point [x, y]",
    ),
    "negative radius": (
        _replace("radius_mm = 5.0", "radius_mm = -5.0  # <-"),
        "circles[0].radius_mm: must be > 0, got -5",
    ),
    "zero cell size": (
        _replace("cell_mm = 80.0", "cell_mm = 0  # <-"),
        "states.cell_mm: must be > 0",
    ),
    "negative border": (
        _replace("border_mm = 6.0", "border_mm = -1.0  # <-"),
        "arena.border_mm: must be ≥ 0",
    ),
    "rectangle out of the arena": (
        _replace("[[rectangles]]", "[[rectangles]]  # <-").replace(
            "max_mm = [246.0, 166.0]", "max_mm = [246.0, 180.0]"
        ),
        "rectangles[0]: extends outside the arena",
    ),
    "circle out of the arena": (
        _replace("[[circles]]", "[[circles]]  # <-").replace(
            "centre_mm = [96.0, 156.0]", "centre_mm = [2.0, 156.0]"
        ),
        "circles[0]: extends outside the arena",
    ),
    "wall out of the arena": (
        _replace("[[walls]]\nfrom_mm = [130.0", "[[walls]]  # <-\nfrom_mm = [130.0").replace(
            "to_mm = [150.0, 40.0]", "to_mm = [251.0, 40.0]"
        ),
        "walls[1]: extends outside the arena",
    ),
    "goal out of range": (_replace("goal = 9", "goal = 24  # <-"), "goal state 24 is not in 0..23"),
    "state grid beyond the arena": (
        _replace("[states]", "[states]  # <-").replace("cols = 3", "cols = 4"),
        "beyond the arena",
    ),
    "missing key": (
        _replace("[arena]", "[arena]  # <-").replace("height_mm = 172.0\n", ""),
        "missing required key 'height_mm'",
    ),
    "inverted rectangle": (
        _replace("max_mm = [246.0, 166.0]", "max_mm = [220.0, 166.0]  # <-"),
        "must exceed min_mm",
    ),
    "zero-length wall": (
        _replace("to_mm = [86.0, 50.0]", "to_mm = [86.0, 6.0]  # <-"),
        "two different end points",
    ),
    "unsupported format": (_replace("format = 1", "format = 2  # <-"), "unsupported format 2"),
    "walls as one table": (
        _replace("[[walls]]\nfrom_mm = [86.0", "[walls]  # <-\nfrom_mm = [86.0").replace(
            "[[walls]]\nfrom_mm = [130.0, 20.0]\nto_mm = [150.0, 40.0]\nthickness_mm = 2\n", ""
        ),
        "walls: expected an array of tables",
    ),
    "blocked state cell": (
        _replace("[states]", "[states]  # <-")
        + "\n[[rectangles]]\nmin_mm = [6.0, 86.0]\nmax_mm = [86.0, 166.0]\n",
        "state cell blocked: position 0",
    ),
    "syntax error": (_replace("rows = 2", "rows = = 2  # <-"), "TOML syntax error"),
}


@pytest.mark.parametrize("case", sorted(ERRORS))
def test_each_map_error_names_the_file_and_the_line(case: str) -> None:
    text, expected = ERRORS[case]
    with pytest.raises(MapError) as info:
        build_world(parse_map(text, source="bad.toml"))
    error = info.value
    assert isinstance(error, InputError)
    line = _line_of(text)
    assert (error.path, error.line) == ("bad.toml", line)
    assert str(error).startswith(f"bad.toml:{line}:")
    assert expected in error.message


def test_errors_in_a_file_name_that_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    text = _replace("cell_mm = 80.0", "cell_mm = -80.0  # <-")
    path.write_text(text, encoding="utf-8")
    with pytest.raises(MapError) as info:
        load_map(path)
    assert str(info.value).startswith(f"{path}:{_line_of(text)}:1: states.cell_mm")


def test_keys_are_located_past_multiline_strings_arrays_and_quoted_keys() -> None:
    text = """\
name = "tricky"
description = \"\"\"
[arena]
width_mm = "this is text, not a key"
\"\"\"
[ arena ]  # a spaced header
"width_mm" = 300
height_mm = 300
[states]
origin_mm = [
  0, # a comment ]
  0,
] # an array that spans lines
cell_mm = 100
rows = 3
cols = 3
goal = 36  # <-
"""
    with pytest.raises(MapError) as info:
        parse_map(text, source="t.toml")
    assert info.value.line == _line_of(text)
    assert "states.goal: goal state 36 is not in 0..35" in info.value.message


def test_a_value_in_an_inline_table_points_at_the_enclosing_key() -> None:
    text = ROOM.replace(
        "[[circles]]\ncentre_mm = [96.0, 156.0]\nradius_mm = 5.0\n",
        "",
    ).replace(
        "format = 1\n",
        "format = 1\ncircles = [{ centre_mm = [96.0, 156.0], radius_mm = 0 }]  # <-\n",
    )
    with pytest.raises(MapError) as info:
        parse_map(text, source="i.toml")
    assert info.value.line == _line_of(text)
    assert "circles[0].radius_mm: must be > 0" in info.value.message


# ---- rasterisation -----------------------------------------------------------------------

PLAIN = """\
name = "plain"
[arena]
width_mm = 200.0
height_mm = 80.0
border_mm = {border}
[states]
origin_mm = [110.0, 0.0]
cell_mm = 80.0
rows = 1
cols = 1
goal = 0
"""


def test_a_rectangle_occupies_exactly_its_grid_cells() -> None:
    text = PLAIN.format(border=0) + "[[rectangles]]\nmin_mm = [20.0, 30.0]\nmax_mm = [40.0, 50.0]\n"
    grid = rasterise(parse_map(text), 2.0)
    assert grid.shape == (40, 100) and grid.dtype == np.uint8
    expected = np.zeros((40, 100), np.uint8)
    expected[15:25, 10:20] = 1  # y 30..50 mm, x 20..40 mm
    np.testing.assert_array_equal(grid, expected)


def test_border_walls_have_the_given_thickness() -> None:
    grid = rasterise(parse_map(PLAIN.format(border=10.0)), 2.0)
    inner = np.ones_like(grid)
    inner[5:-5, 5:-5] = 0
    np.testing.assert_array_equal(grid, inner)


def test_a_thick_wall_covers_its_segment_widened_and_capped() -> None:
    text = PLAIN.format(border=0) + (
        "[[walls]]\nfrom_mm = [30.0, 40.0]\nto_mm = [70.0, 40.0]\nthickness_mm = 6.0\n"
    )
    grid = rasterise(parse_map(text), 2.0)
    expected = np.zeros_like(grid)  # cells whose centres lie within y 37..43, x 27..73 mm
    ys = (np.arange(grid.shape[0]) + 0.5) * 2.0
    xs = (np.arange(grid.shape[1]) + 0.5) * 2.0
    expected[np.ix_((ys >= 37) & (ys <= 43), (xs >= 27) & (xs <= 73))] = 1
    np.testing.assert_array_equal(grid, expected)


def test_a_diagonal_wall_covers_points_near_its_line_only() -> None:
    text = PLAIN.format(border=0) + (
        "[[walls]]\nfrom_mm = [20.0, 20.0]\nto_mm = [60.0, 60.0]\nthickness_mm = 8.0\n"
    )
    world = build_world(parse_map(text))
    for t in np.linspace(0.0, 1.0, 11):
        x = 20.0 + 40.0 * t
        assert world.is_occupied(x, x)  # on the segment
        assert not world.is_occupied(x + 6.0, x - 6.0)  # 8.5 mm from the line
    assert world.is_occupied(18.0, 18.0)  # the square cap reaches 4 mm past the end
    assert not world.is_occupied(14.0, 14.0)


def test_a_circle_occupies_the_cells_whose_centres_lie_inside() -> None:
    text = PLAIN.format(border=0) + "[[circles]]\ncentre_mm = [50.0, 40.0]\nradius_mm = 9.0\n"
    world = build_world(parse_map(text))
    assert world.is_occupied(50.0, 40.0)
    assert world.is_occupied(50.0 + 7.9, 40.0)
    assert not world.is_occupied(50.0 + 10.5, 40.0)
    assert not world.is_occupied(50.0 + 7.0, 40.0 + 7.0)  # 9.9 mm from the centre
    assert int(world.grid.sum()) == pytest.approx(np.pi * 9.0**2 / 4.0, rel=0.15)


# ---- the shipped maps --------------------------------------------------------------------


def _reachable_positions(world: World, radius_mm: float) -> dict[int, int]:
    """Flood fill of the free configurations of a disc robot → label of each cell's centre.

    The obstacles (and the outside of the grid) are grown by the robot's radius plus one grid
    cell; the remaining free grid cells are labelled by 4-connected components.
    """
    r = world.resolution_mm
    k = int(np.ceil(radius_mm / r)) + 1
    yy, xx = np.mgrid[-k : k + 1, -k : k + 1]
    disc = (xx**2 + yy**2) * r * r <= (radius_mm + r) ** 2
    occupied = np.pad(world.grid.astype(bool), 1, constant_values=True)
    grown = ndimage.binary_dilation(occupied, structure=disc)[1:-1, 1:-1]
    labels, _ = ndimage.label(~grown)
    out = {}
    for position in range(world.n_positions):
        x, y = world.free_cell_centre(position)
        out[position] = int(labels[int(y // r), int(x // r)])
    return out


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_every_shipped_map_is_connected_for_the_robot(preset: str) -> None:
    world = load_map(preset)
    labels = _reachable_positions(world, radius_mm=30.0)
    assert 0 not in labels.values()  # every cell's free point is a free configuration
    assert len(set(labels.values())) == 1, labels
    goal_position = world.goal_state // 4
    assert labels[goal_position] == labels[0]
    for position in range(world.n_positions):
        assert world.is_free(*world.cell_centre(position), 30.0)  # room at every centre
    everything = frozenset(range(world.n_positions))
    assert world.reachable_positions(goal_position) == everything


def test_a_walled_off_cell_is_not_reachable() -> None:
    sealed = ROOM + (
        "\n[[walls]]\nfrom_mm = [166.0, 86.0]\nto_mm = [166.0, 166.0]\nthickness_mm = 4.0\n"
        "\n[[walls]]\nfrom_mm = [166.0, 86.0]\nto_mm = [246.0, 86.0]\nthickness_mm = 4.0\n"
    )  # position 2, the north-east cell, closed on its west and south sides; this also cuts
    # off position 5 below it: its free strip is too low to pass the diagonal wall in 4
    world = build_world(parse_map(sealed))
    labels = _reachable_positions(world, radius_mm=30.0)
    assert len({labels[p] for p in (0, 1, 3, 4)}) == 1
    assert len({labels[0], labels[2], labels[5]}) == 3
    assert world.reachable_positions(0) == frozenset({0, 1, 3, 4})
    assert world.reachable_positions(2) == frozenset({2})
    assert world.reachable_positions(5) == frozenset({5})
    assert build_world(parse_map(ROOM)).reachable_positions(5) == frozenset(range(6))


def test_the_shipped_maps_have_their_documented_sizes() -> None:
    office, large, empty = load_map("default"), load_map("large"), load_map("empty")
    assert (office.n_states, office.goal_state, office.cell_mm) == (64, 13, 140.0)
    assert (large.rows, large.cols, large.n_states, large.goal_state) == (6, 6, 144, 21)
    assert (empty.width_mm, empty.height_mm, empty.n_states, empty.goal_state) == (
        1000.0,
        1000.0,
        64,
        13,
    )
    assert empty.grid[5:-5, 5:-5].sum() == 0  # border walls only
    for world in (office, large, empty):
        assert world.goal_state // 4 == world.cols - 1  # the north-east cell
        assert world.goal_state % 4 == 1  # facing east


def test_the_office_walls_make_cells_differ() -> None:
    world = load_map("office")
    # corridor cells 9 and 10 see walls north of neither and south of both
    for position in (9, 10):
        x, y = world.cell_centre(position)
        assert world.is_occupied(x, y - 68.0)  # the corridor's south wall
        assert not world.is_occupied(x, y + 75.0)  # the doorway north
    # dead end 13 is walled east, open west
    x, y = world.cell_centre(13)
    assert world.is_occupied(x + 68.0, y) and not world.is_occupied(x - 75.0, y)


def test_every_name_the_sim_package_exports_resolves() -> None:
    import twolayer.sim as sim

    for name in sim.__all__:
        assert getattr(sim, name) is not None, name
    assert sim.load_map is load_map and sim.World is World


@pytest.mark.parametrize("preset", ["office", "large"])
def test_a_bad_value_on_any_line_of_a_shipped_map_is_reported_at_that_line(preset: str) -> None:
    source = Path(read_map(preset).source)
    lines = source.read_text(encoding="utf-8").splitlines()
    numeric = [
        i
        for i, line in enumerate(lines)
        if "=" in line
        and not line.startswith("#")
        and line.split("=", 1)[1].strip()[:1] in set("0123456789-[")
    ]
    assert len(numeric) > 20
    for i in numeric:
        key = lines[i].split("=", 1)[0]
        broken = [*lines[:i], f'{key}= "oops"', *lines[i + 1 :]]
        with pytest.raises(MapError) as info:
            parse_map("\n".join(broken), source="m.toml")
        assert info.value.line == i + 1, (i, lines[i], str(info.value))
        assert "got a string" in info.value.message


@pytest.mark.parametrize(("side_mm", "gib"), [("20000.0", "4.5"), ("1e9", "11,175,870,895.4")])
def test_an_arena_too_large_to_rasterise_is_refused_with_its_memory_estimate_first(
    tmp_path: Path, side_mm: str, gib: str
) -> None:
    import tracemalloc

    text = ROOM.replace("width_mm = 252.0", f"width_mm = {side_mm}").replace(
        "height_mm = 172.0", f"height_mm = {side_mm}  # <-"
    )
    path = tmp_path / "huge.toml"
    path.write_text(text)
    arena_line = _line_of(text, "[arena]")
    tracemalloc.start()
    try:
        with pytest.raises(MapError) as info:
            load_map(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    message = str(info.value)
    assert message.startswith(f"{path}:{arena_line}:")
    assert f"about {gib} GiB" in message
    assert "limit is 2 GiB" in message
    assert peak < 1 << 20  # refused before the grid is allocated


def test_the_memory_estimate_covers_what_building_a_world_takes() -> None:
    import tracemalloc

    spec = read_map("large")
    tracemalloc.start()
    try:
        build_world(spec, resolution_mm=1.0)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak <= world_bytes(spec, 1.0) <= 1.25 * peak
    assert world_bytes(spec, 2.0) * 4 == pytest.approx(world_bytes(spec, 1.0), rel=0.01)


def test_the_sim_modules_import_one_another_without_a_cycle() -> None:
    import ast
    import graphlib

    import twolayer.sim

    folder = Path(twolayer.sim.__file__).parent
    graph: dict[str, set[str]] = {}
    for path in folder.glob("*.py"):
        if path.stem == "__init__":
            continue
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("twolayer.sim."):
                deps.add(node.module.split(".")[2])
        graph[path.stem] = deps
    assert "mapspec" in graph["world"]
    assert "world" in graph["maps"]
    list(graphlib.TopologicalSorter(graph).static_order())  # raises CycleError on a cycle
