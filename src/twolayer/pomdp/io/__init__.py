"""Reading and writing POMDP models and policies.

* ``.POMDP`` (Cassandra's text format, plain or ``.gz``): :func:`read_pomdp`,
  :func:`parse_pomdp`, :func:`write_pomdp`, :func:`format_pomdp`.
* ``.npz`` (the model's arrays, dense or sparse): :func:`save_npz`, :func:`load_npz`;
  :func:`read_pomdp` reads these too.
* ``.alpha`` and ``.pg`` (pomdp-solve's policy files): :func:`read_alpha`,
  :func:`write_alpha`, :func:`read_pg` (a ``.pg`` has no vectors: alone it gives
  :class:`PGNodes`, with the ``.alpha`` policy a :class:`~twolayer.pomdp.PolicyGraph`),
  :func:`write_pg`.
* ``.policy`` (APPL's XML, pomdpsol's output): :func:`read_appl_policy`,
  :func:`write_appl_policy`; a policy ``.npz``: :func:`save_policy_npz`,
  :func:`load_policy_npz`; any of the three by suffix: :func:`read_policy`,
  :func:`write_policy` (which refuse a ``.pg``: it is no policy on its own).
"""

from twolayer.pomdp.io.alpha import (
    PGFormatError,
    PGNodes,
    read_alpha,
    read_pg,
    write_alpha,
    write_pg,
)
from twolayer.pomdp.io.appl import read_appl_policy, write_appl_policy
from twolayer.pomdp.io.cassandra import (
    NormalisedRow,
    POMDPFormatError,
    ProbabilityNormalisedWarning,
    format_pomdp,
    parse_pomdp,
    read_pomdp,
    write_pomdp,
)
from twolayer.pomdp.io.npz import load_npz, load_policy_npz, save_npz, save_policy_npz
from twolayer.pomdp.io.policies import (
    POLICY_SUFFIXES,
    default_policy_suffix,
    policy_suffix,
    read_policy,
    write_policy,
)

__all__ = [
    "POLICY_SUFFIXES",
    "NormalisedRow",
    "PGFormatError",
    "PGNodes",
    "POMDPFormatError",
    "ProbabilityNormalisedWarning",
    "default_policy_suffix",
    "format_pomdp",
    "load_npz",
    "load_policy_npz",
    "parse_pomdp",
    "policy_suffix",
    "read_alpha",
    "read_appl_policy",
    "read_pg",
    "read_policy",
    "read_pomdp",
    "save_npz",
    "save_policy_npz",
    "write_alpha",
    "write_appl_policy",
    "write_pg",
    "write_policy",
    "write_pomdp",
]
