"""Simulated hardware faults: data plus two pure transforms at named hook points.

A :class:`Faults` value is ground truth about the simulated robot; what a controller
believes about it is separate. It acts at two hook points of every tick:

* **before moving**, :func:`apply_actuator_faults` — the intermittent actuator failure of
  Pyeatt & Howe (§5.2): with probability p per tick and wheel, the wheel's command moves δ
  toward zero (a negative command gets +δ, a positive one −δ; it stops at zero and never
  changes sign — *assumption*, the paper does not say what happens when |command| < δ; a
  zero command stays zero). By default it hits the right wheel with p = 0.5.
* **after sensing**, :func:`apply_sensor_faults` — in this order: extra Gaussian noise of a
  per-sensor standard deviation (clipped to 0..1023), the impairment f in mode ``"scale"``
  (every reading × (1 − f), so at f = 0.13 no reading exceeds 0.87 · 1023 ≈ 890), then dead
  sensors (read 0) and stuck sensors (read a fixed value), which override everything else.
  The impairment
  in mode ``"range"`` is not a transform of the readings: it shrinks every probe's offset
  from its sensor by (1 − f) (:func:`range_scale`), as in the paper's "if the range of the
  sensors was 90 % of normal, the sensors were said to be impaired by 10 %".

The transforms are pure: they take the random draws as arguments (uniforms for the actuator
failure, standard normals for the sensor noise), so a run is reproducible from its seed and
the numba kernels can apply the same arithmetic to the same draws. The kernels take the
faults as plain arrays: :func:`sensor_table` and :func:`actuator_table`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from twolayer.errors import InputError
from twolayer.sim.robot import IR_MAX, N_SENSORS, SPEED_MAX

__all__ = [
    "Faults",
    "ImpairmentMode",
    "actuator_table",
    "apply_actuator_faults",
    "apply_actuator_table",
    "apply_sensor_faults",
    "apply_sensor_table",
    "range_scale",
    "sensor_table",
]

MAX_IMPAIRMENT = 0.5
"""Largest sensor impairment f [-] (the paper sweeps 0..50 %)."""


class ImpairmentMode(enum.StrEnum):
    """How the sensor impairment f acts."""

    SCALE = "scale"
    """Every reading × (1 − f)."""
    RANGE = "range"
    """Every probe's offset from its sensor × (1 − f)."""


