"""``twolayer reproduce`` and ``twolayer report``: the paper's §5 as sweeps, and their outputs.

:func:`reproduce` runs (or resumes) the experiments into an output folder and then writes
the outputs; :func:`write_outputs` writes them from the database alone:

* ``results.sqlite`` — the store (:mod:`twolayer.experiments.store`);
* ``trials.csv`` — one row per stored trial, columns :func:`csv_columns`;
* ``fig3.png``, ``fig4.png`` and, when run, ``sensors.png``, ``motor-left.png``,
  ``threshold.png``; ``train.png`` — the training passes' learning curve;
* ``report.md`` — the settings, the figures, the claims of the paper against the stored
  numbers (each verdict computed by the experiment's module) and where the time went.

The experiments (:data:`EXPERIMENTS`): ``fig3`` and ``fig4`` are the paper's (``all`` runs
both); ``sensors``, ``motor-left`` and ``threshold`` go beyond it (``beyond`` runs the
three).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from twolayer.errors import InputError
from twolayer.experiments import beyond, fig3, fig4
from twolayer.experiments.analysis import (
    Claim,
    band,
    interval,
    matrix,
    save_figure,
    seeds_label,
)
from twolayer.experiments.engine import (
    DaskExecutor,
    Executor,
    LocalExecutor,
    SweepSummary,
    configuration_hash,
    run_sweep,
)
from twolayer.experiments.profiles import get_profile
from twolayer.experiments.store import (
    DB_NAME,
    SOFTWARE_VERSION,
    Store,
    TrialRow,
    metric_columns,
    open_store,
)
from twolayer.experiments.sweep import Condition, tasks_of
from twolayer.sim import load_map

__all__ = [
    "EXPERIMENTS",
    "GROUPS",
    "Experiment",
    "configuration",
    "csv_columns",
    "expand",
    "reproduce",
    "write_outputs",
]


@dataclass(frozen=True)
class Experiment:
    """One experiment: its conditions (full or quick), its claims and its figure."""

    name: str
    conditions: Callable[[bool], list[Condition]]
    claims: Callable[[list[TrialRow]], list[Claim]]
    plot: Callable[[list[TrialRow], Path, int], Path | None]
    figure: str
    paper: bool


EXPERIMENTS: dict[str, Experiment] = {
    e.name: e
    for e in (
        Experiment(
            "fig3",
            fig3.conditions,
            fig3.claims,
            lambda rows, p, w: fig3.plot(rows, p, smooth_window=w),
            "fig3.png",
            True,
        ),
        Experiment(
            "fig4",
            fig4.conditions,
            fig4.claims,
            lambda rows, p, w: fig4.plot(rows, p),
            "fig4.png",
            True,
        ),
        Experiment(
            "sensors",
            beyond.sensor_conditions,
            lambda rows: [],
            lambda rows, p, w: beyond.plot_sensors(rows, p),
            "sensors.png",
            False,
        ),
        Experiment(
            "motor-left",
            beyond.motor_left_conditions,
            beyond.motor_left_claims,
            lambda rows, p, w: fig4.plot(
                rows,
                p,
                experiment="motor-left",
                control="fig4",
                title="intermittent left-motor failure (control: Fig. 4's)",
            ),
            "motor-left.png",
            False,
        ),
        Experiment(
            "threshold",
            beyond.threshold_conditions,
            beyond.threshold_claims,
            lambda rows, p, w: beyond.plot_threshold(rows, p),
            "threshold.png",
            False,
        ),
    )
}
GROUPS = {"all": ("fig3", "fig4"), "beyond": ("sensors", "motor-left", "threshold")}
"""Names that stand for several experiments."""


def expand(names: Sequence[str]) -> list[str]:
    """The experiments that ``names`` (experiments or groups) stand for, in catalogue order."""
    chosen: set[str] = set()
    for n in names:
        if n in GROUPS:
            chosen.update(GROUPS[n])
        elif n in EXPERIMENTS:
            chosen.add(n)
        else:
            known = ", ".join([*EXPERIMENTS, *GROUPS])
            raise InputError(f"unknown experiment {n!r} (expected one of {known})")
    if not chosen:
        raise InputError("no experiment given")
    return [n for n in EXPERIMENTS if n in chosen]


def configuration(profile: str, map: str, quick: bool) -> dict[str, Any]:
    """The whole configuration a database is bound to: the profile, the pipeline (of seed
    0; a seed replaces only the seeds), the trial budget and every experiment's conditions;
    with its hash under ``hash``."""
    p = get_profile(profile)
    cfg = p.pipeline(map, 0, quick=quick)
    body = {
        "profile": profile,
        "quick": quick,
        "map": map,
        "pipeline": dataclasses.asdict(cfg),
        "trial": dataclasses.asdict(p.trial_config(quick=quick)),
        "experiments": {
            name: [dataclasses.asdict(c) for c in e.conditions(quick)]
            for name, e in EXPERIMENTS.items()
        },
    }
    return {
        "profile": profile,
        "quick": quick,
        "map": map,
        "hash": configuration_hash(body),
        "configuration": body,
    }


def _writable_folder(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out}: cannot create the output folder ({exc.strerror})") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise InputError(f"{out}: the output folder is not writable")


def reproduce(
    out: str | Path,
    names: Sequence[str],
    *,
    seeds: int = 10,
    first_seed: int = 0,
    workers: int = 1,
    scheduler: str | None = None,
    quick: bool = False,
    map: str = "default",
    profile: str = "default",
    progress: bool = False,
    argv: Sequence[str] = (),
    smooth_window: int = 0,
    log: Callable[[str], None] | None = None,
) -> SweepSummary:
    """Run or resume ``names`` for seeds ``first_seed .. first_seed + seeds − 1`` into
    ``out``, then write the outputs (:func:`write_outputs`)."""
    experiments = expand(names)
    if seeds < 1:
        raise InputError(f"--seeds must be >= 1, got {seeds}")
    if first_seed < 0:
        raise InputError(f"--first-seed must be >= 0, got {first_seed}")
    p = get_profile(profile)
    world = load_map(map)
    out = Path(out)
    _writable_folder(out)
    conf = configuration(profile, map, quick)
    db = out / DB_NAME
    if db.exists():
        open_store(db, conf).close()  # a foreign database is refused before any work
    executor: Executor = (
        DaskExecutor(scheduler) if scheduler is not None else LocalExecutor(workers)
    )
    try:
        store = open_store(db, conf)
    except InputError:
        executor.close()
        raise
    try:
        try:
            store.start_run(argv, executor.workers, scheduler)
            conditions = [c for n in experiments for c in EXPERIMENTS[n].conditions(quick)]
            adapting = p.pipeline(map, first_seed, quick=quick).adapt.on
            tasks = tasks_of(
                conditions,
                list(range(first_seed, first_seed + seeds)),
                hand_sequences=adapting,
            )
            summary = run_sweep(
                out,
                store,
                tasks,
                pipeline=lambda s: p.pipeline(map, s, quick=quick),
                trial=p.trial_config(quick=quick),
                world=world,
                executor=executor,
                progress=progress,
            )
        finally:
            executor.close()
        if log is not None:
            log(
                f"{summary.tasks} tasks: {summary.skipped} already stored, {summary.ran} run now "
                f"({summary.builds} architectures built)"
            )
        write_outputs(out, store=store, smooth_window=smooth_window)
    finally:
        store.close()
    return summary


# ---- outputs --------------------------------------------------------------------------------


def csv_columns(rows: Sequence[TrialRow]) -> list[str]:
    """``trials.csv``'s columns: experiment, system, seed, condition, level, step, the
    :class:`~twolayer.experiments.trial.TrialMetrics` fields, any other stored metric
    (sorted), task, version."""
    known = [n for n, _ in metric_columns()]
    extra = sorted({k for r in rows for k in r.metrics} - set(known))
    return [
        "experiment",
        "system",
        "seed",
        "condition",
        "level",
        "step",
        *known,
        *extra,
        "task",
        "version",
    ]


def write_csv(rows: Sequence[TrialRow], path: Path) -> Path:
    from twolayer.arch.collect import atomic_output

    cols = csv_columns(rows)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        d: dict[str, Any] = dataclasses.asdict(r)
        d.update(r.metrics)
        w.writerow(["" if d.get(c) is None else d.get(c) for c in cols])
    with atomic_output(path) as tmp:
        tmp.write_text(buf.getvalue())
    return path


def plot_training(rows: Sequence[TrialRow], path: Path) -> Path | None:
    """``train.png``: successes and average steps per training pass (mean and 95 % band
    over seeds). None without data."""
    from matplotlib.figure import Figure

    train = [r for r in rows if r.experiment == "train"]
    if not train:
        return None
    fig = Figure(figsize=(10.0, 3.8), dpi=100)
    for j, (metric, label) in enumerate(
        (("successes", "successes (of the starts)"), ("avg_steps", "average steps to goal"))
    ):
        ax = fig.add_subplot(1, 2, j + 1)
        seeds, y = matrix(train, "train", "rl", "train", metric)
        mean, lo, hi = band(y)
        x = np.arange(1, len(mean) + 1)
        ax.plot(x, mean, "o-", c="C0", lw=1.4, ms=3, label=f"RL ({seeds_label(len(seeds))})")
        ax.fill_between(x, lo, hi, color="C0", alpha=0.2, lw=0)
        ax.set_xlabel("training pass")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("training: the learning curve of the RL modules", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def write_outputs(
    out: str | Path, *, store: Store | None = None, smooth_window: int = 0
) -> list[Path]:
    """``trials.csv``, the figures and ``report.md`` of ``out`` from its database alone."""
    out = Path(out)
    own = store is None
    st = store if store is not None else open_store(out / DB_NAME)
    try:
        rows = st.trials()
        conf = st.configuration() or {}
        tasks = st.tasks()
        runs = st.runs()
    finally:
        if own:
            st.close()
    written = [write_csv(rows, out / "trials.csv")]
    present = {r.experiment for r in rows}
    figures: list[tuple[str, Path]] = []
    claims: list[Claim] = []
    for name, e in EXPERIMENTS.items():
        if name not in present:
            continue
        path = e.plot(rows, out / e.figure, smooth_window)
        if path is not None:
            figures.append((name, path))
        claims.extend(e.claims(rows))
    curve = plot_training(rows, out / "train.png")
    if curve is not None:
        figures.append(("train", curve))
    written += [p for _, p in figures]
    report = out / "report.md"
    from twolayer.arch.collect import atomic_output

    with atomic_output(report) as tmp:
        tmp.write_text(_report(rows, conf, tasks, runs, figures, claims, smooth_window))
    written.append(report)
    return written


def _report(
    rows: Sequence[TrialRow],
    conf: dict[str, Any],
    tasks: list[dict[str, Any]],
    runs: list[dict[str, Any]],
    figures: list[tuple[str, Path]],
    claims: list[Claim],
    smooth_window: int,
) -> str:
    body = conf.get("configuration", {})
    trial = body.get("trial", {})
    lines = [
        "# The paper's experiments: results",
        "",
        f"Written by twolayer {SOFTWARE_VERSION} on "
        f"{datetime.now(UTC).strftime('%Y-%m-%d %H:%M UTC')} from `results.sqlite` alone "
        "(`twolayer report DIR` writes it again).",
        "",
        "## Settings",
        "",
        f"* profile `{conf.get('profile')}`, map `{conf.get('map')}`, "
        f"{'quick' if conf.get('quick') else 'full'} budget; configuration hash "
        f"`{str(conf.get('hash'))[:16]}`",
        f"* a trial: every start state, at most {trial.get('max_ticks')} ticks per attempt, "
        f"{trial.get('max_restarts')} restarts at the same pose; learning on",
        "* seeds per experiment: "
        + ", ".join(
            f"{e} {len({r.seed for r in rows if r.experiment == e})}"
            for e in [*EXPERIMENTS, "train"]
            if any(r.experiment == e for r in rows)
        ),
        "* bands: 95 % percentile bootstrap over seeds; figures "
        + (f"smoothed (moving mean of {smooth_window})" if smooth_window > 1 else "unsmoothed"),
        f"* runs: {len(runs)} ("
        + "; ".join(
            f"{r['started']}, {r['workers']} workers"
            + (f", scheduler {r['scheduler']}" if r["scheduler"] else "")
            for r in runs[-3:]
        )
        + ")",
        "",
        "## The paper's claims against the measurements",
        "",
        "Each verdict is computed from the stored numbers (mean over seeds [95 % band]): "
        "*holds* when the whole band is on the claim's side, *does not hold* when it is "
        "wholly on the other side, *inconclusive* otherwise or with fewer than 2 seeds.",
        "",
        "| claim | where | measured | verdict |",
        "|---|---|---|---|",
    ]
    for c in claims:
        lines.append(f"| {c.claim} | {c.where} | {c.measured} | **{c.verdict.value}** |")
    if not claims:
        lines.append("| (no data for any claim) | | | |")
    lines += ["", "## Figures", ""]
    for name, path in figures:
        lines.append(f"![{name}]({path.name})")
        lines.append("")
    lines += _summary_table(rows)
    lines += _time_table(tasks)
    return "\n".join(lines) + "\n"


def _summary_table(rows: Sequence[TrialRow]) -> list[str]:
    lines = [
        "## Per experiment, condition and system",
        "",
        "Mean over the trials and the seeds [95 % band over seeds].",
        "",
        "| experiment | condition | system | seeds | trials | failures | avg steps | "
        "success rate | localisation | rewards right |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    keys = sorted({(r.experiment, r.condition, r.system) for r in rows})
    for e, c, s in keys:
        sel = [r for r in rows if (r.experiment, r.condition, r.system) == (e, c, s)]
        cells = []
        for metric in (
            "failures",
            "avg_steps",
            "success_rate",
            "localisation_accuracy",
            "reward_accuracy",
        ):
            _, y = matrix(sel, e, s, c, metric)
            cells.append(interval(np.nanmean(y, axis=1)).text())
        n_seeds = len({r.seed for r in sel})
        lines.append(f"| {e} | {c} | {s} | {n_seeds} | {len(sel)} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def _time_table(tasks: list[dict[str, Any]]) -> list[str]:
    lines = [
        "## Where the time went (CPU seconds of the tasks, as stored)",
        "",
        "| part | tasks | CPU s total | CPU s per task | largest |",
        "|---|---|---|---|---|",
    ]
    groups: dict[str, list[float]] = {}
    for t in tasks:
        part = (
            "architecture (collect, plan, train)"
            if t["kind"] == "build"
            else (f"{t['experiment']} {t['system']}")
        )
        groups.setdefault(part, []).append(float(t["cpu_seconds"] or 0.0))
    for part, secs in sorted(groups.items()):
        lines.append(
            f"| {part} | {len(secs)} | {sum(secs):.1f} | {sum(secs) / len(secs):.2f} | "
            f"{max(secs):.1f} |"
        )
    return [*lines, ""]
