"""Configuration of the two-layer controller's core, as frozen dataclasses with presets.

Every value is checked once at construction (bad values raise
:class:`twolayer.errors.InputError`); the compiled kernels get each configuration packed into
a small array by its ``pack`` method. :class:`QConfig` is the learner's configuration from
:mod:`twolayer.rl.qlearning`, re-exported here.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from twolayer.errors import InputError
from twolayer.rl.qlearning import QConfig

__all__ = [
    "CoderConfig",
    "Combine",
    "ControllerConfig",
    "HandCodedConfig",
    "LowLevel",
    "ObservationRule",
    "QConfig",
    "Replan",
    "TrackerConfig",
    "TrackerKind",
]

_N_SENSORS = 8
_SPEED_MAX = 10
_IR_MAX = 1023.0


class Combine(enum.StrEnum):
    """How the observation coder combines the two readings of a pseudo-sensor."""

    MAX = "max"
    """The larger reading."""
    MEAN = "mean"
    """The mean of the two."""


class TrackerKind(enum.StrEnum):
    """Which belief tracker the controller runs."""

    PARTICLES = "particles"
    """The map-based particle tracker (:mod:`twolayer.arch.particles`)."""
    EVENT = "event"
    """The event-model tracker (:mod:`twolayer.arch.tracker`)."""
    ORACLE = "oracle"
    """Not a tracker: the belief is the true state on every tick (an upper bound for
    ablations: rewards and plans as a perfect top layer would give them)."""


class Replan(enum.StrEnum):
    """When the planner picks the behaviour."""

    EVENT = "event"
    """At the start and whenever the most-likely state changes (the paper's §2: the planner
    activates a behaviour on entering a state and waits for the state to change)."""
    TICK = "tick"
    """On every tick."""


class LowLevel(enum.StrEnum):
    """What carries out the planner's behaviours."""

    HAND = "hand"
    """The hand-coded behaviours (:mod:`twolayer.arch.behaviours`)."""
    RL = "rl"
    """The Q-learning modules (:mod:`twolayer.rl.qlearning`)."""


def _as_enum(owner: str, name: str, value: str, kind: type[enum.StrEnum]) -> enum.StrEnum:
    """``kind(value)``, or an InputError naming ``owner.name`` and the allowed values."""
    try:
        return kind(value)
    except ValueError:
        allowed = ", ".join(repr(m.value) for m in kind)
        raise InputError(f"{owner}.{name} must be one of {allowed}, got {value!r}") from None


@dataclass(frozen=True)
class CoderConfig:
    """The observation coder: 8 IR readings → 4 pseudo-sensors → 4 bits → o ∈ 0..15."""

    pairs: tuple[tuple[int, int], ...] = ((0, 1), (2, 3), (4, 5), (6, 7))
    """The IR sensors (0..7) of each pseudo-sensor, in bit order: bit 0 = left, 1 = front,
    2 = right, 3 = back (neighbouring sensors look the same way)."""
    combine: Combine = Combine.MAX
    """How a pair's readings are combined (:class:`Combine`)."""
    threshold: float = 250.0
    """A bit is 1 when the combined value is at least this [raw IR units, 0..1023]; a wall
    about 40 mm ahead of a sensor reaches it."""

    def __post_init__(self) -> None:
        try:
            pairs = tuple((int(a), int(b)) for a, b in self.pairs)
        except (TypeError, ValueError):
            raise InputError(
                f"CoderConfig.pairs must be 4 pairs of sensors, got {self.pairs!r}"
            ) from None
        if len(pairs) != 4:
            raise InputError(f"CoderConfig.pairs must hold 4 pairs, got {len(pairs)}")
        for a, b in pairs:
            if not (0 <= a < _N_SENSORS and 0 <= b < _N_SENSORS):
                raise InputError(f"CoderConfig.pairs: sensor indices must be in 0..7, got {a, b}")
        object.__setattr__(self, "pairs", pairs)
        combine = _as_enum("CoderConfig", "combine", self.combine, Combine)
        object.__setattr__(self, "combine", combine)
        if not (math.isfinite(self.threshold) and 0.0 < self.threshold <= _IR_MAX):
            raise InputError(f"CoderConfig.threshold must be in (0, 1023], got {self.threshold}")

    def pair_array(self) -> np.ndarray:
        """The pairs as int64 (4, 2)."""
        return np.array(self.pairs, dtype=np.int64)

    @property
    def combine_code(self) -> int:
        """0 for max, 1 for mean (the compiled coder's argument)."""
        return 0 if self.combine == Combine.MAX else 1


