"""Reinforcement learning for the low level: tabular Q-learning over discretised IR readings.

:mod:`twolayer.rl.qlearning` holds the learner (configuration, tables, compiled ε-greedy
choice and update); :mod:`twolayer.rl.discretise` maps the 8 IR readings to a table row
(compiled); :mod:`twolayer.rl.reference` holds the NumPy forms of the three kernels.
"""

from twolayer.sim import _kernel_cache as _kernel_cache  # before any kernel is defined

# isort: split
from twolayer.rl.discretise import discretise_nb, n_rows
from twolayer.rl.qlearning import N_MODULES, QConfig, QTables, choose_nb, q_update_nb
from twolayer.rl.reference import choose, discretise, q_update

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
