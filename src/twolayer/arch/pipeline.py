"""The two-layer pipeline as stages that read and write the files of one output folder.

=============  ==========================================  =========================================
stage          reads                                       writes
=============  ==========================================  =========================================
``collect``    the map                                     ``runs.npz``, ``model.POMDP``,
                                                           ``dwell.npz``
``plan``       ``model.POMDP``                             ``policy.alpha``, ``plan.json``
``train``      ``model.POMDP``, ``dwell.npz``,             ``qtables.npz``
               ``policy.alpha``
``evaluate``   the above and ``qtables.npz``               ``metrics.json``
``report``     the above                                   ``trajectories.png``, ``episode.gif``
=============  ==========================================  =========================================

The first three stages (building the architecture) are here; evaluation
(:func:`twolayer.experiments.trial.evaluate_stage`), the report and the whole run
(:mod:`twolayer.experiments.report`) sit one layer up. Each stage writes its files atomically
(temporary file, then rename), so an interrupted run keeps what the earlier stages wrote, and
any stage can run alone on a user's own files — their own ``.POMDP`` model (with a
``dwell.npz``), their own ``.alpha`` policy, their own Q-tables.

Seeds. Every stage derives its streams from the one ``seed``:
``SeedSequence(seed, spawn_key=(k, ...))`` with ``k`` = 0 collect (one child per run, see
:mod:`twolayer.arch.collect`), 1 train (then the pass), 2 evaluate, 3 report. Evaluation runs
the hand-coded and the RL controller on the same stream, so both start from the same poses.
Training and evaluation run the starts in order in one process (the RL modules learn across
them: :func:`run_starts` is the one loop over starts); only the collection is spread over
worker processes, whose results do not depend on their number.

Faults (sensor impairment, actuator failure) are applied in the evaluation (and its report)
only: the model, the policy and the Q-tables are those of the intact robot, as in the paper.

Records. After its files, each stage writes its entry in ``stages.json``: the map, the seed,
the whole configuration, and the SHA-256 of every file it read and wrote
(:func:`record_stage`). Before a stage reads a file that an earlier stage recorded, and that
still has the recorded content, :func:`check_inputs` refuses it when it was made for another
map or seed, or from other inputs than the ones now in the folder (a ``policy.alpha`` solved
from an older ``model.POMDP``). A file the records do not know (a user's own) is read as it
is. One process writes a folder at a time: the command line holds
:func:`twolayer.outdir.lock_folder` on it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twolayer.arch.adapt import AdaptConfig, EventCounts
from twolayer.arch.collect import CollectConfig, collect, save_runs
from twolayer.arch.config import CoderConfig, ControllerConfig, TrackerKind
from twolayer.arch.estimate import EstimateConfig, EstimatedModel, estimate, load_model, save_model
from twolayer.arch.loop import EpisodeResult, run_episode
from twolayer.arch.plan import PlanConfig, PlanResult, load_policy, plan, save_plan
from twolayer.arch.tracker import EventModel
from twolayer.errors import InputError
from twolayer.outdir import atomic_output
from twolayer.pomdp import AlphaVectorPolicy
from twolayer.rl.qlearning import QConfig, QTables
from twolayer.sim import World, load_map
from twolayer.sim.faults import Faults

__all__ = [
    "FILES",
    "LOW_LEVELS",
    "PROFILES",
    "STAGE_EVALUATE",
    "STAGE_REPORT",
    "STAGE_TRAIN",
    "Controller",
    "EvaluateConfig",
    "PipelineConfig",
    "StartOutcome",
    "TrainConfig",
    "check_inputs",
    "collect_stage",
    "controller_config",
    "load_inputs",
    "load_qtables",
    "plan_stage",
    "profile_config",
    "record_stage",
    "run_starts",
    "train_stage",
]

FILES = {
    "runs": "runs.npz",
    "model": "model.POMDP",
    "dwell": "dwell.npz",
    "policy": "policy.alpha",
    "plan": "plan.json",
    "qtables": "qtables.npz",
    "metrics": "metrics.json",
    "trajectories": "trajectories.png",
    "gif": "episode.gif",
    "record": "stages.json",
}
"""The output folder's files by role."""

STAGE_TRAIN, STAGE_EVALUATE, STAGE_REPORT = 1, 2, 3
"""Spawn keys of the stages' streams (0 is the collection's)."""


