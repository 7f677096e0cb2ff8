"""Seed validation shared by every entry point that takes a seed.

Seeds are integers in ``[0, 2**63)`` everywhere: the gymnasium envs
(``reset(seed=...)``, the vector env's ``seed + i``), the evaluation, the
benchmarks, the CLI (``--seed``) and the Rust core's entry points. A seed
outside the range is a :class:`~tightpack.errors.ConfigError` (a
``ValueError``) naming the argument and the range; it is never reduced
silently (``2**70`` used to give seed 0's episode).
"""

from __future__ import annotations

import numbers
from typing import Any

from tightpack.errors import ConfigError

__all__ = ["SEED_BOUND", "check_seed"]

#: Seeds lie in ``[0, SEED_BOUND)``.
SEED_BOUND: int = 2**63


def check_seed(seed: Any, name: str = "seed", count: int = 1, bound: int = SEED_BOUND) -> int:
    """``seed`` as an ``int``, checked: an integer (``int`` or a numpy
    integer, not a ``bool``) such that the ``count`` seeds ``seed .. seed +
    count - 1`` (the episodes or environments that use ``seed + k``) all
    lie in ``[0, bound)``. Raises :class:`ConfigError` naming ``name`` and
    the allowed range otherwise."""
    shown = "2**63" if bound == SEED_BOUND else f"2**{bound.bit_length() - 1}" if bound & (bound - 1) == 0 else str(bound)
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise ConfigError(f"{name} must be an integer in [0, {shown}), got {seed!r}")
    s = int(seed)
    n = max(1, int(count))
    if s < 0 or s + n - 1 >= bound:
        if n > 1:
            raise ConfigError(
                f"{name} = {s} is out of range: allowed [0, {shown} - {n}] "
                f"(its {n} seeds {name} .. {name} + {n - 1} must all be in [0, {shown}))"
            )
        raise ConfigError(f"{name} = {s} is out of range: allowed integers in [0, {shown}) (0 .. {bound - 1})")
    return s
