"""Beyond the paper: the same machinery on faults and settings §5 does not try.

* ``sensors`` — one sensor fails at a time: ``dead-k`` (sensor k reads 0) and ``stuck-k``
  (sensor k reads 1023 — *assumption*: stuck saturated, i.e. a phantom obstacle; a sensor
  stuck at 0 is the dead one), for each of the 8 sensors; a sequence of 5 trials, the first
  without the fault (learning carried over, as in Fig. 4). ``--quick``: sensors 2 and 5,
  2 trials.
* ``motor-left`` — the intermittent failure of Fig. 4 on the *left* motor, mild and severe,
  20 trials; its control is Fig. 4's control sequence (the same streams, so the same
  trials: running it again would repeat them). ``--quick``: 4 trials.
* ``threshold`` — the hand-coded system's bump threshold as a sweep dimension: thresholds
  300, 500, 700, 900 [raw IR units] × impairment (``scale``) 0 to 0.5 in steps of 0.05.
  The paper attributes the hand-coded failures to the threshold effect (the bump reaction
  stops firing once the impaired readings cannot reach the threshold, at f > 1 − t/1023);
  the claim checked: the rise of failures with impairment is larger at the highest
  threshold than at the lowest. ``--quick``: thresholds 300 and 900, f ∈ {0, 0.25, 0.5}.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twolayer.experiments import fig4
from twolayer.experiments.analysis import (
    Claim,
    band,
    interval,
    levels,
    matrix,
    save_figure,
    verdict,
)
from twolayer.experiments.store import TrialRow
from twolayer.experiments.sweep import Condition, Step
from twolayer.sim.faults import Faults
from twolayer.sim.robot import IR_MAX, N_SENSORS

__all__ = [
    "STUCK_VALUE",
    "THRESHOLDS",
    "motor_left_conditions",
    "plot_sensors",
    "plot_threshold",
    "sensor_conditions",
    "threshold_claims",
    "threshold_conditions",
]

STUCK_VALUE = float(IR_MAX)
"""The reading of a stuck sensor [raw IR units]."""
THRESHOLDS = (300.0, 500.0, 700.0, 900.0)
"""Bump thresholds of the ``threshold`` sweep [raw IR units]."""


def sensor_conditions(quick: bool = False) -> list[Condition]:
    """``dead-k`` and ``stuck-k`` for each sensor k (see the module docstring)."""
    sensors = (2, 5) if quick else tuple(range(N_SENSORS))
    n = 2 if quick else 5
    out = []
    for k in sensors:
        for name, faults in (
            (f"dead-{k}", Faults(dead=(k,))),
            (f"stuck-{k}", Faults(stuck=((k, STUCK_VALUE),))),
        ):
            steps = tuple(Step(float(i), Faults() if i == 0 else faults) for i in range(n))
            out.append(Condition("sensors", name, steps))
    return out


def motor_left_conditions(quick: bool = False) -> list[Condition]:
    """Mild and severe left-motor failure (its control: Fig. 4's)."""
    return fig4.motor_conditions("motor-left", "left", 4 if quick else 20, control=False)


def threshold_conditions(quick: bool = False) -> list[Condition]:
    """Hand-coded only: one impairment sweep per bump threshold."""
    thresholds = (THRESHOLDS[0], THRESHOLDS[-1]) if quick else THRESHOLDS
    grid = (0.0, 0.25, 0.5) if quick else tuple(k / 20 for k in range(11))
    return [
        Condition(
            "threshold",
            f"t={t:g}",
            tuple(Step(f, Faults.impaired(f)) for f in grid),
            systems=("hand",),
            bump_threshold=t,
        )
        for t in thresholds
    ]


def _threshold_names(rows: list[TrialRow]) -> list[str]:
    names = {r.condition for r in rows if r.experiment == "threshold"}
    return sorted(names, key=lambda n: float(n.split("=")[1]))


def threshold_claims(rows: list[TrialRow]) -> list[Claim]:
    """The threshold effect (see the module docstring), when two thresholds have data."""
    names = _threshold_names(rows)
    if len(names) < 2:
        return []
    rises = []
    for name in (names[0], names[-1]):
        x = levels(rows, "threshold", "hand", name)
        _, fail = matrix(rows, "threshold", "hand", name, "failures")
        low, high = x <= 0.05 + 1e-9, x >= 0.25 - 1e-9
        rises.append(np.nanmean(fail[:, high], 1) - np.nanmean(fail[:, low], 1))
    n = min(len(r) for r in rises)
    d = interval(rises[1][:n] - rises[0][:n])
    return [
        Claim(
            "the hand-coded failures come from the bump threshold (threshold effect)",
            f"threshold, {names[-1]} vs {names[0]}",
            f"rise of failures (f ≥ 0.25 minus f ≤ 0.05), highest minus lowest threshold: "
            f"{d.text()}",
            verdict(d, 0.0, above=True),
        )
    ]


def motor_left_claims(rows: list[TrialRow]) -> list[Claim]:
    """Fig. 4's claims on the left motor (against Fig. 4's control)."""
    return fig4.claims(rows, "motor-left", control=fig4.EXPERIMENT)


def plot_sensors(rows: list[TrialRow], path: str | Path) -> Path | None:
    """``sensors.png``: per condition, the mean average steps over the faulty trials, RL and
    hand-coded, with the 95 % band over seeds. None without data."""
    from matplotlib.figure import Figure

    names = sorted(
        {r.condition for r in rows if r.experiment == "sensors"},
        key=lambda n: (int(n.split("-")[1]), n),
    )
    if not names:
        return None
    fig = Figure(figsize=(max(6.0, 0.6 * len(names) + 2), 4.2), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    width = 0.4
    for i, (system, label, colour) in enumerate((("rl", "RL", "C0"), ("hand", "hand-coded", "C3"))):
        means, errs = [], []
        for name in names:
            _, y = matrix(rows, "sensors", system, name, "avg_steps")
            iv = interval(np.nanmean(y[:, 1:], axis=1) if y.shape[1] > 1 else y[:, 0])
            means.append(iv.mean)
            errs.append((iv.mean - iv.lo, iv.hi - iv.mean))
        x = np.arange(len(names)) + (i - 0.5) * width
        ax.bar(x, means, width, color=colour, alpha=0.8, label=label)
        ax.errorbar(x, means, yerr=np.array(errs).T, fmt="none", ecolor="k", lw=0.8)
    ax.set_xticks(np.arange(len(names)), names, rotation=45, fontsize=8)
    ax.set_ylabel("average steps to goal (faulty trials)")
    ax.set_title("one failed sensor (dead: reads 0; stuck: reads 1023)", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return save_figure(fig, path)


def plot_threshold(rows: list[TrialRow], path: str | Path) -> Path | None:
    """``threshold.png``: hand-coded failures and average steps against the impairment,
    one line per bump threshold (mean and 95 % band). None without data."""
    from matplotlib.figure import Figure

    names = _threshold_names(rows)
    if not names:
        return None
    fig = Figure(figsize=(11.0, 4.2), dpi=100)
    for j, (metric, label) in enumerate(
        (("failures", "failures during trial"), ("avg_steps", "average steps to goal"))
    ):
        ax = fig.add_subplot(1, 2, j + 1)
        for i, name in enumerate(names):
            x = levels(rows, "threshold", "hand", name)
            _, y = matrix(rows, "threshold", "hand", name, metric)
            mean, lo, hi = band(y)
            ax.plot(100 * x, mean, c=f"C{i}", lw=1.4, label=f"hand-coded, {name}")
            ax.fill_between(100 * x, lo, hi, color=f"C{i}", alpha=0.15, lw=0)
        ax.set_xlabel("sensor impairment [%] (scale)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if j == 0:
            ax.legend(fontsize=8)
    fig.suptitle("the bump threshold of the hand-coded system", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)
