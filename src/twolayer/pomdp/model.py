"""The tabular POMDP model: a frozen value, validated once at construction.

Axis order (fixed throughout :mod:`twolayer.pomdp`)::

    T[a][s, s']  = P(s' | s, a)          one (S, S) matrix per action
    O[a][s', o]  = P(o | s', a)          one (S, Z) matrix per action
    R[a, s]      = E[r | s, a]            (A, S), expected immediate reward
    start[s]     = b0(s)                  (S,)

A *dense* model stores ``T`` as an ``(A, S, S)`` and ``O`` as an ``(A, S, Z)`` float64 array; a
*sparse* model stores each as a tuple of ``A`` :class:`scipy.sparse.csr_array`. ``T[a]`` and
``O[a]`` index both the same way. Rewards are always reward-maximising: a file with
``values: cost`` is negated by the reader (documented there).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeAlias

import numpy as np

from twolayer.errors import InputError

if TYPE_CHECKING:
    import scipy.sparse as sp

__all__ = ["POMDP", "ROW_TOLERANCE", "Matrix", "ModelError"]

Matrix: TypeAlias = "np.ndarray | sp.csr_array"
"""One action's transition or observation matrix, dense or sparse."""


def _issparse(m: Any) -> bool:
    """``scipy.sparse.issparse(m)``, without importing scipy: a dense model never needs it,
    and nothing can be sparse before scipy.sparse is loaded."""
    module = sys.modules.get("scipy.sparse")
    return module is not None and bool(module.issparse(m))


ROW_TOLERANCE = 1e-5
"""How far a probability row may sum from 1 and still be valid."""

_DENSE_LIMIT = 2_000
"""Models with more states than this are kept sparse by :meth:`POMDP.from_arrays`."""


class ModelError(InputError):
    """The arrays do not form a valid POMDP; the message names the offending row."""


def _as_stack(matrices: Any, n_rows: int, n_cols: int, what: str) -> np.ndarray | tuple:
    if isinstance(matrices, np.ndarray):
        arr = np.asarray(matrices, dtype=np.float64)
        if arr.ndim != 3 or arr.shape[1:] != (n_rows, n_cols):
            raise ModelError(f"{what} has shape {arr.shape}, expected (A, {n_rows}, {n_cols})")
        return arr
    import scipy.sparse as sp

    out = []
    for m in matrices:
        if sp.issparse(m):
            m = sp.csr_array(m, dtype=np.float64)
            m.sum_duplicates()
            m.eliminate_zeros()
        else:
            m = sp.csr_array(np.asarray(m, dtype=np.float64))
        if m.shape != (n_rows, n_cols):
            raise ModelError(f"{what} matrix has shape {m.shape}, expected ({n_rows}, {n_cols})")
        out.append(m)
    return tuple(out)


def _check_rows(stack: np.ndarray | tuple, what: str, row_name: str) -> None:
    for a in range(len(stack)):
        m = stack[a]
        data = m.data if _issparse(m) else m
        if not np.all(np.isfinite(data)):
            raise ModelError(f"{what}[{a}] contains NaN or infinity")
        if np.any(data < 0.0):
            bad = np.argwhere(m.toarray() < 0.0 if _issparse(m) else m < 0.0)[0]
            raise ModelError(f"{what}[action {a}, {row_name} {bad[0]}] has a negative entry")
        sums = np.asarray(m.sum(axis=1)).ravel()
        off = np.flatnonzero(np.abs(sums - 1.0) > ROW_TOLERANCE)
        if off.size:
            r = int(off[0])
            raise ModelError(
                f"{what}[action {a}, {row_name} {r}] sums to {sums[r]:.9g}, not 1"
                + (f" (and {off.size - 1} more rows)" if off.size > 1 else "")
            )


