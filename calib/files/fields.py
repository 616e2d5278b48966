"""Field checks of the frozen configuration types of calib, mjcf and bench (one place).

Each raises calib.errors.InputError naming `Owner.field`, the rule and the value.
"""

from __future__ import annotations

import math
from typing import TypeGuard

from calib.errors import InputError


def _finite(value: object) -> TypeGuard[float]:
    """A finite int or float (a bool is not a number here)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def require_positive(owner: str, name: str, value: object) -> None:
    """A finite number > 0."""
    if not (_finite(value) and value > 0):
        raise InputError(f"{owner}.{name}: must be a positive finite number, got {value!r}")


def require_nonnegative(owner: str, name: str, value: object) -> None:
    """A finite number >= 0."""
    if not (_finite(value) and value >= 0):
        raise InputError(f"{owner}.{name}: must be a finite number >= 0, got {value!r}")


def require_positive_int(owner: str, name: str, value: object) -> None:
    """An int > 0 (not a bool)."""
    if not (isinstance(value, int) and not isinstance(value, bool) and value > 0):
        raise InputError(f"{owner}.{name}: must be a positive integer, got {value!r}")
