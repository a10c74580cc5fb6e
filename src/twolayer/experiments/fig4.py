"""Fig. 4 of Pyeatt & Howe (§5.2): intermittent failure of the right motor.

The sweep: one trial without faults, then 19 trials with the right motor failing (its
command moves δ toward zero with probability 0.5 per tick), ``mild`` (δ = 1) and ``severe``
(δ = 2), RL (tables carried over, learning on) and hand-coded; and a ``control`` sequence of
20 trials without any fault, which separates the adaptation to the fault from the drift of
learning alone. The level of a trial is its index (0–19). ``--quick``: 4 trials.

The claims (§5.2), from the stored trials (:func:`claims`). With ``y`` the average steps to
goal, the *excess* of trial k is ``y_fault[k] − y_control[k]`` (same seed, same start
poses); *early* is the mean excess over the first third of the faulty trials, *late* over
the last third:

1. Under the motor failure RL degrades — RL's early excess > 0.
2. RL then recovers towards its pre-failure level within 19 trials — RL's late minus early
   excess < 0.
3. More slowly for the severe failure — RL's late excess, severe minus mild, > 0.
4. The hand-coded system does not recover — its late excess > 0.
5. Both systems reach the goal from almost every start — the mean success rate over the
   faulty trials ≥ 0.95 (*assumption*: "almost every" read as 95 %), each system.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twolayer.experiments.analysis import (
    Claim,
    Interval,
    band,
    interval,
    levels,
    matrix,
    save_figure,
    seeds_label,
    verdict,
)
from twolayer.experiments.store import TrialRow
from twolayer.experiments.sweep import Condition, Step
from twolayer.sim.faults import Faults

__all__ = ["DELTAS", "EXPERIMENT", "claims", "conditions", "motor_conditions", "plot"]

EXPERIMENT = "fig4"
DELTAS = {"mild": 1, "severe": 2}
"""δ of each failure [speed units]."""
_TRIALS, _QUICK_TRIALS = 20, 4


def motor_conditions(
    experiment: str, wheel: str, n_trials: int, *, control: bool = True
) -> list[Condition]:
    """``mild`` and ``severe`` sequences of ``n_trials`` (the first without faults) for the
    ``wheel`` (``"left"`` or ``"right"``), and the ``control`` sequence without faults."""
    clean = Faults()
    out = []
    for name, delta in DELTAS.items():
        pair = (0, delta) if wheel == "right" else (delta, 0)
        faulty = Faults(actuator_delta=pair, actuator_probability=0.5)
        steps = tuple(Step(float(k), clean if k == 0 else faulty) for k in range(n_trials))
        out.append(Condition(experiment, name, steps))
    if control:
        out.append(
            Condition(experiment, "control", tuple(Step(float(k), clean) for k in range(n_trials)))
        )
    return out


def conditions(quick: bool = False) -> list[Condition]:
    """Mild, severe and control (see the module docstring)."""
    return motor_conditions(EXPERIMENT, "right", _QUICK_TRIALS if quick else _TRIALS)


def _thirds(n_steps: int) -> tuple[slice, slice]:
    faulty = max(n_steps - 1, 1)
    third = max(1, faulty // 3)
    return slice(1, 1 + third), slice(n_steps - third, n_steps)


def _excess(
    rows: list[TrialRow], experiment: str, system: str, condition: str, control: str
) -> tuple[np.ndarray, np.ndarray] | None:
    """Per seed, (early, late) excess over the control (None without the data)."""
    seeds_f, y_f = matrix(rows, experiment, system, condition, "avg_steps")
    seeds_c, y_c = matrix(rows, control, system, "control", "avg_steps")
    common = sorted(set(seeds_f.tolist()) & set(seeds_c.tolist()))
    if not common or y_f.shape[1] < 2 or y_f.shape[1] != y_c.shape[1]:
        return None
    fi = [seeds_f.tolist().index(s) for s in common]
    ci = [seeds_c.tolist().index(s) for s in common]
    excess = y_f[fi] - y_c[ci]
    early, late = _thirds(excess.shape[1])
    return np.nanmean(excess[:, early], axis=1), np.nanmean(excess[:, late], axis=1)


def claims(
    rows: list[TrialRow], experiment: str = EXPERIMENT, *, control: str = EXPERIMENT
) -> list[Claim]:
    """The claims of §5.2 (see the module docstring) for the conditions that have data;
    the control sequence is that of experiment ``control``."""
    out = []
    late_rl: dict[str, np.ndarray] = {}
    for name in DELTAS:
        where = f"{experiment}, {name}"
        rl = _excess(rows, experiment, "rl", name, control)
        if rl is not None:
            early, late = rl
            late_rl[name] = late
            e = interval(early)
            out.append(
                Claim(
                    "under the motor failure RL degrades",
                    where,
                    f"RL early excess steps over the control {e.text()}",
                    verdict(e, 0.0, above=True),
                )
            )
            d = interval(late - early)
            out.append(
                Claim(
                    "RL then recovers towards its pre-failure level within 19 trials",
                    where,
                    f"RL late minus early excess {d.text()} (late {interval(late).text()})",
                    verdict(d, 0.0, above=False),
                )
            )
        hand = _excess(rows, experiment, "hand", name, control)
        if hand is not None:
            h = interval(hand[1])
            out.append(
                Claim(
                    "the hand-coded system does not recover",
                    where,
                    f"hand-coded late excess steps over the control {h.text()} "
                    f"(early {interval(hand[0]).text()})",
                    verdict(h, 0.0, above=True),
                )
            )
    if set(late_rl) == set(DELTAS):
        common = min(len(v) for v in late_rl.values())
        d = interval(late_rl["severe"][:common] - late_rl["mild"][:common])
        out.append(
            Claim(
                "RL recovers more slowly from the severe failure",
                f"{experiment}, severe vs mild",
                f"RL late excess, severe minus mild: {d.text()}",
                verdict(d, 0.0, above=True),
            )
        )
    for name in DELTAS:
        for system, label in (("rl", "RL"), ("hand", "hand-coded")):
            _, rate = matrix(rows, experiment, system, name, "success_rate")
            if rate.shape[1] < 2:
                continue
            iv: Interval = interval(np.nanmean(rate[:, 1:], axis=1))
            out.append(
                Claim(
                    "both systems reach the goal from almost every start",
                    f"{experiment}, {name}, {label}",
                    f"mean success rate over the faulty trials {iv.text()}",
                    verdict(iv, 0.95, above=True),
                )
            )
    return out


_STYLE = {"rl": ("RL", "C0"), "hand": ("hand-coded", "C3")}


def plot(
    rows: list[TrialRow],
    path: str | Path,
    *,
    experiment: str = EXPERIMENT,
    control: str = EXPERIMENT,
    title: str = "",
) -> Path | None:
    """``fig4.png``: average steps per trial, one panel per failure, RL and hand-coded
    (mean and 95 % band), their control sequences dashed. None without data."""
    from matplotlib.figure import Figure

    names = [
        n for n in DELTAS if any(r.experiment == experiment and r.condition == n for r in rows)
    ]
    if not names:
        return None
    fig = Figure(figsize=(11.0, 4.2), dpi=100)
    for i, name in enumerate(names):
        ax = fig.add_subplot(1, len(names), i + 1)
        for system, (label, colour) in _STYLE.items():
            for exp, condition, ls, alpha in (
                (experiment, name, "-", 0.2),
                (control, "control", "--", 0.08),
            ):
                x = levels(rows, exp, system, condition)
                if not x.size:
                    continue
                seeds, values = matrix(rows, exp, system, condition, "avg_steps")
                mean, lo, hi = band(values)
                text = f"{label}, {condition}" + (
                    f" ({seeds_label(len(seeds))})" if ls == "-" else ""
                )
                ax.plot(x, mean, ls, c=colour, lw=1.4, label=text)
                ax.fill_between(x, lo, hi, color=colour, alpha=alpha, lw=0)
        ax.axvline(0.5, c="k", lw=0.6, alpha=0.5)
        ax.set_xlabel("trial (0: no fault; then the motor fails)")
        ax.set_ylabel("average steps to goal")
        ax.set_title(f"{name} (δ = {DELTAS[name]})", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(
        title or "Fig. 4: intermittent right-motor failure (mean, 95 % bootstrap band)",
        fontsize=10,
    )
    fig.tight_layout()
    return save_figure(fig, path)