@dataclass(frozen=True, eq=False)
class POMDP:
    """A finite POMDP with the axis order of the module docstring.

    Construct it directly (arrays are validated and made read-only) or through
    :meth:`from_arrays`. Names default to ``s0, s1, ...``.
    """

    T: np.ndarray | tuple[sp.csr_array, ...]
    """Transitions, ``T[a][s, s']``: (A, S, S) or A sparse (S, S)."""
    O: np.ndarray | tuple[sp.csr_array, ...]
    """Observations, ``O[a][s', o]``: (A, S, Z) or A sparse (S, Z)."""
    R: np.ndarray
    """Expected immediate reward ``R[a, s]``: (A, S)."""
    discount: float
    """Discount factor per decision step, in (0, 1]."""
    start: np.ndarray
    """Start belief, (S,)."""
    states: tuple[str, ...] = ()
    actions: tuple[str, ...] = ()
    observations: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        R = np.array(self.R, dtype=np.float64)
        if R.ndim != 2:
            raise ModelError(f"R has shape {R.shape}, expected (A, S)")
        n_a, n_s = R.shape
        if len(self.T) != n_a or len(self.O) != n_a:
            raise ModelError(f"T has {len(self.T)} and O has {len(self.O)} actions, R has {n_a}")
        first_o = self.O[0]
        n_z = first_o.shape[-1]
        T = _as_stack(self.T, n_s, n_s, "T")
        O = _as_stack(self.O, n_s, n_z, "O")
        if type(T) is not type(O):
            # Mixed storage: make both sparse.
            T = _as_stack(list(T), n_s, n_s, "T")
            O = _as_stack(list(O), n_s, n_z, "O")
        if not np.all(np.isfinite(R)):
            raise ModelError("R contains NaN or infinity")
        _check_rows(T, "T", "state")
        _check_rows(O, "O", "next state")
        start = np.array(self.start, dtype=np.float64).ravel()
        if start.shape != (n_s,):
            raise ModelError(f"start belief has {start.size} entries, expected {n_s}")
        if np.any(start < 0) or abs(start.sum() - 1.0) > ROW_TOLERANCE:
            raise ModelError(f"start belief sums to {start.sum():.9g}, not 1")
        discount = float(self.discount)
        if not 0.0 < discount <= 1.0:
            raise ModelError(f"discount {discount} is not in (0, 1]")
        names = {}
        for attr, n, prefix in (
            ("states", n_s, "s"),
            ("actions", n_a, "a"),
            ("observations", n_z, "o"),
        ):
            given = tuple(str(x) for x in getattr(self, attr))
            if not given:
                given = tuple(f"{prefix}{i}" for i in range(n))
            if len(given) != n:
                raise ModelError(f"{len(given)} {attr} names for {n} {attr}")
            if len(set(given)) != n:
                raise ModelError(f"{attr} names are not unique")
            names[attr] = given
        for arr in (R, start, T, O):
            if isinstance(arr, np.ndarray):
                arr.flags.writeable = False
        object.__setattr__(self, "T", T)
        object.__setattr__(self, "O", O)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "discount", discount)
        for attr, value in names.items():
            object.__setattr__(self, attr, value)

    # ---- sizes --------------------------------------------------------------------------
    @property
    def n_states(self) -> int:
        return int(self.R.shape[1])

    @property
    def n_actions(self) -> int:
        return int(self.R.shape[0])

    @property
    def n_observations(self) -> int:
        return int(self.O[0].shape[1])

    @property
    def is_sparse(self) -> bool:
        return not isinstance(self.T, np.ndarray)

    # ---- conversions --------------------------------------------------------------------
    @classmethod
    def from_arrays(
        cls,
        T: Any,
        O: Any,
        R: Any,
        discount: float,
        start: Any = None,
        *,
        states: tuple[str, ...] = (),
        actions: tuple[str, ...] = (),
        observations: tuple[str, ...] = (),
        sparse: bool | None = None,
    ) -> POMDP:
        """Build a model, choosing dense or sparse storage (``sparse=None``: by size)."""
        R = np.asarray(R, dtype=np.float64)
        n_s = R.shape[1]
        if start is None:
            start = np.full(n_s, 1.0 / n_s)
        model = cls(T, O, R, discount, start, states, actions, observations)
        if sparse is None:
            sparse = n_s > _DENSE_LIMIT
        return model.to_sparse() if sparse else model.to_dense()

    def to_dense(self) -> POMDP:
        """This model with ``(A, S, S)`` and ``(A, S, Z)`` arrays."""
        if not self.is_sparse:
            return self
        T = np.stack([m.toarray() for m in self.T])
        O = np.stack([m.toarray() for m in self.O])
        return self.replace(T=T, O=O)

    def to_sparse(self) -> POMDP:
        """This model with per-action CSR matrices."""
        if self.is_sparse:
            return self
        import scipy.sparse as sp

        T = tuple(sp.csr_array(m) for m in self.T)
        O = tuple(sp.csr_array(m) for m in self.O)
        return self.replace(T=T, O=O)

    def replace(self, **changes: Any) -> POMDP:
        """A copy with some fields changed (validated again)."""
        fields: dict[str, Any] = {
            "T": self.T,
            "O": self.O,
            "R": self.R,
            "discount": self.discount,
            "start": self.start,
            "states": self.states,
            "actions": self.actions,
            "observations": self.observations,
        }
        fields.update(changes)
        return POMDP(**fields)

    # ---- comparison ---------------------------------------------------------------------
    def allclose(self, other: POMDP, *, atol: float = 0.0, rtol: float = 0.0) -> bool:
        """Same sizes, names, discount and arrays (within the given tolerances)."""
        if (
            self.R.shape != other.R.shape
            or self.n_observations != other.n_observations
            or self.states != other.states
            or self.actions != other.actions
            or self.observations != other.observations
        ):
            return False
        if not np.isclose(self.discount, other.discount, atol=atol, rtol=rtol):
            return False
        if not np.allclose(self.R, other.R, atol=atol, rtol=rtol):
            return False
        if not np.allclose(self.start, other.start, atol=atol, rtol=rtol):
            return False
        for mine, theirs in ((self.T, other.T), (self.O, other.O)):
            for a in range(self.n_actions):
                x = mine[a].toarray() if _issparse(mine[a]) else np.asarray(mine[a])
                y = theirs[a].toarray() if _issparse(theirs[a]) else np.asarray(theirs[a])
                if not np.allclose(x, y, atol=atol, rtol=rtol):
                    return False
        return True

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, POMDP):
            return NotImplemented
        return self.allclose(other)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        kind = "sparse" if self.is_sparse else "dense"
        return (
            f"POMDP(states={self.n_states}, actions={self.n_actions}, "
            f"observations={self.n_observations}, discount={self.discount}, {kind})"
        )
