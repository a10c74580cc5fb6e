"""Fig. 3 of Pyeatt & Howe (§5.1): gradual failure of all sensors.

The sweep: the impairment f from 0 to 0.5 in steps of 0.01, in order, one trial per level,
for the RL system (its tables carried over from level to level, learning on) and the
hand-coded one; in both impairment modes (``scale``: every reading × (1 − f); ``range``:
every probe's offset × (1 − f), the paper's wording). ``--quick``: f ∈ {0, 0.1, 0.25, 0.5}.

The claims (§5.1), each computed from the stored trials (:func:`claims`):

1. RL failures stay under 5 per trial up to 50 % impairment — the largest per-level mean
   of RL failures over seeds, its interval from the level where it is reached, against 5;
   the sweep must reach f = 0.5.
2. Hand-coded failures rise with impairment (the threshold effect) — per seed, the mean
   failures at f ≥ 0.25 minus the mean at f ≤ 0.05, above 0.
3. RL's average steps rise sharply at first and more slowly after 10 % — per seed, the
   slope of average steps per unit f from f = 0 to 0.10 is > 0 and larger than the slope
   from 0.10 to 0.50 (each end the mean of the levels within ±0.02 of it).

The figure (:func:`plot`): two panels per mode, as in the paper — failures during trial
and average steps to goal against the impairment, RL and hand-coded, the mean over seeds
and its 95 % band; ``smooth=True`` draws the paper's window-9 moving mean instead.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twolayer.experiments.analysis import (
    Claim,
    Interval,
    Verdict,
    band,
    both,
    interval,
    levels,
    matrix,
    save_figure,
    seeds_label,
    smooth,
    verdict,
)
from twolayer.experiments.store import TrialRow
from twolayer.experiments.sweep import Condition, Step
from twolayer.sim.faults import Faults, ImpairmentMode

__all__ = ["EXPERIMENT", "MODES", "claims", "conditions", "plot"]

EXPERIMENT = "fig3"
MODES = tuple(m.value for m in ImpairmentMode)
_FULL = tuple(k / 100 for k in range(51))
_QUICK = (0.0, 0.1, 0.25, 0.5)


def conditions(quick: bool = False) -> list[Condition]:
    """One condition per impairment mode (see the module docstring)."""
    grid = _QUICK if quick else _FULL
    return [
        Condition(EXPERIMENT, mode, tuple(Step(f, Faults.impaired(f, mode)) for f in grid))
        for mode in MODES
    ]


def _near(x: np.ndarray, values: np.ndarray, at: float) -> np.ndarray:
    """(n_seeds,) mean of the columns whose level is within 0.02 of ``at``."""
    cols = np.abs(x - at) <= 0.02 + 1e-9
    if not cols.any():
        return np.full(values.shape[0], np.nan)
    return np.nanmean(values[:, cols], axis=1)


def claims(rows: list[TrialRow]) -> list[Claim]:
    """The claims of §5.1 for each mode that has data."""
    out = []
    for mode in MODES:
        x = levels(rows, EXPERIMENT, "rl", mode)
        where = f"fig3, {mode}"
        if x.size:
            _, fail = matrix(rows, EXPERIMENT, "rl", mode, "failures")
            mean, lo, hi = band(fail)
            j = int(np.nanargmax(mean))
            iv = Interval(
                float(mean[j]), float(lo[j]), float(hi[j]), int(np.isfinite(fail[:, j]).sum())
            )
            v = verdict(iv, 5.0, above=False)
            if x.max() < 0.5 - 1e-9 and v is Verdict.HOLDS:
                v = Verdict.INCONCLUSIVE
            out.append(
                Claim(
                    "RL failures stay under 5 per trial up to 50 % impairment",
                    where,
                    f"largest mean RL failures {iv.text()} at f = {x[j]:.2f}",
                    v,
                )
            )
            _, steps = matrix(rows, EXPERIMENT, "rl", mode, "avg_steps")
            y0, y1, y5 = (_near(x, steps, at) for at in (0.0, 0.1, 0.5))
            early = interval((y1 - y0) / 0.1)
            diff = interval((y1 - y0) / 0.1 - (y5 - y1) / 0.4)
            out.append(
                Claim(
                    "RL's average steps rise sharply at first and more slowly after 10 %",
                    where,
                    f"slope 0–10 % {early.text()} steps per unit f; minus slope 10–50 %: "
                    f"{diff.text()}",
                    both(verdict(early, 0.0, above=True), verdict(diff, 0.0, above=True)),
                )
            )
        xh = levels(rows, EXPERIMENT, "hand", mode)
        if xh.size:
            _, hand = matrix(rows, EXPERIMENT, "hand", mode, "failures")
            low, high = xh <= 0.05 + 1e-9, xh >= 0.25 - 1e-9
            if low.any() and high.any():
                rise = interval(np.nanmean(hand[:, high], 1) - np.nanmean(hand[:, low], 1))
                v = verdict(rise, 0.0, above=True)
            else:
                rise, v = Interval(np.nan, np.nan, np.nan, 0), Verdict.INCONCLUSIVE
            out.append(
                Claim(
                    "hand-coded failures rise with impairment (threshold effect)",
                    where,
                    f"mean failures at f ≥ 0.25 minus at f ≤ 0.05: {rise.text()}",
                    v,
                )
            )
    return out


_STYLE = {"rl": ("RL", "C0"), "hand": ("hand-coded", "C3")}


def plot(rows: list[TrialRow], path: str | Path, *, smooth_window: int = 0) -> Path | None:
    """``fig3.png`` (see the module docstring); None when there is no Fig. 3 data."""
    from matplotlib.figure import Figure

    modes = [m for m in MODES if any(r.condition == m and r.experiment == EXPERIMENT for r in rows)]
    if not modes:
        return None
    fig = Figure(figsize=(11.0, 4.0 * len(modes)), dpi=100)
    for i, mode in enumerate(modes):
        for j, (metric, label) in enumerate(
            (("failures", "failures during trial"), ("avg_steps", "average steps to goal"))
        ):
            ax = fig.add_subplot(len(modes), 2, 2 * i + j + 1)
            for system, (name, colour) in _STYLE.items():
                x = levels(rows, EXPERIMENT, system, mode)
                if not x.size:
                    continue
                seeds, values = matrix(rows, EXPERIMENT, system, mode, metric)
                mean, lo, hi = band(values)
                if smooth_window > 1:
                    xs, mean = smooth(x, mean, smooth_window)
                    _, lo = smooth(x, lo, smooth_window)
                    _, hi = smooth(x, hi, smooth_window)
                else:
                    xs = x
                ax.plot(
                    100 * xs, mean, c=colour, lw=1.4, label=f"{name} ({seeds_label(len(seeds))})"
                )
                ax.fill_between(100 * xs, lo, hi, color=colour, alpha=0.2, lw=0)
            ax.set_xlabel(f"sensor impairment [%] ({mode})")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            if i == 0 and j == 0:
                ax.legend(fontsize=8)
    title = "Fig. 3: gradual sensor failure (mean, 95 % bootstrap band over seeds"
    title += f", moving mean of {smooth_window})" if smooth_window > 1 else ")"
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)
