"""Reinforcement learning for the low level: tabular Q-learning over discretised IR readings.

:mod:`twolayer.rl.qlearning` holds the learner (configuration, tables, ε-greedy choice and the
update, compiled and as a NumPy reference); :mod:`twolayer.rl.discretise` maps the 8 IR
readings to a table row.
"""

from twolayer.sim import _kernel_cache as _kernel_cache  # before any kernel is defined

# isort: split
from twolayer.rl.discretise import discretise, discretise_nb, n_rows
from twolayer.rl.qlearning import (
    N_MODULES,
    QConfig,
    QTables,
    choose,
    choose_nb,
    q_update,
    q_update_nb,
)

__all__ = [
    "N_MODULES",
    "QConfig",
    "QTables",
    "choose",
    "choose_nb",
    "discretise",
    "discretise_nb",
    "n_rows",
    "q_update",
    "q_update_nb",
]
