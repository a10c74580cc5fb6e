"""The hand-coded behaviours of the paper's §5: forward (with a bump reaction), turn left,
turn right.

Each maps the 8 IR readings of a tick to a (left, right) wheel command [speed units]; the
rules are in :class:`twolayer.arch.config.HandCodedConfig`. By default a turn spins for as
long as it is active: the POMDP layer keeps it active until the abstract state's heading
changes (the orientation crosses a ±45° boundary), so one turn event is a quarter turn that
ends near the boundary. With ``quarter_turns`` a turn is instead a fixed schedule of spin
commands (``turn_ticks`` ticks counted from its activation) that rotates the robot by π/2
nominally, so that a robot aligned with a compass direction ends aligned with the next
one; the controller loop does not switch behaviour in the middle of it.
:func:`hand_command_nb` is the compiled version that the controller loop calls, with the
configuration packed by :meth:`HandCodedConfig.pack`.
"""

from __future__ import annotations

import enum
import math

import numpy as np
from numba import njit

from twolayer.arch.config import HandCodedConfig
from twolayer.errors import InputError

__all__ = [
    "Behaviour",
    "HandCodedConfig",
    "hand_command",
    "hand_command_nb",
    "next_turned_nb",
]


class Behaviour(enum.IntEnum):
    """The POMDP's actions, one low-level behaviour each."""

    FORWARD = 0
    LEFT = 1
    RIGHT = 2


_H_SPEED, _H_TURN, _H_BUMP, _H_BUMP_TURN, _H_CENTRING = 0, 1, 2, 3, 4
_H_FULL, _H_LAST, _H_ALIGN, _H_HOLD, _H_SQUARE = 5, 6, 7, 8, 9
_H_MASK = 10
_SQUARE_SPEED = 2
"""Spin command while squaring up to a wall ahead [speed units]."""


@njit(cache=True)
def _turn_speed_nb(params: np.ndarray, age: int) -> int:
    """The spin command of tick ``age`` (0-based) of a turn."""
    if params[_H_FULL] > 0.0 and age >= int(params[_H_FULL]):
        return int(params[_H_LAST])
    return int(params[_H_TURN])


@njit(cache=True)
def next_turned_nb(
    behaviour: int, readings: np.ndarray, params: np.ndarray, turned: int, left: int, right: int
) -> int:
    """The forward behaviour's odometry after a tick with command (left, right): ``turned``
    + right − left (its nominal rotation since activation, in 0.01 rad), or 0 when the robot
    stands squared up to a wall ahead (the wall is the new reference)."""
    if behaviour != 0:
        return 0
    if params[_H_SQUARE] != 0.0 and left == 0 and right == 0 and _bumped_nb(readings, params):
        return 0
    return turned + right - left


@njit(cache=True)
def _bumped_nb(readings: np.ndarray, params: np.ndarray) -> bool:
    hit = False  # a plain loop: numba compiles no generator expression
    for k in range(8):
        hit = hit or (params[_H_MASK + k] != 0.0 and readings[k] >= params[_H_BUMP])
    return hit


@njit(cache=True)
def hand_command_nb(
    behaviour: int, readings: np.ndarray, params: np.ndarray, age: int, turned: int
) -> tuple[int, int]:
    """Compiled :func:`hand_command`; ``params`` is :meth:`HandCodedConfig.pack`, ``age`` the
    ticks the behaviour has run since its activation, ``turned`` the forward behaviour's
    odometry (:func:`next_turned_nb`)."""
    if behaviour == 1:
        t = _turn_speed_nb(params, age)
        return -t, t
    if behaviour == 2:
        t = _turn_speed_nb(params, age)
        return t, -t
    if _bumped_nb(readings, params):
        t = int(params[_H_BUMP_TURN])
        if t == 0:
            if params[_H_SQUARE] != 0.0:
                d = readings[1] - readings[4]
                if d > params[_H_SQUARE]:
                    return -_SQUARE_SPEED, _SQUARE_SPEED
                if d < -params[_H_SQUARE]:
                    return _SQUARE_SPEED, -_SQUARE_SPEED
            return 0, 0
        left_side = readings[0] + readings[1] + readings[2]
        right_side = readings[3] + readings[4] + readings[5]
        if left_side > right_side:
            return t, -t  # obstacle on the left: spin right
        return -t, t
    v = int(params[_H_SPEED])
    side = params[_H_CENTRING] * (readings[0] - readings[5])
    side += params[_H_ALIGN] * (readings[1] - readings[4])
    hold = params[_H_HOLD] * turned / 10.0
    if side != 0.0 or hold != 0.0:
        steer = math.floor(side / 1023.0 * v + hold + 0.5)
        return min(max(v + steer, -10), 10), min(max(v - steer, -10), 10)
    return v, v


def hand_command(
    behaviour: Behaviour | int,
    readings: np.ndarray,
    config: HandCodedConfig | None = None,
    age: int = 0,
    turned: int = 0,
) -> tuple[int, int]:
    """The (left, right) wheel command of a hand-coded behaviour for readings (8,), on tick
    ``age`` (0-based) since the behaviour's activation, with the forward behaviour's odometry
    ``turned`` (Σ right − left since activation, 0.01 rad).

    Plain Python (the reference of :func:`hand_command_nb`).
    """
    config = HandCodedConfig() if config is None else config
    try:
        b = Behaviour(int(behaviour))
    except ValueError:
        raise InputError(f"unknown behaviour {behaviour!r} (expected 0, 1 or 2)") from None
    r = np.asarray(readings, dtype=float)
    if r.shape != (8,):
        raise InputError(f"readings must have shape (8,), got {r.shape}")
    if b is not Behaviour.FORWARD:
        full, last = config.turn_schedule
        t = last if config.quarter_turns and age >= full else config.turn_speed
        return (-t, t) if b is Behaviour.LEFT else (t, -t)
    if any(r[k] >= config.bump_threshold for k in config.bump_sensors):
        t = config.bump_turn_speed
        if t == 0:
            d = r[1] - r[4]
            if config.square > 0.0 and d > config.square:
                return -_SQUARE_SPEED, _SQUARE_SPEED
            if config.square > 0.0 and d < -config.square:
                return _SQUARE_SPEED, -_SQUARE_SPEED
            return 0, 0
        return (t, -t) if r[0] + r[1] + r[2] > r[3] + r[4] + r[5] else (-t, t)
    v = config.speed
    side = config.centring * (r[0] - r[5]) + config.align * (r[1] - r[4])
    hold = config.hold * turned / 10.0
    if side != 0.0 or hold != 0.0:
        steer = math.floor(side / 1023.0 * v + hold + 0.5)
        return min(max(v + steer, -10), 10), min(max(v - steer, -10), 10)
    return v, v
