"""``twolayer sim ...``: the simulator's commands.

- ``show MAP -o map.png``: draw a map with its state numbers;
- ``drive``: drive with fixed wheel speeds from a pose and report where the robot ends;
- ``ir-curve``: the noise-free reading of one sensor facing a straight wall vs distance;
- ``demo``: an episode in a map with a reactive obstacle-avoiding driver, drawn to PNG and GIF.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from twolayer.cli._args import at_least, seed
from twolayer.errors import InputError
from twolayer.outdir import check_file, check_folder

__all__ = ["register"]


_speed = at_least(-10, 10)
_count = at_least(0)
_FIGURES = (".png", ".svg")


def _figure_path(text: str, default_name: str) -> Path:
    """Where a figure given as ``-o TEXT`` goes: ``TEXT/default_name`` for a folder,
    ``TEXT.png`` without a suffix; checked before any work."""
    path = Path(text)
    if path.is_dir():
        path = path / default_name
    elif not path.suffix:
        path = path.with_suffix(".png")
    if path.suffix.lower() not in _FIGURES:
        raise InputError(f"{path}: cannot draw a {path.suffix} file; name a .png or .svg file")
    return check_file(path)


def register(groups: argparse._SubParsersAction) -> None:
    parser = groups.add_parser("sim", help="the Khepera simulator", description=__doc__)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    show = sub.add_parser("show", help="draw a map with its state numbers")
    show.add_argument("map", help="a preset name (default, office, large, empty) or a .toml file")
    show.add_argument("-o", "--output", default="map.png", help="PNG or SVG file to write")
    show.add_argument("--no-states", action="store_true", help="label positions only")
    show.set_defaults(func=_show)

    drive = sub.add_parser("drive", help="drive with fixed wheel speeds and report the pose")
    drive.add_argument("--map", default="default", help="preset name or .toml file")
    drive.add_argument("--left", type=_speed, required=True, help="left wheel speed, -10..10")
    drive.add_argument("--right", type=_speed, required=True, help="right wheel speed, -10..10")
    drive.add_argument("--ticks", type=_count, required=True, help="ticks to drive")
    drive.add_argument(
        "--pose",
        type=float,
        nargs=3,
        metavar=("X", "Y", "HEADING"),
        help="start pose in mm, mm, rad (default: the centre of the first free cell, facing N)",
    )
    drive.add_argument("--no-noise", action="store_true", help="switch motor and IR noise off")
    drive.add_argument("--seed", type=seed, default=0, help="random seed (default 0)")
    drive.add_argument("--json", action="store_true", help="print one JSON object")
    drive.set_defaults(func=_drive)

    curve = sub.add_parser("ir-curve", help="noise-free IR reading vs distance to a wall")
    curve.add_argument(
        "--angle", type=float, default=0.0, help="angle of the wall to the sensor [deg]"
    )
    curve.add_argument("--json", action="store_true", help="print a JSON list")
    curve.add_argument("-o", "--output", help="also plot the curve to this PNG/SVG file")
    curve.set_defaults(func=_ir_curve)

    demo = sub.add_parser("demo", help="run and draw an episode (the default main job)")
    demo.add_argument("-o", "--output", default="twolayer-out", help="output folder")
    demo.add_argument("--map", default="default", help="preset name or .toml file")
    demo.add_argument("--ticks", type=_count, default=1500, help="episode length (1500)")
    demo.add_argument("--start-state", type=int, default=0, help="start state (0)")
    demo.add_argument("--seed", type=seed, default=0, help="random seed (0)")
    demo.set_defaults(func=_demo)


# ---- show ----------------------------------------------------------------------------------


def _show(args: argparse.Namespace) -> int:
    from twolayer.sim import load_map
    from twolayer.sim.render import save_map_png

    path = _figure_path(args.output, "map.png")
    world = load_map(args.map)
    path = save_map_png(world, path, show_states=not args.no_states)
    print(f"{path}: {world.name}, {world.n_states} states, goal {world.goal_state}")
    return 0


# ---- drive ---------------------------------------------------------------------------------


def _pose_dict(pose: Any) -> dict[str, float]:
    x, y, theta = (float(v) for v in pose)
    return {"x": x, "y": y, "heading": theta}


def _start_pose(world: Any, pose: list[float] | None) -> tuple[float, float, float]:
    if pose is None:
        for position in range(world.n_positions):
            try:
                x, y = world.free_cell_centre(position)
            except InputError:
                continue
            return (x, y, math.pi / 2.0)
        raise InputError("the map has no free cell to start in")
    x, y, theta = pose
    if not world.is_free(x, y):
        raise InputError(f"start pose ({x:g}, {y:g}) mm is not collision-free in this map")
    return (x, y, theta)


def _drive(args: argparse.Namespace) -> int:
    from twolayer.sim import Simulator, load_map

    world = load_map(args.map)
    start = _start_pose(world, args.pose)
    sim = Simulator(world, noise=not args.no_noise, rng=np.random.default_rng(args.seed))
    sim.reset(start)
    bumped = False
    for _ in range(args.ticks):
        bumped = bool(sim.step(args.left, args.right).bump) or bumped
    final = tuple(float(v) for v in sim.pose)
    state = world.state_of(*final)
    report: dict[str, Any] = {
        "start": _pose_dict(start),
        "final": _pose_dict(final),
        "state": int(state),
        "bump": bumped,
    }
    if args.json:
        print(json.dumps(report))
    else:
        for key in ("start", "final"):
            p = report[key]
            print(f"{key:6s} x={p['x']:.2f} mm  y={p['y']:.2f} mm  heading={p['heading']:.4f} rad")
        print(f"state  {state}")
        print(f"bump   {'yes' if bumped else 'no'}")
    return 0


# ---- ir-curve ------------------------------------------------------------------------------


def _ir_curve(args: argparse.Namespace) -> int:
    from twolayer.sim.ir import ir_reading_at_wall

    if not -90.0 < args.angle < 90.0:
        raise InputError(f"--angle must be strictly between -90 and 90 degrees, got {args.angle}")
    figure = _figure_path(args.output, "ir-curve.png") if args.output else None
    distances = np.arange(0, 81, dtype=np.float64)
    readings = [ir_reading_at_wall(float(d), math.radians(args.angle)) for d in distances]
    rows = [
        {"distance_mm": float(d), "reading": float(r)}
        for d, r in zip(distances, readings, strict=True)
    ]
    if figure is not None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(6, 4), dpi=120)
        ax = fig.add_subplot()
        ax.step(distances, readings, where="mid")
        ax.set_xlabel("distance from the sensor to the wall [mm]")
        ax.set_ylabel("reading (noise-free)")
        ax.set_title(f"Khepera IR sensor facing a wall at {args.angle:g}°")
        ax.grid(alpha=0.3)
        figure.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(figure)
    if args.json:
        print(json.dumps(rows))
    else:
        print("distance_mm reading")
        for row in rows:
            print(f"{row['distance_mm']:11.0f} {row['reading']:7.1f}")
    return 0


# ---- demo ----------------------------------------------------------------------------------


def _avoid(readings: np.ndarray) -> tuple[int, int]:
    """A reactive driver: forward, turning away from the side whose sensors read more."""
    left = readings[0] + readings[1] + 0.5 * readings[2]
    right = readings[5] + readings[4] + 0.5 * readings[3]
    front = max(readings[2], readings[3])
    if front > 600.0:
        return (-6, 6) if right > left else (6, -6)
    turn = int(np.clip((left - right) / 150.0, -6, 6))
    return (8 + turn, 8 - turn)


def _demo(args: argparse.Namespace) -> int:
    from twolayer.sim import Simulator, load_map
    from twolayer.sim.render import save_gif, save_map_png

    out = check_folder(args.output)
    world = load_map(args.map)
    if not 0 <= args.start_state < world.n_states:
        raise InputError(f"--start-state {args.start_state} is not in 0..{world.n_states - 1}")
    rng = np.random.default_rng(args.seed)
    start = world.sample_pose(args.start_state, rng)
    sim = Simulator(world, rng=rng)
    sim.reset(start)
    out.mkdir(parents=True, exist_ok=True)
    poses = [np.array(start)]
    readings = [np.array(sim.readings(), dtype=np.float64)]
    states = [world.state_of(*start)]
    bumps = 0
    try:
        for _ in range(args.ticks):
            result = sim.step(*_avoid(readings[-1]))
            poses.append(np.array(result.pose, dtype=np.float64))
            readings.append(np.array(result.readings, dtype=np.float64))
            states.append(int(result.state))
            bumps += bool(result.bump)
            if states[-1] == world.goal_state:
                break
    finally:
        # Whatever ran is saved, also when interrupted.
        traj = np.array(poses)
        np.savetxt(
            out / "trajectory.csv",
            np.column_stack([traj, np.array(states)]),
            delimiter=",",
            header="x_mm,y_mm,theta_rad,state",
            comments="",
            fmt=["%.4f", "%.4f", "%.6f", "%d"],
        )
    reached = states[-1] == world.goal_state
    png = save_map_png(
        world, out / "episode.png", trajectories=[traj], labels=[f"start state {states[0]}"]
    )
    gif = save_gif(world, traj, out / "episode.gif", readings=np.array(readings), every=10)
    summary = {
        "map": world.name,
        "seed": args.seed,
        "ticks": len(poses) - 1,
        "start_state": states[0],
        "final_state": states[-1],
        "reached_goal": bool(reached),
        "bumps": bumps,
        "states_visited": len(set(states)),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(
        f"{summary['ticks']} ticks in {world.name}: start state {states[0]}, "
        f"final state {states[-1]}{' (goal)' if reached else ''}, "
        f"{summary['states_visited']} states visited, {bumps} bumps"
    )
    print(f"wrote {png}, {gif}, {out / 'trajectory.csv'}, {out / 'summary.json'}")
    return 0
