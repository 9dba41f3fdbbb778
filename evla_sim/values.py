"""The one check of a plain number argument (an env kwarg, a plan field, a command-line value):
finite, real, not a bool, and > 0 or >= 0, with an error that names the argument and the value.
Every layer's number arguments go through it, so a lux level is judged the same way by the env,
the recording plan and ``evla-bench``. :func:`is_integer` and :func:`is_finite_real` are the
predicates under it, for checks whose messages say more (a range, a list)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def is_integer(value: Any) -> bool:
    """An integer, Python or numpy, and not a bool."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def is_finite_real(value: Any) -> bool:
    """A finite real number, Python or numpy, and not a bool."""
    return (
        not isinstance(value, (bool, np.bool_))
        and isinstance(value, (int, float, np.integer, np.floating))
        and math.isfinite(value)
    )


def finite_number(name: str, value: Any, *, positive: bool) -> float:
    """``value`` as a float if it is a finite real number (Python or numpy, not a bool), > 0
    (``positive``) or >= 0; else ValueError naming ``name`` and ``value``."""
    if not (is_finite_real(value) and (value > 0 if positive else value >= 0)):
        raise ValueError(f"{name} must be a finite number {'>' if positive else '>='} 0; got {value!r}")
    return float(value)
