"""What PUS and RSS chains share: a fixed-length rod from a moving joint c_i to a_i.

    d_i = p + R a_i - c_i,   n_i = d_i / |d_i|,   dr/dx = -[n_i, R a_i x n_i]

for the residual r_i = l_i - |d_i| and the pose increment of calib.mechanism.ik.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.mechanism.ik import cross3, rotate_points, vector_norms

Array = NDArray[np.float64]


def rod_state(a: Array, p: Array, R: Array, c: Array) -> tuple[Array, Array, Array]:
    """R a (n, 6, 3), |d| (n, 6) [m] and n = d / |d| (n, 6, 3) for platform joints a
    (6, 3), poses p (n, 3), R (n, 3, 3) and base-side joints c (n, 6, 3) [m]."""
    Ra = rotate_points(a, R)
    d = Ra + p[:, None, :]
    d -= c
    length = vector_norms(d)
    d /= length[..., None]
    return Ra, length, d


def rod_pose_jacobian(Ra: Array, n: Array) -> Array:
    """dr/dx (n, 6, 6) = -[n, R a x n] from R a and n (n, 6, 3)."""
    out: Array = -np.concatenate([n, cross3(Ra, n)], axis=-1)
    return out


def axis_dots(n: Array, axes: Array) -> Array:
    """n_i . e_ik (n, 6, k) of rod directions n (n, 6, 3) with k fixed vectors per chain
    given by coordinate, axes (3, 6, k); unrolled over the 3 coordinates (einsum takes
    ~20x longer on these shapes)."""
    out: Array = n[..., 0, None] * axes[0]
    out += n[..., 1, None] * axes[1]
    out += n[..., 2, None] * axes[2]
    return out


def by_coordinate(*vectors: Array) -> Array:
    """(3, 6, k) of k vector sets (6, 3) each, for axis_dots."""
    return np.ascontiguousarray(np.stack(vectors, axis=0).transpose(2, 1, 0))
