"""The data-collection primitive: one hand-coded behaviour run from a start pose until the
true state changes (or a timeout), compiled (:func:`_behaviour_loop`).

Random streams as in :mod:`twolayer.arch.streams` (the controller's and the particle
tracker's streams are not used), so a run from the same seed sees the same simulator draws
as an episode of :mod:`twolayer.arch.loop` from that seed.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from twolayer.arch.behaviours import Behaviour, hand_command_nb, next_turned_nb
from twolayer.arch.coder import N_PSEUDO, bits_nb
from twolayer.arch.config import CoderConfig, HandCodedConfig
from twolayer.arch.streams import BLOCK, Streams, start_sim
from twolayer.errors import InputError
from twolayer.sim import World, kernels
from twolayer.sim._compiled import entry
from twolayer.sim.faults import Faults
from twolayer.sim.kernels import S_READ, S_STATE

__all__ = ["BehaviourRun", "run_behaviour"]


class BehaviourRun(NamedTuple):
    """One hand-coded behaviour run until the true state changed or the timeout."""

    ticks: int
    start_state: int
    """The true state of the start pose."""
    end_state: int
    """The true state after the last tick (= start_state when timed out)."""
    timed_out: bool
    bits: np.ndarray
    """(T, 4) uint8: the pseudo-sensor bits after each tick (the last row is seen from the
    end state when the state changed)."""
    states: np.ndarray
    """(T,) int64: the true state after each tick."""


@njit(cache=True)
def _behaviour_loop(
    field: np.ndarray,
    model: np.ndarray,
    sim: np.ndarray,
    rand: np.ndarray,
    t0: int,
    behaviour: int,
    hand: np.ndarray,
    pairs: np.ndarray,
    combine: int,
    threshold: float,
    start_state: int,
    done: int,
    timeout: int,
    macro_ticks: int,
    overshoot: int,
    turned: np.ndarray,
    bits_out: np.ndarray,
    states_out: np.ndarray,
) -> tuple[int, int, bool]:
    """Ticks of one hand-coded behaviour from row t0 with ``done`` ticks already run; returns
    (next row, ticks run in all, whether the run is over). With ``macro_ticks`` > 0 the
    behaviour runs exactly that many ticks (a quarter turn) and only the last tick's bits
    and state are written (row 0). With ``overshoot`` > 0 the run goes on for that many
    ticks after the state changed (``turned[1]`` counts them; their bits and states are
    written after the run's own rows). ``turned`` (3,) int64 carries the forward odometry,
    whether the state changed and the overshoot ticks run, from call to call."""
    readings = sim[S_READ : S_READ + 8]
    t = t0
    if macro_ticks > 0:
        while t < rand.shape[0] and done < macro_ticks:
            left, right = hand_command_nb(behaviour, readings, hand, done, 0)
            kernels.step(field, model, sim, left, right, rand, t)
            done += 1
            t += 1
        if done >= macro_ticks:
            bits_nb(readings, pairs, combine, threshold, bits_out[0])
            states_out[0] = int(sim[S_STATE])
            return t, done, True
        return t, done, False
    while t < rand.shape[0] and (done < timeout or turned[1] == 1):
        left, right = hand_command_nb(behaviour, readings, hand, done, int(turned[0]))
        turned[0] = next_turned_nb(behaviour, readings, hand, int(turned[0]), left, right)
        kernels.step(field, model, sim, left, right, rand, t)
        row = done + int(turned[2])
        bits_nb(readings, pairs, combine, threshold, bits_out[row])
        state = int(sim[S_STATE])
        states_out[row] = state
        t += 1
        if turned[1] == 1:
            turned[2] += 1
            if turned[2] >= overshoot:
                return t, done, True
            continue
        done += 1
        if state != start_state:
            if overshoot > 0:
                turned[1] = 1
                continue
            return t, done, True
    return t, done, False


def run_behaviour(
    world: World,
    faults: Faults | None,
    behaviour: Behaviour | int,
    hand_config: HandCodedConfig | None,
    coder_config: CoderConfig | None,
    start_pose: tuple[float, float, float],
    timeout: int,
    rng: np.random.Generator,
    *,
    noise: bool = True,
) -> BehaviourRun:
    """Runs one hand-coded behaviour from ``start_pose`` until the true state changes or
    ``timeout`` ticks (data collection). Random streams as in the module docstring (the
    controller stream is not used)."""
    try:
        b = int(Behaviour(int(behaviour)))
    except ValueError:
        raise InputError(f"unknown behaviour {behaviour!r} (expected 0, 1 or 2)") from None
    if int(timeout) != timeout or timeout < 1:
        raise InputError(f"timeout must be a positive number of ticks, got {timeout}")
    hand = HandCodedConfig() if hand_config is None else hand_config
    coder = CoderConfig() if coder_config is None else coder_config
    streams = Streams(rng, min(BLOCK, int(timeout) + 1))
    field, model, sim = start_sim(world, faults, noise, start_pose, streams)
    start = int(sim[S_STATE])
    macro = hand.turn_ticks if b != Behaviour.FORWARD else 0
    rows = max(int(timeout), 1) + max(int(hand.turn_overshoot), int(hand.forward_overshoot))
    bits_out = np.zeros((rows, N_PSEUDO), dtype=np.uint8)
    states_out = np.zeros(rows, dtype=np.int64)
    done = 0
    changed = False
    pairs = coder.pair_array()
    params = hand.pack()
    limit = max(int(timeout), macro)
    turned = np.zeros(3, dtype=np.int64)
    over = int(hand.turn_overshoot) if b != Behaviour.FORWARD else int(hand.forward_overshoot)
    over = 0 if macro else over
    while not changed and (done < limit or turned[1] == 1):
        streams.ensure()
        streams.t, done, changed = _behaviour_loop_entry(
            field,
            model,
            sim,
            streams.rand,
            streams.t,
            b,
            params,
            pairs,
            coder.combine_code,
            float(coder.threshold),
            start,
            done,
            int(timeout),
            macro,
            over,
            turned,
            bits_out,
            states_out,
        )
    if macro:
        end = int(sim[S_STATE])
        return BehaviourRun(
            ticks=done,
            start_state=start,
            end_state=end,
            timed_out=end == start,
            bits=bits_out[:1].copy(),
            states=states_out[:1].copy(),
        )
    if over and changed:
        n = done + int(turned[2])
        return BehaviourRun(
            ticks=done,
            start_state=start,
            end_state=int(states_out[done - 1]),
            timed_out=False,
            bits=bits_out[:n].copy(),
            states=states_out[:n].copy(),
        )
    return BehaviourRun(
        ticks=done,
        start_state=start,
        end_state=int(sim[S_STATE]) if changed else start,
        timed_out=not changed,
        bits=bits_out[:done].copy(),
        states=states_out[:done].copy(),
    )


# The Python callers of these kernels call them through their entries (numba's dispatcher, or
# the module compiled ahead of time by `twolayer compile`: twolayer/sim/_compiled.py).
_behaviour_loop_entry = entry(_behaviour_loop)