@dataclass(frozen=True)
class TrainConfig:
    """Training of the RL modules: ``passes`` passes over every start state, learning on.

    Attributes:
        passes: passes over the start states (the paper: 10).
        max_ticks: ticks of one attempt before it gives up.
        max_restarts: restarts of a failed attempt within a pass (0: move on to the next
            start; the next pass tries again).

    Training always starts from fresh tables (``QTables.initial``: no action preferred).
    """

    passes: int = 10
    max_ticks: int = 5000
    max_restarts: int = 0

    def __post_init__(self) -> None:
        if self.passes < 0:
            raise InputError(f"passes must be >= 0, got {self.passes}")
        if self.max_ticks < 1:
            raise InputError(f"max_ticks must be >= 1, got {self.max_ticks}")


@dataclass(frozen=True)
class EvaluateConfig:
    """The evaluation: one trial of each controller (see :mod:`twolayer.experiments.trial`).

    Attributes:
        max_ticks: ticks of one attempt (the paper: 5000).
        max_restarts: restarts after a failed attempt.
        faults: the robot's faults during evaluation.
        report_starts: how many start states the report draws.
        gif_frames: at most this many frames in ``episode.gif``.
    """

    max_ticks: int = 5000
    max_restarts: int = 3
    faults: Faults = field(default_factory=Faults)
    report_starts: int = 3
    gif_frames: int = 100

    def __post_init__(self) -> None:
        if self.max_ticks < 1:
            raise InputError(f"max_ticks must be >= 1, got {self.max_ticks}")
        if self.max_restarts < 0:
            raise InputError(f"max_restarts must be >= 0, got {self.max_restarts}")
        if self.report_starts < 1 or self.gif_frames < 1:
            raise InputError("the report needs at least one start and one GIF frame")


