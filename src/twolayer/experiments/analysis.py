"""What the figures and the claims are computed from: the stored trials as per-seed arrays,
95 % bootstrap bands over seeds, the paper's mean smoothing, and verdicts.

* :func:`matrix` — one metric of one (experiment, system, condition) as an array
  (n_seeds, n_steps), NaN where a trial is missing;
* :func:`band` — per step, the mean over seeds and its 95 % percentile-bootstrap interval
  (``scipy.stats.bootstrap``, 2000 resamples, a fixed generator so that the same numbers give
  the same band; with one seed the band is that seed's value);
* :func:`smooth` — the paper's mean smoothing (a moving mean over ``window`` = 9 points,
  which loses ``window // 2`` points at each end, as in its Fig. 3): an option of the plots,
  never applied to the stored data or to the claims;
* :class:`Claim` and :func:`verdict` — a claim's measured number and its verdict from an
  interval: *holds* when the whole interval is on the claim's side of the threshold, *does
  not hold* when it is wholly on the other side, otherwise *inconclusive*; every claim needs
  at least :data:`MIN_SEEDS` seeds.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from twolayer.experiments.store import TrialRow

__all__ = [
    "MIN_SEEDS",
    "Claim",
    "Interval",
    "Verdict",
    "band",
    "both",
    "interval",
    "levels",
    "matrix",
    "save_figure",
    "seeds_label",
    "smooth",
    "verdict",
]

MIN_SEEDS = 2
"""Seeds a verdict needs (a band over one seed says nothing about the spread)."""

_RESAMPLES = 2000
_BAND_SEED = 20260101


class Verdict(enum.StrEnum):
    HOLDS = "holds"
    FAILS = "does not hold"
    INCONCLUSIVE = "inconclusive"


@dataclass(frozen=True)
class Interval:
    """A mean over seeds and its 95 % bootstrap interval."""

    mean: float
    lo: float
    hi: float
    n: int

    def text(self, fmt: str = "{:.3g}") -> str:
        if not math.isfinite(self.mean):
            return "n/a"
        return f"{fmt.format(self.mean)} [{fmt.format(self.lo)}, {fmt.format(self.hi)}]"


@dataclass(frozen=True)
class Claim:
    """One of the paper's claims against the data: what it says, where it is measured,
    the measured number and the verdict."""

    claim: str
    where: str
    measured: str
    verdict: Verdict


def _select(
    rows: Iterable[TrialRow], experiment: str, system: str, condition: str
) -> list[TrialRow]:
    return [
        r
        for r in rows
        if r.experiment == experiment and r.system == system and r.condition == condition
    ]


def levels(rows: Iterable[TrialRow], experiment: str, system: str, condition: str) -> NDArray:
    """(n_steps,) the level of each step (sorted by step)."""
    by_step = {r.step: r.level for r in _select(rows, experiment, system, condition)}
    return np.array([by_step[k] for k in sorted(by_step)], dtype=float)


def matrix(
    rows: Iterable[TrialRow], experiment: str, system: str, condition: str, metric: str
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """(seeds (n_seeds,), values (n_seeds, n_steps)) of ``metric``, NaN where missing."""
    chosen = _select(rows, experiment, system, condition)
    seeds = sorted({r.seed for r in chosen})
    steps = sorted({r.step for r in chosen})
    out = np.full((len(seeds), len(steps)), np.nan)
    si = {s: i for i, s in enumerate(seeds)}
    ki = {k: j for j, k in enumerate(steps)}
    for r in chosen:
        value = r.metrics.get(metric)
        if value is not None:
            out[si[r.seed], ki[r.step]] = float(value)
    return np.array(seeds, dtype=np.int64), out


def _bootstrap(data: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    """(lo, hi) per column of ``data`` (n, m) with no NaN and n >= 2."""
    from scipy.stats import bootstrap

    lo = data.mean(axis=0).copy()
    hi = lo.copy()
    spread = np.ptp(data, axis=0) > 0
    if spread.any():
        res = bootstrap(
            (data[:, spread],),
            np.mean,
            axis=0,
            confidence_level=0.95,
            n_resamples=_RESAMPLES,
            method="percentile",
            vectorized=True,
            rng=np.random.default_rng(_BAND_SEED),
        )
        lo[spread] = res.confidence_interval.low
        hi[spread] = res.confidence_interval.high
    return lo, hi


def band(values: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
    """(mean, lo, hi), each (n_steps,), over the seeds (rows) of ``values``, ignoring the
    seeds that miss a step."""
    values = np.atleast_2d(np.asarray(values, dtype=float))
    n_steps = values.shape[1]
    mean = np.full(n_steps, np.nan)
    lo, hi = mean.copy(), mean.copy()
    finite = np.isfinite(values)
    counts = finite.sum(axis=0)
    full = counts == values.shape[0]
    if values.shape[0] >= 2 and full.any():
        mean[full] = values[:, full].mean(axis=0)
        lo[full], hi[full] = _bootstrap(values[:, full])
    for j in np.flatnonzero(~full & (counts > 0)):
        col = values[finite[:, j], j]
        mean[j] = col.mean()
        if col.size == 1:
            lo[j] = hi[j] = mean[j]
        else:
            a, b = _bootstrap(col[:, None])
            lo[j], hi[j] = a[0], b[0]
    if values.shape[0] == 1:
        mean[full] = lo[full] = hi[full] = values[0, full]
    return mean, lo, hi


def interval(per_seed: NDArray[np.float64]) -> Interval:
    """The mean of a per-seed statistic and its 95 % bootstrap interval (NaN seeds left out)."""
    x = np.asarray(per_seed, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return Interval(math.nan, math.nan, math.nan, 0)
    if x.size == 1:
        return Interval(float(x[0]), float(x[0]), float(x[0]), 1)
    lo, hi = _bootstrap(x[:, None])
    return Interval(float(x.mean()), float(lo[0]), float(hi[0]), int(x.size))


def verdict(iv: Interval, threshold: float, *, above: bool) -> Verdict:
    """The verdict of "the mean is above (``above``) or below ``threshold``" from ``iv``."""
    if iv.n < MIN_SEEDS or not math.isfinite(iv.lo):
        return Verdict.INCONCLUSIVE
    if above:
        if iv.lo > threshold:
            return Verdict.HOLDS
        if iv.hi <= threshold:
            return Verdict.FAILS
    else:
        if iv.hi < threshold:
            return Verdict.HOLDS
        if iv.lo >= threshold:
            return Verdict.FAILS
    return Verdict.INCONCLUSIVE


def both(*verdicts: Verdict) -> Verdict:
    """The verdict of a conjunction: holds if all hold, fails if one fails."""
    if any(v is Verdict.FAILS for v in verdicts):
        return Verdict.FAILS
    if all(v is Verdict.HOLDS for v in verdicts):
        return Verdict.HOLDS
    return Verdict.INCONCLUSIVE


def smooth(
    x: NDArray[np.float64], y: NDArray[np.float64], window: int = 9
) -> tuple[NDArray, NDArray]:
    """The paper's moving mean of ``y`` over ``window`` points (``x`` trimmed alike); the
    curve as it is when it has fewer points than the window."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if window <= 1 or len(y) < window:
        return x, y
    kernel = np.full(window, 1.0 / window)
    half = window // 2
    return x[half : len(x) - half], np.convolve(y, kernel, mode="valid")


def save_figure(fig: Any, path: str | Path) -> Path:
    """Write a matplotlib figure as PNG, atomically. Returns the path."""
    from twolayer.arch.collect import atomic_output

    path = Path(path)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


def seeds_label(n: int) -> str:
    """``"1 seed"``, ``"2 seeds"``, ... for the figures' legends."""
    return f"{n} seed" if n == 1 else f"{n} seeds"