@dataclass(frozen=True)
class HandCodedConfig:
    """The hand-coded behaviours (the paper's §5 baseline).

    Forward drives both wheels at ``speed``; when a reading of a ``bump_sensors`` sensor is at
    least ``bump_threshold`` it spins away from the side with the larger reading (left side =
    sensors 0..2, right side = 3..5) at ``bump_turn_speed``, or stops when that is 0 (then a
    forward run against a wall ends the run by timeout, not by a heading change). Otherwise
    it steers: the left wheel gets ``+⌊(centring · (s0 − s5) + align · (s1 − s4)) / 1023 ·
    speed + ½⌋`` and the right wheel the opposite (s0, s5 the side readings, s1, s4 the
    diagonal ones): away from the nearer side wall, and away from a wall the robot is turned
    towards. ``hold`` > 0 adds ``hold · turned / 10`` to that steer, where ``turned`` is the
    behaviour's odometry, the nominal rotation Σ(right − left) of its commands since its
    activation [0.01 rad]: the robot keeps the heading it had when forward began (a time
    constant of about 5 ticks at ``hold`` = 1). ``square`` > 0 (with ``bump_turn_speed`` 0)
    squares the robot up to a wall ahead: while a bump sensor fires it spins slowly towards
    the side whose diagonal sensor (1 left, 4 right) reads less, until the two differ by at
    most ``square`` [raw units], then stands still and resets ``turned`` to 0.

    Turn left / right spin on the spot (left wheel −t, right +t for a left turn). With
    ``quarter_turns`` (off by default: measured worse, see docs/architecture-2layer.md) a
    turn is a fixed schedule from its activation:
    :attr:`turn_schedule` ticks at ``turn_speed`` then one tick at a smaller speed, so that
    the nominal rotation (t / 50 rad per tick at ±t, docs/simulator.md) is as close to π/2 as
    integer speeds allow; the whole turn takes :attr:`turn_ticks` ticks. Without it a turn
    spins at ``turn_speed`` for as long as it is active.

    """

    speed: int = 8
    """Forward wheel command [speed units, 1..10] (5 mm per tick at 10)."""
    turn_speed: int = 4
    """Spin command of the turns [speed units, 1..10] (t / 50 rad per tick at ±t)."""
    bump_threshold: float = 500.0
    """IR reading that triggers the bump reaction [raw IR units]."""
    bump_turn_speed: int = 4
    """Spin command of the bump reaction [speed units, 0..10; 0 = stop]."""
    bump_sensors: tuple[int, ...] = (1, 2, 3, 4)
    """The sensors (0..7) whose readings trigger it: the diagonal and front ones."""
    centring: float = 0.5
    """Gain of the side-wall centring, in [0, 1] (0 = off)."""
    align: float = 0.0
    """Gain of the steer away from the diagonal sensors' walls, in [0, 1] (0 = off)."""
    quarter_turns: bool = False
    """Whether a turn is a fixed quarter turn (above)."""
    turn_overshoot: int = 10
    """Ticks a (not quarter) turn goes on spinning after its state change [ticks] (0 =
    none): the planner keeps the turn for these ticks and the tracker expects no further
    event during them, so that the turn ends away from the ±45° boundary (π/4 past it at
    50·(π/4) / ``turn_speed`` ticks)."""
    forward_overshoot: int = 17
    """Ticks forward goes on after its state change [ticks] (0 = none), in the same way:
    the robot drives on into the new cell (about half a cell at 70 / (speed / 2) ticks with
    140 mm cells) before the planner chooses again, instead of turning on the cell's edge."""
    hold: float = 0.0
    """Gain of the heading hold by odometry, ≥ 0 (0 = off)."""
    square: float = 0.0
    """Tolerance of squaring up to a wall ahead [raw IR units] (0 = off)."""

    def __post_init__(self) -> None:
        for name in ("speed", "turn_speed", "bump_turn_speed"):
            v = getattr(self, name)
            low = 0 if name == "bump_turn_speed" else 1
            if int(v) != v or not low <= v <= _SPEED_MAX:
                raise InputError(f"HandCodedConfig.{name} must be an integer in {low}..10, got {v}")
        if not (math.isfinite(self.bump_threshold) and self.bump_threshold > 0):
            raise InputError(
                f"HandCodedConfig.bump_threshold must be > 0, got {self.bump_threshold}"
            )
        sensors = tuple(int(k) for k in self.bump_sensors)
        if not sensors or any(not 0 <= k < _N_SENSORS for k in sensors):
            raise InputError(
                f"HandCodedConfig.bump_sensors must be sensor indices 0..7, got {sensors}"
            )
        object.__setattr__(self, "bump_sensors", sensors)
        for name in ("turn_overshoot", "forward_overshoot"):
            v = getattr(self, name)
            if int(v) != v or v < 0:
                raise InputError(f"HandCodedConfig.{name} must be an integer >= 0, got {v}")
        if not (math.isfinite(self.hold) and self.hold >= 0.0):
            raise InputError(f"HandCodedConfig.hold must be >= 0, got {self.hold}")
        if not (math.isfinite(self.square) and self.square >= 0.0):
            raise InputError(f"HandCodedConfig.square must be >= 0, got {self.square}")
        for name in ("centring", "align"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise InputError(
                    f"HandCodedConfig.{name} must be in [0, 1], got {getattr(self, name)}"
                )

    @property
    def turn_schedule(self) -> tuple[int, int]:
        """(ticks at ``turn_speed``, speed of the last tick) of a quarter turn: the full
        ticks ``n = ⌊(π/2) / (t/50)⌋`` and the last speed ``round(50 · (π/2 − n·t/50))``."""
        per_tick = self.turn_speed / 50.0
        full = math.floor(math.pi / 2 / per_tick)
        last = round(50.0 * (math.pi / 2 - full * per_tick))
        return full, min(last, self.turn_speed)

    @property
    def turn_ticks(self) -> int:
        """Ticks of one quarter turn (0 when ``quarter_turns`` is off)."""
        if not self.quarter_turns:
            return 0
        full, last = self.turn_schedule
        return full + (1 if last > 0 else 0)

    def pack(self) -> np.ndarray:
        """float64 (10 + 8,): speed, turn_speed, bump_threshold, bump_turn_speed, centring,
        the quarter turn's full ticks (0 = no quarter turns) and last speed, align, hold,
        square (0 unless ``bump_turn_speed`` is 0), then a 0/1
        mask of the bump sensors (the compiled behaviours' argument)."""
        mask = np.zeros(_N_SENSORS)
        mask[list(self.bump_sensors)] = 1.0
        full, last = self.turn_schedule if self.quarter_turns else (0, 0)
        head = [
            self.speed,
            self.turn_speed,
            self.bump_threshold,
            self.bump_turn_speed,
            self.centring,
            full,
            last,
            self.align,
            self.hold,
            self.square if self.bump_turn_speed == 0 else 0.0,
        ]
        return np.concatenate([np.array(head, dtype=float), mask])


class ObservationRule(enum.StrEnum):
    """When the tracker multiplies in the observation likelihood (see docs)."""

    EVERY = "every"
    """Every tick (over-counts repeated identical observations)."""
    CHANGE = "change"
    """When the observation differs from the last one multiplied in, and on the first tick."""
    EVENT = "event"
    """On a change as above, and when the expected number of events since the last
    multiplication (Σ_t Σ_s h[a, s]·b_t(s)) reaches ``event_mass``."""


@dataclass(frozen=True)
class TrackerConfig:
    """The belief tracker: which one, and the settings of each."""

    kind: TrackerKind = TrackerKind.PARTICLES
    """Which tracker (:class:`TrackerKind`); the fields from ``rule`` to ``obs_weight`` are
    the event tracker's settings, those from ``particles`` on the particle tracker's."""
    rule: ObservationRule = ObservationRule.CHANGE
    """When the event tracker multiplies in the observation likelihood."""
    event_mass: float = 1.0
    """The expected event count that triggers a multiplication under the ``event`` rule
    [events] (> 0)."""
    prune: float = 0.0
    """Belief entries below this are not propagated by the prediction step (their mass stays
    where it is; 0 = exact) [probability]."""
    dwell_scale: float = 1.0
    """Factor on the model's dwell times (> 0). The data collection starts each run at a
    uniformly random pose inside the state, which suggests 2 (a whole visit from the
    state's edge lasts about twice a run's remaining time), but in closed-loop episodes the
    true state changes more often than the model's dwell (see docs), so the default keeps
    the model's times."""
    obs_mix: float = 0.0
    """The likelihood used is ``(1 − obs_mix)·P(o | s) + obs_mix / 16``, in [0, 1) (0 = the
    model's; larger values trust single observations less)."""
    obs_weight: float = 1.0
    """Exponent κ in (0, 1] on that likelihood (a tempered update: with the ``every`` rule
    and κ ≈ 1/dwell a visit counts as about one observation)."""
    particles: int = 1024
    """The particle tracker's largest particle count, the count at the start [particles]."""
    particles_min: int = 128
    """Its smallest count after a resampling [particles]."""
    particles_per_bin: int = 8
    """Particles kept per occupied pose bin (20 mm × 20 mm × 30°) [particles]."""
    inject: int = 2
    """Particles drawn afresh at random free poses at every resampling [particles] (≥ 0)."""
    bit_floor: float = 0.42
    """The per-bit observation probabilities are clipped to ``[bit_floor, 1 − bit_floor]``,
    in (0, 0.5) [probability]: how little one bit can say against a particle (why 0.42:
    docs/architecture-2layer.md, "Assumptions (particle tracker)")."""
    turn_noise: float = 0.1
    """Relative noise (half-width) of the particles' half-turns, in [0, 1)."""
    move_noise: float = 0.2
    """Relative noise (half-width) of the particles' moves, in [0, 1)."""
    heading_jitter: float = 0.005
    """Additive heading noise (half-width) per half-turn [rad]."""
    update_ticks: int = 4
    """The particle tracker updates when the observation or the wheel command changes and at
    least every this many ticks [ticks] (≥ 1; 1 = every tick)."""
    confirm_ticks: int = 8
    """The planner's reward for a change of the most-likely state is given once the new state
    has held this many further ticks (a change back first cancels it, a change on to a third
    state restarts the count) [ticks] (≥ 0; 0 = at the change, as the paper does). The
    planner itself acts on the change at once. 8 measured best of 0, 4, 6, 8, 12
    (docs/notes/2026-12-18-reward-confirmation.md)."""

    def __post_init__(self) -> None:
        kind = _as_enum("TrackerConfig", "kind", self.kind, TrackerKind)
        object.__setattr__(self, "kind", kind)
        if not 1 <= int(self.particles_min) <= int(self.particles):
            raise InputError(
                "TrackerConfig needs 1 <= particles_min <= particles, got "
                f"{self.particles_min} and {self.particles}"
            )
        if int(self.particles) > 1 << 18:
            raise InputError(f"TrackerConfig.particles must be <= {1 << 18}, got {self.particles}")
        if int(self.update_ticks) < 1:
            raise InputError(f"TrackerConfig.update_ticks must be >= 1, got {self.update_ticks}")
        if int(self.confirm_ticks) != self.confirm_ticks or self.confirm_ticks < 0:
            raise InputError(
                f"TrackerConfig.confirm_ticks must be an integer >= 0, got {self.confirm_ticks}"
            )
        if int(self.particles_per_bin) < 1 or int(self.inject) < 0:
            raise InputError("TrackerConfig needs particles_per_bin >= 1 and inject >= 0")
        if not 0.0 < self.bit_floor < 0.5:
            raise InputError(f"TrackerConfig.bit_floor must be in (0, 0.5), got {self.bit_floor}")
        for name in ("turn_noise", "move_noise", "heading_jitter"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v < 1.0):
                raise InputError(f"TrackerConfig.{name} must be in [0, 1), got {v}")
        rule = _as_enum("TrackerConfig", "rule", self.rule, ObservationRule)
        object.__setattr__(self, "rule", rule)
        if not (math.isfinite(self.event_mass) and self.event_mass > 0):
            raise InputError(f"TrackerConfig.event_mass must be > 0, got {self.event_mass}")
        if not 0.0 <= self.prune < 1.0:
            raise InputError(f"TrackerConfig.prune must be in [0, 1), got {self.prune}")
        if not (math.isfinite(self.dwell_scale) and self.dwell_scale > 0):
            raise InputError(f"TrackerConfig.dwell_scale must be > 0, got {self.dwell_scale}")
        if not 0.0 <= self.obs_mix < 1.0:
            raise InputError(f"TrackerConfig.obs_mix must be in [0, 1), got {self.obs_mix}")
        if not 0.0 < self.obs_weight <= 1.0:
            raise InputError(f"TrackerConfig.obs_weight must be in (0, 1], got {self.obs_weight}")

    @property
    def rule_code(self) -> int:
        """0 = every, 1 = change, 2 = event (the compiled tracker's argument)."""
        return list(ObservationRule).index(self.rule)


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the controller loop is configured with, in one value."""

    coder: CoderConfig = field(default_factory=CoderConfig)
    """The observation coder."""
    hand: HandCodedConfig = field(default_factory=HandCodedConfig)
    """The hand-coded behaviours (and the run-on ticks after a state change)."""
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    """The belief tracker."""
    q: QConfig = field(default_factory=QConfig)
    """The RL modules' learner (the tables' own configuration is what the loop uses)."""
    noise: bool = True
    """Whether the simulator's motor and IR noise is on."""
    max_ticks: int = 5000
    """Ticks of one episode attempt before it counts as a failure [ticks] (the paper's 5000)."""
    replan: Replan = Replan.EVENT
    """When the planner picks the behaviour (:class:`Replan`)."""
    start_confidence: float = 0.9
    """The tracker's start belief when none is given: this mass on the true state of the
    start pose, the rest spread evenly (the experimenter places the robot in a known state,
    as the data collection does); 0 = uniform, in [0, 1) [probability]."""
    rl_run_on: bool = True
    """Whether the planner also keeps an RL module active for the hand-coded configuration's
    ``turn_overshoot`` / ``forward_overshoot`` ticks after the most-likely state changed
    before it chooses again (the hand-coded behaviours always run on). Off, RL's training
    and its Fig. 4 trials take 10–50 % more steps (docs/notes/2026-12-25-hedging-turns.md)."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.start_confidence < 1.0:
            raise InputError(
                f"ControllerConfig.start_confidence must be in [0, 1), got {self.start_confidence}"
            )
        replan = _as_enum("ControllerConfig", "replan", self.replan, Replan)
        object.__setattr__(self, "replan", replan)
        if int(self.max_ticks) != self.max_ticks or self.max_ticks < 1:
            raise InputError(f"ControllerConfig.max_ticks must be >= 1, got {self.max_ticks}")
