"""twolayer.experiments: trials of the two-layer controller, the paper's experiments and
their reports.

:mod:`~twolayer.experiments.trial` runs a trial (every start state once) or a sequence of
trials (learning carried over) and computes the paper's metrics;
:mod:`~twolayer.experiments.report` prints the RL vs hand-coded table, draws episodes and
runs the whole pipeline (:func:`run_pipeline`). The paper's §5 as sweeps:
:mod:`~twolayer.experiments.fig3`, :mod:`~twolayer.experiments.fig4` and
:mod:`~twolayer.experiments.beyond` declare the experiments (with their claims and figures),
:mod:`~twolayer.experiments.sweep` their tasks, :mod:`~twolayer.experiments.engine` runs them
(joblib or Dask) into the :mod:`~twolayer.experiments.store`, and
:mod:`~twolayer.experiments.reproduce` is ``twolayer reproduce`` and ``twolayer report``.
"""

from twolayer.experiments.profiles import PROFILES, Profile, get_profile, register_profile
from twolayer.experiments.report import format_table, run_pipeline
from twolayer.experiments.reproduce import EXPERIMENTS, GROUPS, reproduce, write_outputs
from twolayer.experiments.sweep import Condition, Step, Task, tasks_of
from twolayer.experiments.trial import (
    TrialConfig,
    TrialMetrics,
    TrialResult,
    evaluate_stage,
    run_sequence,
    run_trial,
)

__all__ = [
    "EXPERIMENTS",
    "GROUPS",
    "PROFILES",
    "Condition",
    "Profile",
    "Step",
    "Task",
    "TrialConfig",
    "TrialMetrics",
    "TrialResult",
    "evaluate_stage",
    "format_table",
    "get_profile",
    "register_profile",
    "reproduce",
    "run_pipeline",
    "run_sequence",
    "run_trial",
    "tasks_of",
    "write_outputs",
]
