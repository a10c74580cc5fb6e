"""Tabular Q-learning (Watkins & Dayan, 1992) for the three low-level behaviours.

All modules share one implementation and one action set (wheel-speed pairs); each has its
own table. With the active module m, its state s (a row of :mod:`twolayer.rl.discretise`),
its action a, the reward r of the tick and the next state s', one step is

    Q_m[s, a] ← Q_m[s, a] + α · (r + γ · max_b Q_m[s', b] − Q_m[s, a]),

with the bootstrap term dropped when ``terminal_on_reward`` is set and r ≠ 0 (a reward ends
the module's task: the abstract state changed, so γ per tick makes fast transitions worth
more). Exploration is ε-greedy from one uniform draw u per choice: u < ε picks action
``⌊u/ε · n_actions⌋``, otherwise the greedy action (the lowest index among equal values).

The compiled scalar kernels (``*_nb``) are what the controller loop calls; their NumPy
references (the names without the suffix) are in :mod:`twolayer.rl.reference`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

from twolayer.errors import InputError, read_npz
from twolayer.rl.discretise import check_edges, n_rows
from twolayer.sim._compiled import entry

__all__ = [
    "N_MODULES",
    "QConfig",
    "QTables",
    "choose_nb",
    "is_greedy_nb",
    "q_trace_update_nb",
    "q_update_nb",
]

TRACE_SIZE = 64
"""Most (state, action) pairs an eligibility trace holds; older pairs beyond it are dropped."""
TRACE_FLOOR = 1e-3
"""Trace entries whose eligibility falls below this are dropped."""

N_MODULES = 3
"""One table per POMDP action: forward, turn left, turn right."""

_SPEED_MAX = 10


@dataclass(frozen=True)
class QConfig:
    """The learner's configuration."""

    actions: tuple[tuple[int, int], ...] = ((8, 8), (5, 8), (8, 5), (-4, 4), (4, -4), (-6, -6))
    """The shared action set: (left, right) wheel commands [speed units, −10..10]: forward,
    two gentle curves, two spins and a reverse (without it a module facing a wall can only
    spin, and two rows whose greedy spins point opposite ways trap it: docs/notes)."""
    alpha: float = 0.05
    """Learning rate, in (0, 1]."""
    gamma: float = 0.99
    """Discount per tick, in [0, 1]."""
    epsilon: float = 0.01
    """Exploration probability of the ε-greedy choice, in [0, 1] (with the consistent
    operator 0.02 measured better than 0.05, docs/notes/2026-12-18-consistent-operator.md,
    and 0.01 better than 0.02, docs/notes/2026-12-25-hedging-turns.md)."""
    bins: tuple[float, ...] = (300.0,)
    """Ascending edges of the per-sensor levels [raw IR units] (see
    :mod:`twolayer.rl.discretise`); ``(len(bins) + 1) ** 8`` table rows. The default's one
    edge says whether a wall is within about 32 mm of the sensor (at 32–40 mm the noisy
    reading crosses it at times; docs/simulator.md's wall curve), 256 rows: over 15 seeds
    it learned faster and drove better than the three levels of (150, 600), and it still
    sees walls at Fig. 3's 50 % impairment, which an edge at 600 does not
    (docs/notes/2026-12-25-rl-state.md)."""
    q_init: float = 0.0
    """Initial value of every entry [reward units]."""
    terminal_on_reward: bool = True
    """Whether a non-zero reward ends the module's episode (no bootstrap on that update)."""
    trace_decay: float = 0.95
    """λ of the eligibility traces, in [0, 1): each update also moves the module's earlier
    (state, action) pairs of its current task by α · δ · (γλ)^age (Watkins's Q(λ),
    Sutton & Barto 2018 §12.10; the one-step rule at 0). The trace ends on a planner reward,
    when the module is left and after an exploratory (non-greedy) action."""
    step_cost: float = 0.03
    """The learner's reward on every tick without a planner reward is −step_cost [reward
    units] (≥ 0): a module that makes no transition loses value, so ε-greedy moves on."""
    consistent: bool = True
    """Whether a step that stays in its table row bootstraps from the action taken rather
    than the row's best (the consistent Bellman operator, Bellemare et al. 2016, "Increasing
    the action gap"): one row holds many ticks of one situation (open space above all), and
    the standard operator there values an action by one tick of it, so the actions' values
    come out nearly equal (docs/learning.md)."""

    def __post_init__(self) -> None:
        acts = tuple((int(a), int(b)) for a, b in self.actions)
        if not acts:
            raise InputError("QConfig.actions must hold at least one (left, right) pair")
        for left, right in acts:
            if not (-_SPEED_MAX <= left <= _SPEED_MAX and -_SPEED_MAX <= right <= _SPEED_MAX):
                raise InputError(
                    f"QConfig.actions: wheel commands must be in −10..10, got ({left}, {right})"
                )
        object.__setattr__(self, "actions", acts)
        if not 0.0 < self.alpha <= 1.0:
            raise InputError(f"QConfig.alpha must be in (0, 1], got {self.alpha}")
        if not 0.0 <= self.gamma <= 1.0:
            raise InputError(f"QConfig.gamma must be in [0, 1], got {self.gamma}")
        if not 0.0 <= self.epsilon <= 1.0:
            raise InputError(f"QConfig.epsilon must be in [0, 1], got {self.epsilon}")
        object.__setattr__(self, "bins", tuple(float(b) for b in check_edges(self.bins)))
        if not math.isfinite(self.q_init):
            raise InputError(f"QConfig.q_init must be finite, got {self.q_init}")
        if not 0.0 <= self.trace_decay < 1.0:
            raise InputError(f"QConfig.trace_decay must be in [0, 1), got {self.trace_decay}")
        if not (math.isfinite(self.step_cost) and self.step_cost >= 0.0):
            raise InputError(f"QConfig.step_cost must be >= 0, got {self.step_cost}")

    @property
    def n_actions(self) -> int:
        """Size of the action set."""
        return len(self.actions)

    @property
    def n_rows(self) -> int:
        """Rows of each table (discretised IR states)."""
        return n_rows(self.bins)

    def action_array(self) -> np.ndarray:
        """The action set as int64 (n_actions, 2): (left, right) [speed units]."""
        return np.array(self.actions, dtype=np.int64).reshape(-1, 2)

    def edge_array(self) -> np.ndarray:
        """The bin edges as float64 (E,)."""
        return np.array(self.bins, dtype=float)


