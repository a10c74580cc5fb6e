"""Policies: alpha vectors and policy graphs (finite-state controllers).

An :class:`AlphaVectorPolicy` is the piecewise-linear convex value function
``V(b) = max_k alpha_k . b`` with an action per vector. A :class:`PolicyGraph` adds, per node
(= vector) and observation, the node to move to; exact solvers that keep the one-step
look-ahead choices produce one, and pomdp-solve writes the same thing as a ``.pg`` file.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from twolayer.errors import InputError
from twolayer.pomdp.belief import update
from twolayer.pomdp.model import POMDP

__all__ = ["AlphaVectorPolicy", "Policy", "PolicyGraph"]


class Policy(Protocol):
    """Anything that picks an action for a belief."""

    def action(self, belief: np.ndarray) -> int: ...


@dataclass(frozen=True, eq=False)
class AlphaVectorPolicy:
    """``vectors`` (K, S) with ``actions`` (K,): ``V(b) = max_k vectors[k] . b``.

    The arrays are copied and made read-only, except a (K, S) float64 contiguous ``vectors``
    (C or Fortran order) that is read-only already, which is kept as it is (a large solver's
    output is not held twice).
    """

    vectors: np.ndarray
    actions: np.ndarray

    def __post_init__(self) -> None:
        v = self.vectors
        if not (
            isinstance(v, np.ndarray)
            and v.dtype == np.float64
            and v.ndim == 2
            and (v.flags.c_contiguous or v.flags.f_contiguous)
            and not v.flags.writeable
        ):
            v = np.array(v, dtype=np.float64, ndmin=2)
        a = np.array(self.actions, dtype=np.int64).ravel()
        if v.ndim != 2 or v.shape[0] != a.shape[0]:
            raise InputError(f"{v.shape[0]} alpha vectors but {a.shape[0]} actions")
        if v.shape[0] == 0:
            raise InputError("a policy needs at least one alpha vector")
        if not np.all(np.isfinite(v)):
            raise InputError("alpha vectors contain NaN or infinity")
        v.flags.writeable = False
        a.flags.writeable = False
        object.__setattr__(self, "vectors", v)
        object.__setattr__(self, "actions", a)

    def __len__(self) -> int:
        return int(self.vectors.shape[0])

    @property
    def n_states(self) -> int:
        return int(self.vectors.shape[1])

    def best(self, belief: np.ndarray) -> int:
        """Index of the vector that is maximal at ``belief`` (lowest index on ties)."""
        return int(np.argmax(self.vectors @ np.asarray(belief)))

    def value(self, belief: np.ndarray) -> float:
        return float(np.max(self.vectors @ np.asarray(belief)))

    def action(self, belief: np.ndarray) -> int:
        return int(self.actions[self.best(belief)])


@dataclass(frozen=True, eq=False)
class PolicyGraph:
    """A finite-state controller: node ``k`` does ``policy.actions[k]`` and, on observation
    ``o``, moves to ``successors[k, o]`` (``-1`` where the observation is impossible or the
    horizon ends)."""

    policy: AlphaVectorPolicy
    successors: np.ndarray
    """(K, Z) int64."""

    def __post_init__(self) -> None:
        succ = np.array(self.successors, dtype=np.int64, ndmin=2)
        if succ.shape[0] != len(self.policy):
            raise InputError(f"{succ.shape[0]} graph nodes but {len(self.policy)} vectors")
        if np.any(succ >= len(self.policy)) or np.any(succ < -1):
            raise InputError("policy graph successor out of range")
        succ.flags.writeable = False
        object.__setattr__(self, "successors", succ)

    def start_node(self, belief: np.ndarray) -> int:
        return self.policy.best(belief)

    def next_node(self, node: int, observation: int) -> int:
        return int(self.successors[node, observation])

    def run(
        self, model: POMDP, belief: np.ndarray, observations: list[int]
    ) -> list[tuple[int, int]]:
        """(node, action) at each step when following the graph on the given observations."""
        node = self.start_node(belief)
        out = []
        for o in observations:
            a = int(self.policy.actions[node])
            out.append((node, a))
            belief = update(model, belief, a, o, on_impossible="predict")
            nxt = self.next_node(node, o)
            node = nxt if nxt >= 0 else self.policy.best(belief)
        return out
