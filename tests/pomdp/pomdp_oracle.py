"""An exact value-iteration oracle for two-state POMDPs, independent of the solvers under test.

With two states a belief is one number ``p = b(s1)`` and a PWLC value function is the upper
envelope of lines on ``[0, 1]``, which can be pruned exactly without LPs. Exact value
iteration (incremental pruning of the cross-sums) from the trivial bounds
``R_min / (1 − γ)`` and ``R_max / (1 − γ)`` then brackets ``V*(b0)`` after ``h`` sweeps::

    (H^h L)(b0) ≤ V*(b0) ≤ (H^h U)(b0)

since the Bellman operator ``H`` is monotone and ``V*`` is its fixed point. The point-based
test modules import :func:`exact_bracket` and the models from here; the oracle's own tests are
in test_pointbased_oracle.py.
"""

from __future__ import annotations

import numpy as np

from twolayer.pomdp.model import POMDP


def tiger(accuracy: float = 0.85, discount: float = 0.95) -> POMDP:
    """The Tiger problem: listen −1 (correct with ``accuracy``), open correct +10, wrong −100;
    opening resets the tiger uniformly. Actions: listen, open-left, open-right."""
    half = np.full((2, 2), 0.5)
    T = np.array([np.eye(2), half, half])
    O = np.array([[[accuracy, 1 - accuracy], [1 - accuracy, accuracy]], half, half])
    R = np.array([[-1.0, -1.0], [-100.0, 10.0], [10.0, -100.0]])
    return POMDP(T, O, R, discount, np.array([0.5, 0.5]))


def random_sparse(seed: int, n_s: int, n_a: int, n_z: int, sparse: bool = False) -> POMDP:
    """A random POMDP whose transitions and observations have zeros (entries below 0.05
    dropped): the sparse paths of the point-based kernels; ``sparse`` stores it sparse."""
    rng = np.random.default_rng(seed)
    T = rng.dirichlet(np.full(n_s, 0.3), size=(n_a, n_s))
    T[T < 0.05] = 0.0
    T /= T.sum(axis=2, keepdims=True)
    O = rng.dirichlet(np.full(n_z, 0.5), size=(n_a, n_s))
    O[O < 0.05] = 0.0
    O /= O.sum(axis=2, keepdims=True)
    R = rng.uniform(-3, 3, size=(n_a, n_s))
    model = POMDP(T, O, R, 0.9, rng.dirichlet(np.ones(n_s)))
    return model.to_sparse() if sparse else model


def random_two_state(seed: int, n_actions: int = 3, n_obs: int = 3, discount: float = 0.9) -> POMDP:
    """A random two-state POMDP with an informative observation model."""
    rng = np.random.default_rng(seed)
    T = rng.dirichlet(np.ones(2), size=(n_actions, 2))
    O = rng.dirichlet(np.full(n_obs, 0.5), size=(n_actions, 2))
    R = rng.uniform(-5.0, 5.0, size=(n_actions, 2))
    return POMDP(T, O, R, discount, rng.dirichlet(np.ones(2)))


def prune_1d(vectors: np.ndarray) -> np.ndarray:
    """The vectors (K, 2) that are maximal somewhere on the belief segment, exactly."""
    a = vectors[:, 0]
    slope = vectors[:, 1] - vectors[:, 0]
    order = np.lexsort((-a, slope))
    hull: list[int] = []
    starts: list[float] = []
    for i in order:
        if hull and slope[i] - slope[hull[-1]] <= 1e-13:
            continue
        start = 0.0
        while hull:
            j = hull[-1]
            x = (a[j] - a[i]) / (slope[i] - slope[j])
            if x <= starts[-1]:
                hull.pop()
                starts.pop()
            else:
                start = x
                break
        if start >= 1.0:
            continue
        hull.append(int(i))
        starts.append(start)
    return vectors[hull]


def _breakpoints(hull: np.ndarray) -> np.ndarray:
    """Where consecutive lines of a pruned envelope (slope ascending) cross."""
    a = hull[:, 0]
    slope = hull[:, 1] - hull[:, 0]
    return (a[:-1] - a[1:]) / (slope[1:] - slope[:-1])


def cross_sum_1d(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """The pruned envelope of ``{α + β}`` for two pruned envelopes, in linear size.

    The sum of two PWLC functions is linear between the union of their breakpoints, and on
    each such interval it is the sum of the two lines active there.
    """
    xs = np.unique(np.concatenate([[0.0], _breakpoints(left), _breakpoints(right)]))
    xs = xs[(xs >= 0.0) & (xs < 1.0)]
    mids = (xs + np.append(xs[1:], 1.0)) / 2.0
    at = np.vstack([1.0 - mids, mids])
    pick_l = np.argmax(left @ at, axis=0)
    pick_r = np.argmax(right @ at, axis=0)
    return prune_1d(left[pick_l] + right[pick_r])


def exact_backup(model: POMDP, vectors: np.ndarray) -> np.ndarray:
    """One exact Bellman backup of a two-state PWLC value function (incremental pruning)."""
    T, O, R, g = np.asarray(model.T), np.asarray(model.O), model.R, model.discount
    out = []
    for a in range(model.n_actions):
        total = np.zeros((1, 2))
        for o in range(model.n_observations):
            proj = g * (T[a] @ (O[a][:, o][:, None] * vectors.T)).T
            total = cross_sum_1d(total, prune_1d(proj))
        out.append(total + R[a])
    return prune_1d(np.vstack(out))


def exact_bracket(model: POMDP, sweeps: int) -> tuple[float, float]:
    """``(low, high)`` with ``low ≤ V*(b0) ≤ high`` after ``sweeps`` exact backups."""
    g = model.discount
    low = np.full((1, 2), model.R.min() / (1 - g))
    high = np.full((1, 2), model.R.max() / (1 - g))
    for _ in range(sweeps):
        low = exact_backup(model, low)
        high = exact_backup(model, high)
    b0 = model.start
    return float(np.max(low @ b0)), float(np.max(high @ b0))


TIGER_BRACKET = exact_bracket(tiger(), 320)
"""V*(b0) of tiger.95, bracketed to ~1e-4 by exact value iteration."""

SMALL_PROBLEMS: list[tuple[str, POMDP, tuple[float, float]]] = [
    ("tiger", tiger(), TIGER_BRACKET),
    ("random-0", random_two_state(0), exact_bracket(random_two_state(0), 200)),
    (
        "random-1",
        random_two_state(1, n_actions=2, n_obs=2, discount=0.8),
        exact_bracket(random_two_state(1, n_actions=2, n_obs=2, discount=0.8), 120),
    ),
]
"""(name, model, bracket of V*(b0)) for the bound tests of the other modules."""