@dataclass(eq=False)
class QTables:
    """The three modules' Q-tables, updated in place by the controller loop."""

    q: np.ndarray
    """float64, C-contiguous, (3, n_rows, n_actions) [module, IR state, action]: module 0 =
    forward, 1 = turn left, 2 = turn right [reward units]."""
    config: QConfig = field(default_factory=QConfig)
    """The configuration the tables belong to."""

    def __post_init__(self) -> None:
        shape = (N_MODULES, self.config.n_rows, self.config.n_actions)
        q = np.asarray(self.q)
        if q.shape != shape:
            raise InputError(f"Q-tables must have shape {shape}, got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise InputError("Q-tables hold a value that is not finite")
        self.q = np.ascontiguousarray(q, dtype=np.float64)

    @classmethod
    def initial(cls, config: QConfig | None = None) -> QTables:
        """Fresh tables: ``q_init`` everywhere (no action preferred)."""
        config = QConfig() if config is None else config
        return cls(np.full((N_MODULES, config.n_rows, config.n_actions), config.q_init), config)

    def table(self, module: int) -> np.ndarray:
        """Module ``module``'s table, a view of shape (n_rows, n_actions)."""
        return self.q[module]

    def copy(self) -> QTables:
        """An independent copy."""
        return QTables(self.q.copy(), self.config)

    def save(self, path: str | Path) -> None:
        """Writes the tables and their configuration to a ``.npz`` file."""
        c = self.config
        np.savez_compressed(
            Path(path),
            q=self.q,
            actions=c.action_array(),
            bins=c.edge_array(),
            alpha=c.alpha,
            gamma=c.gamma,
            epsilon=c.epsilon,
            q_init=c.q_init,
            terminal_on_reward=c.terminal_on_reward,
            step_cost=c.step_cost,
            trace_decay=c.trace_decay,
            consistent=c.consistent,
        )

    @classmethod
    def load(cls, path: str | Path) -> QTables:
        """Reads tables written by :meth:`save`.

        Raises:
            InputError: the file is missing, not an ``.npz`` archive, lacks a key or holds
                tables that do not fit their configuration (the message names the file).
        """
        p = Path(path)
        keys: tuple[str, ...] = ("actions", "alpha", "gamma", "epsilon", "bins", "q_init")
        keys += ("terminal_on_reward", "step_cost", "trace_decay")
        keys += ("q",)
        try:
            data = read_npz(p, "a Q-table archive", keys)
        except FileNotFoundError:
            raise InputError("no such Q-table file", path=str(p)) from None
        try:
            config = QConfig(
                actions=tuple((int(row[0]), int(row[1])) for row in data["actions"]),
                alpha=float(data["alpha"]),
                gamma=float(data["gamma"]),
                epsilon=float(data["epsilon"]),
                bins=tuple(float(b) for b in data["bins"]),
                q_init=float(data["q_init"]),
                terminal_on_reward=bool(data["terminal_on_reward"]),
                step_cost=float(data["step_cost"]),
                trace_decay=float(data["trace_decay"]),
                consistent=bool(data["consistent"]) if "consistent" in data else False,
            )
            q = np.array(data["q"], dtype=np.float64)
        except InputError as e:
            raise InputError(e.message, path=str(p)) from None
        except (TypeError, ValueError, IndexError):
            raise InputError(
                "not a Q-table archive: arrays of the wrong type", path=str(p)
            ) from None
        try:
            return cls(q, config)
        except InputError as e:
            raise InputError(e.message, path=str(p)) from None


@njit(cache=True, inline="always")
def _row_max(row: np.ndarray) -> float:
    """The largest value of a table row (n_actions,)."""
    best = row[0]
    for b in range(1, row.shape[0]):
        best = max(best, row[b])
    return best


@njit(cache=True)
def choose_nb(row: np.ndarray, u: float, epsilon: float) -> int:
    """ε-greedy action of a table row (n_actions,) from one uniform draw u ∈ [0, 1)."""
    n = row.shape[0]
    if u < epsilon:
        a = int(u / epsilon * n)
        return a if a < n else n - 1
    best = 0
    for a in range(1, n):
        if row[a] > row[best]:
            best = a
    return best


@njit(cache=True)
def q_update_nb(
    table: np.ndarray,
    s: int,
    a: int,
    reward: float,
    s_next: int,
    alpha: float,
    gamma: float,
    terminal: bool,
) -> float:
    """One Q-learning step on ``table`` (n_rows, n_actions) in place; returns the TD error."""
    target = reward if terminal else reward + gamma * _row_max(table[s_next])
    delta = target - table[s, a]
    table[s, a] += alpha * delta
    return delta


@njit(cache=True)
def is_greedy_nb(row: np.ndarray, a: int) -> bool:
    """Whether action ``a`` has the largest value of the table row (n_actions,)."""
    return row[a] >= _row_max(row)


@njit(cache=True)
def q_trace_update_nb(
    table: np.ndarray,
    s: int,
    a: int,
    reward: float,
    s_next: int,
    alpha: float,
    gamma: float,
    lam: float,
    terminal: bool,
    consistent: bool,
    tr_s: np.ndarray,
    tr_a: np.ndarray,
    tr_e: np.ndarray,
    tr_n: np.ndarray,
) -> float:
    """One Q(λ) step on ``table`` (n_rows, n_actions) in place, with a replacing trace held
    sparsely: ``tr_s``, ``tr_a`` (TRACE_SIZE,) int64 and ``tr_e`` (TRACE_SIZE,) the pairs and
    their eligibilities, ``tr_n`` (1,) int64 how many are live. (s, a) gets eligibility 1,
    every live pair moves by α·δ·e, then e ← γλ·e; pairs below TRACE_FLOOR are dropped, and
    all of them on a terminal step. With ``consistent`` a step that stays in its row
    (``s_next == s``) bootstraps from ``table[s, a]`` instead of the row's best. Returns the
    TD error δ."""
    if terminal:
        target = reward
    elif consistent and s_next == s:
        target = reward + gamma * table[s, a]
    else:
        target = reward + gamma * _row_max(table[s_next])
    delta = target - table[s, a]
    n = tr_n[0]
    found = -1
    for i in range(n):
        if tr_s[i] == s and tr_a[i] == a:
            found = i
            break
    if found >= 0:
        tr_e[found] = 1.0
    else:
        if n == tr_s.shape[0]:  # full: drop the oldest (entry 0)
            for i in range(1, n):
                tr_s[i - 1] = tr_s[i]
                tr_a[i - 1] = tr_a[i]
                tr_e[i - 1] = tr_e[i]
            n -= 1
        tr_s[n] = s
        tr_a[n] = a
        tr_e[n] = 1.0
        n += 1
    decay = gamma * lam
    kept = 0
    for i in range(n):
        table[tr_s[i], tr_a[i]] += alpha * delta * tr_e[i]
        e = tr_e[i] * decay
        if e >= TRACE_FLOOR and not terminal:
            tr_s[kept] = tr_s[i]
            tr_a[kept] = tr_a[i]
            tr_e[kept] = e
            kept += 1
    tr_n[0] = kept
    return delta


# The Python callers of these kernels call them through their entries (numba's dispatcher, or
# the module compiled ahead of time by `twolayer compile`: twolayer/sim/_compiled.py).
choose_nb_entry = entry(choose_nb)