@dataclass(frozen=True)
class Faults:
    """The faults of one simulated robot (the default: none)."""

    impairment: float = 0.0
    """Sensor impairment f in [0, 0.5] [-], applied to all 8 sensors."""
    impairment_mode: ImpairmentMode = ImpairmentMode.SCALE
    """How f acts (see :class:`ImpairmentMode`)."""
    dead: tuple[int, ...] = ()
    """Indices (0..7) of sensors that always read 0."""
    stuck: tuple[tuple[int, float], ...] = ()
    """(sensor, value) pairs: the sensor always reads ``value`` (0..1023)."""
    noise_std: tuple[tuple[int, float], ...] = ()
    """(sensor, std) pairs: extra zero-mean Gaussian noise of ``std`` raw units."""
    actuator_delta: tuple[int, int] = (0, 0)
    """δ of the intermittent failure per wheel, (left, right), integers in 0..10 [speed units];
    0 means that wheel never fails."""
    actuator_probability: float = 0.5
    """Probability per tick that a wheel with δ > 0 fails, in [0, 1]."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.impairment <= MAX_IMPAIRMENT:
            raise InputError(
                f"sensor impairment must be in [0, {MAX_IMPAIRMENT}], got {self.impairment}"
            )
        try:
            object.__setattr__(self, "impairment_mode", ImpairmentMode(self.impairment_mode))
        except ValueError:
            raise InputError(
                f"unknown impairment mode {self.impairment_mode!r} "
                f"(expected one of {', '.join(m.value for m in ImpairmentMode)})"
            ) from None
        for k in self.dead:
            _check_sensor(k, "dead")
        for k, value in self.stuck:
            _check_sensor(k, "stuck")
            if not 0.0 <= value <= IR_MAX:
                raise InputError(f"stuck sensor {k}: value must be in [0, 1023], got {value}")
        for k, std in self.noise_std:
            _check_sensor(k, "noise_std")
            if not std >= 0.0:
                raise InputError(f"sensor {k}: noise std must be >= 0, got {std}")
        if len(self.actuator_delta) != 2:
            raise InputError(
                f"actuator_delta must be a (left, right) pair, got {self.actuator_delta!r}"
            )
        for wheel, delta in zip(("left", "right"), self.actuator_delta, strict=True):
            if int(delta) != delta or not 0 <= delta <= SPEED_MAX:
                raise InputError(
                    f"{wheel} actuator delta must be an integer in 0..{SPEED_MAX}, got {delta}"
                )
        if not 0.0 <= self.actuator_probability <= 1.0:
            raise InputError(
                f"actuator failure probability must be in [0, 1], got {self.actuator_probability}"
            )

    @classmethod
    def impaired(cls, f: float, mode: ImpairmentMode | str = ImpairmentMode.SCALE) -> Faults:
        """All sensors impaired by f (the paper's Fig. 3)."""
        return cls(impairment=f, impairment_mode=ImpairmentMode(mode))

    @classmethod
    def right_motor(cls, delta: int, probability: float = 0.5) -> Faults:
        """The paper's intermittent right-motor failure (Fig. 4: δ = 1 mild, 2 severe)."""
        return cls(actuator_delta=(0, delta), actuator_probability=probability)


def _check_sensor(k: int, what: str) -> None:
    if int(k) != k or not 0 <= k < N_SENSORS:
        raise InputError(f"{what}: sensor index must be in 0..{N_SENSORS - 1}, got {k}")


def range_scale(faults: Faults) -> np.ndarray:
    """Per-sensor factor on the probe offsets, shape (8,): 1 − f in mode ``"range"``, else 1."""
    f = faults.impairment if faults.impairment_mode is ImpairmentMode.RANGE else 0.0
    return np.full(N_SENSORS, 1.0 - f)


def sensor_table(faults: Faults) -> np.ndarray:
    """The sensor faults as an array of shape (3, 8) [row, sensor].

    Row 0: factor on the reading (1 − f in mode ``"scale"``, else 1); row 1: std of the extra
    Gaussian noise [raw units]; row 2: the override value (0 for dead, the stuck value), or −1
    for a working sensor.
    """
    table = np.zeros((3, N_SENSORS))
    table[0] = 1.0 - (faults.impairment if faults.impairment_mode is ImpairmentMode.SCALE else 0)
    table[2] = -1.0
    for k, std in faults.noise_std:
        table[1, k] = std
    for k, value in faults.stuck:
        table[2, k] = value
    for k in faults.dead:
        table[2, k] = 0.0
    return table


def actuator_table(faults: Faults) -> np.ndarray:
    """The actuator faults as an array of shape (2, 2) [row, wheel (left, right)].

    Row 0: δ [speed units]; row 1: the probability of failing on a tick.
    """
    table = np.zeros((2, 2))
    table[0] = faults.actuator_delta
    table[1] = np.where(table[0] > 0, faults.actuator_probability, 0.0)
    return table


def apply_sensor_table(readings: np.ndarray, table: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Array form of :func:`apply_sensor_faults`.

    Args:
        readings: raw readings, shape (..., 8).
        table: :func:`sensor_table`, shape (3, 8).
        normals: standard normal draws, same shape as ``readings``.

    Returns:
        A new float64 array, same shape as ``readings``.
    """
    out = np.minimum(np.maximum(readings + table[1] * normals, 0.0), IR_MAX)
    out = out * table[0]
    return np.where(table[2] >= 0.0, table[2], out)


def apply_sensor_faults(readings: np.ndarray, faults: Faults, normals: np.ndarray) -> np.ndarray:
    """The hook after sensing: the faulty readings (see the module docstring for the order).

    Args:
        readings: readings of the working sensors, shape (..., 8), in 0..1023.
        faults: the faults.
        normals: standard normal draws for the extra noise, same shape as ``readings``.
    """
    return apply_sensor_table(np.asarray(readings, float), sensor_table(faults), normals)


def apply_actuator_table(
    left: int, right: int, table: np.ndarray, uniforms: np.ndarray
) -> tuple[int, int]:
    """Array form of :func:`apply_actuator_faults` for one robot."""
    out = []
    for wheel, command in enumerate((left, right)):
        delta = int(table[0, wheel])
        if uniforms[wheel] < table[1, wheel]:
            if command > 0:
                command = max(command - delta, 0)
            elif command < 0:
                command = min(command + delta, 0)
        out.append(command)
    return out[0], out[1]


def apply_actuator_faults(
    left: int, right: int, faults: Faults, uniforms: np.ndarray
) -> tuple[int, int]:
    """The hook before moving: the wheel commands that reach the motors.

    Args:
        left, right: integer wheel commands in −10..10 [speed units].
        faults: the faults.
        uniforms: two U[0, 1) draws, (left, right); a wheel fails when its draw is below the
            failure probability.
    """
    return apply_actuator_table(left, right, actuator_table(faults), uniforms)
