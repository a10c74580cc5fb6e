"""Bands, smoothing and verdicts, checked by hand; and the claims' verdicts computed from a
synthetic database where every claim holds and from one where none does."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from twolayer.experiments.analysis import (
    Interval,
    Verdict,
    band,
    interval,
    matrix,
    smooth,
    verdict,
)
from twolayer.experiments.reproduce import write_outputs
from twolayer.experiments.store import TaskRecord, TrialRow, open_store
from twolayer.experiments.trial import TrialMetrics


def test_a_band_over_one_seed_is_that_seed_and_over_equal_seeds_is_a_point() -> None:
    mean, lo, hi = band(np.array([[1.0, 2.0, np.nan]]))
    np.testing.assert_array_equal(mean[:2], [1.0, 2.0])
    np.testing.assert_array_equal(lo[:2], mean[:2])
    assert np.isnan(mean[2])
    mean, lo, hi = band(np.array([[3.0, 1.0], [3.0, 5.0], [3.0, 9.0]]))
    assert (mean[0], lo[0], hi[0]) == (3.0, 3.0, 3.0)
    assert mean[1] == 5.0 and 1.0 <= lo[1] < 5.0 < hi[1] <= 9.0


def test_the_bootstrap_interval_narrows_with_more_seeds_and_is_repeatable() -> None:
    rng = np.random.default_rng(3)
    few, many = rng.normal(10.0, 2.0, 5), rng.normal(10.0, 2.0, 200)
    a, b = interval(few), interval(many)
    assert a.lo < a.mean < a.hi and b.lo < b.mean < b.hi
    assert (b.hi - b.lo) < (a.hi - a.lo)
    assert b.lo < 10.0 < b.hi
    assert interval(few) == a


def test_smoothing_is_the_moving_mean_of_nine_that_loses_the_end_points() -> None:
    x = np.arange(12, dtype=float)
    y = x**2
    xs, ys = smooth(x, y, 9)
    np.testing.assert_array_equal(xs, [4.0, 5.0, 6.0, 7.0])
    assert ys[0] == pytest.approx(sum(k * k for k in range(9)) / 9)
    assert ys[-1] == pytest.approx(sum(k * k for k in range(3, 12)) / 9)
    xs, ys = smooth(x[:5], y[:5], 9)
    np.testing.assert_array_equal(ys, y[:5])


def test_a_verdict_needs_the_whole_band_on_one_side() -> None:
    assert verdict(Interval(2.0, 1.0, 3.0, 5), 5.0, above=False) is Verdict.HOLDS
    assert verdict(Interval(6.0, 5.5, 7.0, 5), 5.0, above=False) is Verdict.FAILS
    assert verdict(Interval(4.5, 4.0, 6.0, 5), 5.0, above=False) is Verdict.INCONCLUSIVE
    assert verdict(Interval(2.0, 1.0, 3.0, 5), 0.0, above=True) is Verdict.HOLDS
    assert verdict(Interval(-2.0, -3.0, -1.0, 5), 0.0, above=True) is Verdict.FAILS
    assert verdict(Interval(2.0, 1.0, 3.0, 1), 0.0, above=True) is Verdict.INCONCLUSIVE


# ---- the claims from a synthetic database ---------------------------------------------------

SEEDS = range(4)


def _metrics(failures: float, steps: float, success: float) -> dict:
    f = max(0, round(failures))
    return TrialMetrics(f, int(64 * success), 64, float(steps), success, 0.8).as_dict()


def _synthetic(paper_right: bool) -> list[TrialRow]:
    """Fig. 3 and Fig. 4 trials whose shape follows the paper (or its opposite)."""
    rng = np.random.default_rng(0)
    rows = []
    for seed in SEEDS:
        for mode in ("scale", "range"):
            for k in range(51):
                f = k / 100
                noise = rng.normal(0, 0.2)
                if paper_right:
                    rl_fail, hand_fail = 1 + 4 * f + noise, 1 + 60 * f + noise
                    rl_steps = 300 + 4000 * min(f, 0.1) + 500 * max(f - 0.1, 0) + 5 * noise
                else:
                    rl_fail, hand_fail = 2 + 40 * f + noise, 10 - 10 * f + noise
                    rl_steps = 300 + 200 * min(f, 0.1) + 3000 * max(f - 0.1, 0) + 5 * noise
                rows.append(
                    TrialRow("fig3", "rl", seed, mode, k, f, _metrics(rl_fail, rl_steps, 1))
                )
                rows.append(
                    TrialRow("fig3", "hand", seed, mode, k, f, _metrics(hand_fail, 400, 0.9))
                )
        for cond in ("mild", "severe", "control"):
            sev = {"mild": 1.0, "severe": 2.0, "control": 0.0}[cond]
            for k in range(20):
                base = 300 + rng.normal(0, 3)
                faulty = k > 0 and cond != "control"
                if paper_right:
                    rl = base + (200 * sev * np.exp(-(k - 1) / (3 * sev)) if faulty else 0)
                    hand = base + (150 * sev if faulty else 0)
                    success = 0.99
                else:
                    late = 100 * max(k - 6, 0) / max(sev, 1)
                    rl = base + (-20 * sev + late if faulty else 0)
                    hand = base - (50 * sev if faulty else 0)
                    success = 0.6
                rows.append(TrialRow("fig4", "rl", seed, cond, k, k, _metrics(0, rl, success)))
                rows.append(TrialRow("fig4", "hand", seed, cond, k, k, _metrics(0, hand, success)))
    return rows


def _verdicts(tmp_path: Path, rows: list[TrialRow]) -> dict[tuple[str, str], str]:
    with open_store(tmp_path / "results.sqlite", {"profile": "default", "hash": "x"}) as st:
        st.record(TaskRecord("all", "trials", "fig3", "rl", 0, "", len(rows), 0.0, 0.0), rows)
    write_outputs(tmp_path)
    report = (tmp_path / "report.md").read_text()
    found = {}
    for line in report.splitlines():
        m = re.match(r"\| (.+?) \| (.+?) \| .+ \| \*\*(.+)\*\* \|$", line)
        if m:
            found[m.group(1), m.group(2)] = m.group(3)
    return found


def test_the_claims_hold_on_data_shaped_like_the_paper(tmp_path: Path) -> None:
    found = _verdicts(tmp_path, _synthetic(paper_right=True))
    assert len(found) == 17
    assert set(found.values()) == {"holds"}, found
    for name in ("fig3.png", "fig4.png", "trials.csv"):
        assert (tmp_path / name).stat().st_size > 0


def test_the_claims_do_not_hold_on_data_shaped_against_the_paper(tmp_path: Path) -> None:
    found = _verdicts(tmp_path, _synthetic(paper_right=False))
    assert len(found) == 17
    assert set(found.values()) == {"does not hold"}, found


def test_the_measured_numbers_are_those_of_the_database(tmp_path: Path) -> None:
    rows = _synthetic(paper_right=True)
    _verdicts(tmp_path, rows)
    report = (tmp_path / "report.md").read_text()
    _, fail = matrix(rows, "fig3", "rl", "scale", "failures")
    worst = fail.mean(axis=0).max()
    assert f"largest mean RL failures {worst:.3g} [" in report
