"""Field checks the PUS and RSS design types share (DesignError naming the field and leg)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import DesignError
from calib.mechanism.design import N_LEGS, checked_array
from calib.mechanism.ik import vector_norms

Array = NDArray[np.float64]

# A direction written by hand (0.7071 for 1/sqrt(2)) is a few 1e-5 off unit length; one
# off by more than this is a wrong number (a typo, a non-normalised vector), not round-off.
UNIT_TOLERANCE = 1e-3


def unit_vectors(name: str, value: ArrayLike) -> Array:
    """(6, 3) unit vectors, normalised exactly after the check; read-only."""
    arr = checked_array(name, value, (N_LEGS, 3))
    norms = vector_norms(arr)
    bad = np.abs(norms - 1.0) > UNIT_TOLERANCE
    if bad.any():
        i = int(np.argmax(bad))
        raise DesignError(
            f"{name}: leg {i + 1} has length {float(norms[i]):.6g}, not a unit vector"
        )
    return normalised(arr, norms)


def normalised(vectors: Array, norms: Array | None = None) -> Array:
    """vectors (6, 3) divided by their norms (given, or computed), read-only: the one
    normalisation every unit field goes through (a file round trip then keeps its bits)."""
    out = vectors / (vector_norms(vectors) if norms is None else norms)[:, None]
    out.setflags(write=False)
    return out


def positive_lengths(name: str, value: ArrayLike) -> Array:
    """(6,) lengths > 0 [m]; read-only."""
    arr = checked_array(name, value, (N_LEGS,))
    if not (arr > 0).all():
        i = int(np.argmin(arr > 0))
        raise DesignError(f"{name}: leg {i + 1} has non-positive length {float(arr[i])!r} m")
    return arr


def stroke_pair(
    value: tuple[float, float] | None, width_limit: float = math.inf
) -> tuple[float, float] | None:
    """(q_min, q_max) with q_min < q_max and q_max - q_min < width_limit, or None."""
    if value is None:
        return None
    s = checked_array("stroke", value, (2,))
    if not s[0] < s[1]:
        raise DesignError(f"stroke: q_min {float(s[0])!r} must be below q_max {float(s[1])!r}")
    if not s[1] - s[0] < width_limit:
        raise DesignError(f"stroke: wider than {width_limit:.6g}, got [{s[0]!r}, {s[1]!r}]")
    return (float(s[0]), float(s[1]))
