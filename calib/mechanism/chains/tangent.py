"""Unit vectors with two degrees of freedom: the tangent basis and its chart.

A unit vector `e` (a rail direction, a motor axis) moves in the tangent basis

    t1 = unit(e x E_k)   (E_k the coordinate axis of e's smallest component)
    t2 = e x t1

and a parameter vector holds its two coordinates in the chart centred at a reference
`e0`: `e = unit(e0 + c1 t1 + c2 t2)` (gnomonic: exact inverse `c = (e . t) / (e . e0)`,
defined on the half sphere around e0). At c = 0 the derivative of e in c_k is t_k.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.errors import DesignError
from calib.mechanism.ik import cross3, vector_norms

Array = NDArray[np.float64]


def tangent_basis(e: Array) -> tuple[Array, Array]:
    """t1, t2 (k, 3) of unit vectors e (k, 3): orthonormal, both normal to e."""
    axis = np.argmin(np.abs(e), axis=-1)
    t1 = cross3(e, np.eye(3)[axis])
    t1 /= vector_norms(t1)[..., None]
    return t1, cross3(e, t1)


def from_tangent(e0: Array, coords: Array, basis: tuple[Array, Array] | None = None) -> Array:
    """Unit vectors (k, 3) at chart coordinates (k, 2) around the reference e0 (k, 3);
    `basis`: e0's tangent_basis when at hand."""
    t1, t2 = tangent_basis(e0) if basis is None else basis
    e = e0 + coords[:, :1] * t1 + coords[:, 1:] * t2
    out: Array = e / vector_norms(e)[..., None]
    return out


def chart_coordinates(e0: Array | None, e: Array, name: str) -> Array:
    """`to_tangent(e0, e, name)`, or exactly 0 (6, 2) when e0 is None (e's own chart)."""
    return np.zeros((e.shape[0], 2)) if e0 is None else to_tangent(e0, e, name)


def to_tangent(e0: Array, e: Array, name: str) -> Array:
    """Chart coordinates (k, 2) of unit vectors e (k, 3) around e0 (k, 3).

    DesignError naming `name` and the chain when e is 90 deg or more from its reference
    (outside the chart: a flipped axis, not a small error).
    """
    t1, t2 = tangent_basis(e0)
    along = np.einsum("ij,ij->i", e, e0)
    if not np.all(along > 0):
        i = int(np.argmin(along > 0))
        raise DesignError(f"{name}: chain {i + 1} is 90 deg or more from its reference")
    out: Array = np.stack(
        [np.einsum("ij,ij->i", e, t1) / along, np.einsum("ij,ij->i", e, t2) / along], axis=1
    )
    return out