@dataclass(frozen=True)
class PipelineConfig:
    """Every stage's configuration, with the map and the seed.

    Attributes:
        map: a preset name or a map file.
        seed: the root seed of every stage.
        collect, estimate, plan, train, evaluate: the stages' settings (``collect.seed`` is
            replaced by ``seed``).
        controller: the core's configuration (coder, hand-coded behaviours, tracker, Q).
        adapt: whether the top layer re-estimates its model during a sequence of trials
            (:mod:`twolayer.arch.adapt`; off by default, as in the paper's experiments).
    """

    map: str = "default"
    seed: int = 0
    collect: CollectConfig = field(default_factory=CollectConfig)
    estimate: EstimateConfig = field(default_factory=EstimateConfig)
    plan: PlanConfig = field(default_factory=PlanConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    evaluate: EvaluateConfig = field(default_factory=EvaluateConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    adapt: AdaptConfig = field(default_factory=AdaptConfig)

    @classmethod
    def default(cls, map: str = "default", seed: int = 0) -> PipelineConfig:
        """The paper's settings: 10 collection trials, incremental pruning, 10 passes."""
        return cls(map=map, seed=seed, collect=CollectConfig(seed=seed, workers=2))

    @classmethod
    def quick(cls, map: str = "default", seed: int = 0) -> PipelineConfig:
        """A smoke run of every stage in well under a minute."""
        return cls(
            map=map,
            seed=seed,
            collect=CollectConfig.quick(seed),
            plan=PlanConfig.quick(),
            train=TrainConfig(passes=1, max_ticks=1500),
            evaluate=EvaluateConfig(max_ticks=1500, max_restarts=0, report_starts=2, gif_frames=25),
        )

    @classmethod
    def paper(cls, map: str = "default", seed: int = 0, *, quick: bool = False) -> PipelineConfig:
        """The system as Pyeatt & Howe publish it: the belief over the learned event model
        (the event tracker, no map), the planning rewards without shaping, incremental
        pruning with a high LP threshold (ε = 1), and one-step Q-learning from fresh tables
        with the planner's ±1 rewards only, given at the change (no traces, no step cost, no
        confirmation, the standard Bellman operator) over the paper's five wheel commands, with
        ε = 0.05, and three levels per sensor (edges 150 and 600: the paper gives its modules
        "all data for the sensors" and no discretisation; the profile keeps the finer one it
        was measured with). ``quick`` gives it the budgets of :meth:`quick`."""
        base = cls.quick(map, seed) if quick else cls.default(map, seed)
        ctl = base.controller
        q = QConfig(
            actions=((8, 8), (5, 8), (8, 5), (-4, 4), (4, -4)),
            epsilon=0.05,
            trace_decay=0.0,
            step_cost=0.0,
            consistent=False,
            bins=(150.0, 600.0),
        )
        plan = base.plan if quick else PlanConfig(solver="incprune", epsilon=1.0)
        return dataclasses.replace(
            base,
            estimate=dataclasses.replace(base.estimate, shaping=False),
            plan=plan,
            controller=dataclasses.replace(
                ctl,
                tracker=dataclasses.replace(ctl.tracker, kind=TrackerKind.EVENT, confirm_ticks=0),
                q=q,
            ),
        )


ADAPT_EVERY = 5
"""K of the ``adaptive`` profile: the model is re-estimated before trials 5, 10 and 15 of a
20-trial sequence (docs/learning.md)."""
ADAPT_QUICK_EVERY = 2
"""The same with ``quick`` (4-trial sequences)."""

PROFILES = ("default", "paper", "adaptive")
"""The names :func:`profile_config` knows."""


def profile_config(
    name: str, map: str = "default", seed: int = 0, *, quick: bool = False
) -> PipelineConfig:
    """The pipeline configuration of a profile: ``"default"`` (the best measured system,
    :meth:`PipelineConfig.default`), ``"paper"`` (:meth:`PipelineConfig.paper`) or
    ``"adaptive"`` (the default system whose top layer re-estimates its model and re-plans
    every :data:`ADAPT_EVERY` trials of a sequence, :mod:`twolayer.arch.adapt`)."""
    if name == "default":
        return PipelineConfig.quick(map, seed) if quick else PipelineConfig.default(map, seed)
    if name == "adaptive":
        base = profile_config("default", map, seed, quick=quick)
        every = ADAPT_QUICK_EVERY if quick else ADAPT_EVERY
        return dataclasses.replace(base, adapt=AdaptConfig(every=every))
    if name == "paper":
        return PipelineConfig.paper(map, seed, quick=quick)
    raise InputError(f"unknown profile {name!r}; choose one of {', '.join(PROFILES)}")


LOW_LEVELS = ("hand", "rl")


@dataclass(frozen=True, eq=False)
class Controller:
    """The two layers that run from a start: the tracker's model, the planner's policy and
    the low level (``"hand"``, or ``"rl"`` with its Q-tables, updated in place)."""

    event_model: EventModel
    policy: AlphaVectorPolicy
    low_level: str
    q_tables: QTables | None = None
    config: ControllerConfig | None = None
    event_counts: EventCounts | None = None
    """When given, every episode adds the tracker's events to it (the top layer's
    re-estimation, :mod:`twolayer.arch.adapt`)."""

    def __post_init__(self) -> None:
        if self.low_level not in LOW_LEVELS:
            raise InputError(f"low level must be 'hand' or 'rl', got {self.low_level!r}")
        if self.low_level == "rl" and self.q_tables is None:
            raise InputError("the RL low level needs Q-tables")
        if self.policy.n_states != self.event_model.n_states:
            raise InputError(
                f"the policy has {self.policy.n_states} states, the model "
                f"{self.event_model.n_states}"
            )

    def episode(
        self,
        world: World,
        faults: Faults | None,
        pose: tuple[float, float, float],
        rng: np.random.Generator,
        *,
        max_ticks: int,
        learn: bool,
        record: bool = False,
    ) -> EpisodeResult:
        """One attempt from ``pose`` (see :func:`twolayer.arch.loop.run_episode`)."""
        return run_episode(
            world,
            faults,
            self.event_model,
            np.asarray(self.policy.vectors),
            np.asarray(self.policy.actions),
            self.low_level,
            self.q_tables,
            self.config,
            start_pose=pose,
            rng=rng,
            max_ticks=max_ticks,
            learn=learn,
            record=record,
            event_counts=self.event_counts,
        )


@dataclass(frozen=True)
class StartOutcome:
    """What happened from one start state.

    Attributes:
        start: the start state.
        pose: the start pose (x [mm], y [mm], theta [rad]).
        attempts: attempts run (1 + restarts).
        failed_attempts: attempts that ran out of ticks.
        reached: whether the last attempt reached the goal.
        ticks: ticks of all attempts together.
        hits: ticks on which the most-likely state was the true state.
        rewards: ticks on which the tracker gave a reward.
        rewards_right: those whose reward was right (:class:`EpisodeResult`).
        particle_updates: the particles the tracker stepped over all attempts (its work:
            :attr:`EpisodeResult.particle_updates`).
    """

    start: int
    pose: tuple[float, float, float]
    attempts: int
    failed_attempts: int
    reached: bool
    ticks: int
    hits: int
    rewards: int = 0
    rewards_right: int = 0
    particle_updates: int = 0


def run_starts(
    world: World,
    controller: Controller,
    *,
    seed: int | np.random.SeedSequence,
    starts: tuple[int, ...] | None = None,
    max_ticks: int = 5000,
    max_restarts: int = 3,
    learn: bool = True,
    faults: Faults | None = None,
    progress: bool = False,
    desc: str = "starts",
) -> list[StartOutcome]:
    """The controller from each start state in turn (all states by default).

    The start pose of state ``s`` is ``world.sample_pose(s, rng_s)`` with ``rng_s`` the
    generator of ``SeedSequence(seed).spawn(S)[s]``, which then drives that start's
    attempts. An attempt is one :meth:`Controller.episode` with a fresh belief; a failed one
    (``max_ticks`` without reaching the goal) is restarted from the same pose up to
    ``max_restarts`` times. A start in the goal itself is reached in 0 ticks. With the RL
    low level and ``learn``, the Q-tables learn across the starts, in order.
    """
    from twolayer.arch.progress import progress_bar

    n_s = world.n_states
    chosen = tuple(range(n_s)) if starts is None else tuple(starts)
    bad = [s for s in chosen if not 0 <= s < n_s]
    if bad:
        raise InputError(f"start state {bad[0]} is not in 0..{n_s - 1}")
    if max_ticks < 1 or max_restarts < 0:
        raise InputError(
            f"need max_ticks >= 1 and max_restarts >= 0, got {max_ticks}, {max_restarts}"
        )
    root = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    streams = root.spawn(n_s)
    outcomes = []
    for s in progress_bar(chosen, desc=desc, unit="start", enabled=progress, leave=False):
        rng = np.random.default_rng(streams[s])
        pose = world.sample_pose(s, rng)
        ticks = hits = failed = attempts = rewards = right = updates = 0
        reached = False
        while attempts <= max_restarts:
            attempts += 1
            res = controller.episode(world, faults, pose, rng, max_ticks=max_ticks, learn=learn)
            ticks += int(res.ticks)
            hits += int(res.hits)
            rewards += int(res.rewarded)
            right += int(res.rewarded_right)
            updates += int(res.particle_updates)
            if res.reached_goal:
                reached = True
                break
            failed += 1
        outcomes.append(
            StartOutcome(s, pose, attempts, failed, reached, ticks, hits, rewards, right, updates)
        )
    return outcomes


def controller_config(base: ControllerConfig, coder: dict[str, Any]) -> ControllerConfig:
    """``base`` with the coder the model was estimated with (from ``dwell.npz``)."""
    try:
        c = CoderConfig(
            pairs=tuple(tuple(p) for p in coder["pairs"]),
            combine=coder["combine"],
            threshold=float(coder["threshold"]),
        )
    except (KeyError, TypeError) as exc:
        raise InputError(f"dwell.npz has no usable coder configuration ({exc})") from None
    return dataclasses.replace(base, coder=c)


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _read_records(out: Path) -> dict[str, Any]:
    path = out / FILES["record"]
    if not path.is_file():
        return {}
    try:
        records = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise InputError(
            "not a stage record (delete it to read the folder's files as your own)",
            path=str(path),
        ) from None
    if not isinstance(records, dict):
        raise InputError("not a stage record", path=str(path))
    return records


def record_stage(
    out: Path, stage: str, config: PipelineConfig, inputs: tuple[str, ...], outputs: tuple[str, ...]
) -> None:
    """Enter ``stage`` in ``out/stages.json``: map, seed, configuration and the digests of
    the files (names in ``out``) it read and wrote."""
    out = Path(out)
    records = _read_records(out)
    records[stage] = {
        "map": config.map,
        "seed": config.seed,
        "inputs": {n: _digest(out / n) for n in inputs if (out / n).is_file()},
        "outputs": {n: _digest(out / n) for n in outputs},
        "config": dataclasses.asdict(config),
    }
    with atomic_output(out / FILES["record"]) as tmp:
        tmp.write_text(json.dumps(records, indent=1, default=str) + "\n")


def check_inputs(out: Path, config: PipelineConfig, names: tuple[str, ...]) -> None:
    """Refuse the files ``names`` of ``out`` that an earlier stage made for another map or
    seed than ``config``'s, or from inputs that have changed since (see the module doc).

    Raises:
        InputError: naming the file, the stage that made it and what differs.
    """
    out = Path(out)
    records = _read_records(out)
    if not records:
        return
    digests = {n: _digest(out / n) for n in names if (out / n).is_file()}
    for name, digest in digests.items():
        for stage, rec in records.items():
            if not isinstance(rec, dict) or rec.get("outputs", {}).get(name) != digest:
                continue
            where = f"{out / name} was made by 'twolayer {stage}'"
            if rec.get("map") != config.map or rec.get("seed") != config.seed:
                raise InputError(
                    f"{where} for map {rec.get('map')!r}, seed {rec.get('seed')}; this stage "
                    f"runs map {config.map!r}, seed {config.seed}: run the earlier stages "
                    "again with these options, or use another output folder"
                )
            for source, used in rec.get("inputs", {}).items():
                if source in digests and digests[source] != used:
                    raise InputError(
                        f"{where} from another {source} than the one now in {out}: "
                        f"run 'twolayer {stage}' again"
                    )


def _world(config: PipelineConfig) -> World:
    return load_map(config.map)


def collect_stage(
    out: Path, config: PipelineConfig, *, progress: bool = False, world: World | None = None
) -> EstimatedModel:
    """Collect the data and estimate the model: ``runs.npz``, ``model.POMDP``, ``dwell.npz``."""
    out = Path(out)
    world = world if world is not None else _world(config)
    cc = dataclasses.replace(config.collect, seed=config.seed)
    ctl = config.controller
    data = collect(world, cc, hand_config=ctl.hand, coder_config=ctl.coder, progress=progress)
    save_runs(data, out / FILES["runs"])
    model = estimate(data, world.goal_state, config.estimate, coder=ctl.coder)
    save_model(model, out)
    record_stage(out, "collect", config, (), (FILES["runs"], FILES["model"], FILES["dwell"]))
    return model


_MODEL_FILES = (FILES["model"], FILES["dwell"])


def plan_stage(out: Path, config: PipelineConfig) -> PlanResult:
    """Solve ``model.POMDP``: ``policy.alpha`` and ``plan.json``."""
    out = Path(out)
    check_inputs(out, config, _MODEL_FILES)
    model = load_model(out)
    result = plan(model.pomdp, config.plan)
    save_plan(result, out)
    record_stage(out, "plan", config, _MODEL_FILES, (FILES["policy"], FILES["plan"]))
    return result


def load_qtables(out: Path, config: PipelineConfig | None = None) -> QTables:
    """``qtables.npz`` of ``out`` (with ``config``: refused when made for another one, see
    :func:`check_inputs`)."""
    out = Path(out)
    if config is not None:
        check_inputs(out, config, (*_MODEL_FILES, FILES["policy"], FILES["qtables"]))
    return QTables.load(out / FILES["qtables"])


def load_inputs(
    out: Path, config: PipelineConfig
) -> tuple[EstimatedModel, AlphaVectorPolicy, ControllerConfig]:
    """The model, the policy and the controller configuration (with the model's coder)
    that the stages after planning read from ``out`` (refused when made for another
    configuration, see :func:`check_inputs`)."""
    out = Path(out)
    check_inputs(out, config, (*_MODEL_FILES, FILES["policy"]))
    model = load_model(out)
    policy = load_policy(out, model.n_states)
    return model, policy, controller_config(config.controller, model.coder)


def train_stage(
    out: Path,
    config: PipelineConfig,
    *,
    progress: bool = False,
    world: World | None = None,
    on_pass: Callable[[int, list[StartOutcome]], None] | None = None,
) -> QTables:
    """Train fresh Q-tables: ``passes`` trials of the RL controller, learning on;
    writes ``qtables.npz``. ``on_pass(p, outcomes)``, when given, receives each pass's
    outcomes (the learning curve)."""
    from twolayer.arch.progress import progress_bar

    out = Path(out)
    world = world if world is not None else _world(config)
    model, policy, ctl = load_inputs(out, config)
    tc = config.train
    tables = QTables.initial(ctl.q)
    controller = Controller(model.event_model(), policy, "rl", tables, ctl)
    for p in progress_bar(range(tc.passes), desc="train", unit="pass", enabled=progress):
        seed = np.random.SeedSequence(config.seed, spawn_key=(STAGE_TRAIN, p))
        outcomes = run_starts(
            world,
            controller,
            seed=seed,
            max_ticks=tc.max_ticks,
            max_restarts=tc.max_restarts,
            learn=True,
            progress=progress,
            desc=f"pass {p + 1}",
        )
        if on_pass is not None:
            on_pass(p, outcomes)
    path = out / FILES["qtables"]
    with atomic_output(path) as tmp:
        tables.save(tmp)
    record_stage(out, "train", config, (*_MODEL_FILES, FILES["policy"]), (FILES["qtables"],))
    return tables
