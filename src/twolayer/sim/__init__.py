"""The Khepera robot simulator: the world (map files, occupancy grid, state abstraction) and
the robot that moves in it.

The world side is imported eagerly; the robot side (`Simulator`, `BatchSimulator` and their
results, `Faults`) and the Gymnasium environment (`KheperaNavEnv`) are imported on first use,
so that ``import twolayer.sim`` does not compile or load the robot's kernels. Importing the
package registers the environment id ``twolayer/KheperaNav-v0`` with Gymnasium (by name only;
`twolayer.sim.env` is imported when ``gymnasium.make`` needs it). `twolayer.sim.render` is not
exported: import it where pictures are wanted.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from twolayer.sim import _kernel_cache as _kernel_cache  # first: guards the kernel caches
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
)
from twolayer.sim.registration import ENV_ID, register_envs
from twolayer.sim.states import (
    COMPASS_ANGLES,
    N_HEADINGS,
    Heading,
    heading_index,
    heading_indices,
    position_index,
    position_indices,
    state_index,
    state_indices,
    wrap_angle,
    wrap_angles,
)
from twolayer.sim.world import ROBOT_RADIUS_MM, World

if TYPE_CHECKING:
    from twolayer.sim.env import KheperaNavEnv
    from twolayer.sim.faults import Faults, ImpairmentMode
    from twolayer.sim.simulator import BatchSimulator, BatchStepResult, Simulator, StepResult

# ---- imported lazily: name -> module -----------------------------------------------------
_LAZY = {
    "BatchSimulator": "twolayer.sim.simulator",
    "BatchStepResult": "twolayer.sim.simulator",
    "Simulator": "twolayer.sim.simulator",
    "StepResult": "twolayer.sim.simulator",
    "Faults": "twolayer.sim.faults",
    "ImpairmentMode": "twolayer.sim.faults",
    "KheperaNavEnv": "twolayer.sim.env",
}

__all__ = [
    "COMPASS_ANGLES",
    "ENV_ID",
    "N_HEADINGS",
    "PRESETS",
    "ROBOT_RADIUS_MM",
    "BatchSimulator",
    "BatchStepResult",
    "Circle",
    "Faults",
    "Heading",
    "ImpairmentMode",
    "KheperaNavEnv",
    "MapError",
    "MapSpec",
    "Rectangle",
    "Simulator",
    "StateGrid",
    "StepResult",
    "Wall",
    "World",
    "build_world",
    "dump_map",
    "heading_index",
    "heading_indices",
    "load_map",
    "parse_map",
    "position_index",
    "position_indices",
    "rasterise",
    "read_map",
    "state_index",
    "state_indices",
    "wrap_angle",
    "wrap_angles",
]


register_envs()


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
