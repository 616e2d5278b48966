"""Inverse kinematics and Jacobians, batched over poses (no Python loop over poses).

Poses: positions `p` (n, 3) [m] of the platform origin in the base frame and rotations
`R` (n, 3, 3) mapping platform coordinates into base coordinates.

    leg vector   l_i = p + R a_i - b_i          (n, 6, 3)
    leg length   L_i = |l_i| = L0_i + s_i q_i   (n, 6)
    residual     r_ij = L0_i + s_i q_ij(measured) - |l_ij|   [m of leg length]

With s_i = 1 (models 36 and 42) the residual is the paper's q_ij - (|l_ij| - L0_i).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.mechanism.design import N_LEGS, Design, Model, check_model

Array = NDArray[np.float64]


def _poses(p: ArrayLike, R: ArrayLike) -> tuple[Array, Array]:
    p_arr = np.asarray(p, dtype=float)
    R_arr = np.asarray(R, dtype=float)
    if p_arr.ndim != 2 or p_arr.shape[1] != 3:
        raise ValueError(f"p: expected shape (n, 3), got {p_arr.shape}")
    if R_arr.shape != (p_arr.shape[0], 3, 3):
        raise ValueError(f"R: expected shape ({p_arr.shape[0]}, 3, 3), got {R_arr.shape}")
    return p_arr, R_arr


def vector_norms(v: Array) -> Array:
    """Euclidean norms over the last axis (..., 3) -> (...)."""
    out: Array = np.sqrt(np.einsum("...k,...k->...", v, v))
    return out


def cross3(x: Array, y: Array) -> Array:
    """x x y over the last axis (..., 3); cheaper than np.cross for many small vectors."""
    # broadcast_shapes costs as much as one of the products below on small arrays.
    out = np.empty(x.shape if x.shape == y.shape else np.broadcast_shapes(x.shape, y.shape))
    out[..., 0] = x[..., 1] * y[..., 2] - x[..., 2] * y[..., 1]
    out[..., 1] = x[..., 2] * y[..., 0] - x[..., 0] * y[..., 2]
    out[..., 2] = x[..., 0] * y[..., 1] - x[..., 1] * y[..., 0]
    return out


def platform_joints_in_base(design: Design, R: ArrayLike) -> Array:
    """R a_i: the platform joints rotated into base axes (n, 6, 3) [m]."""
    return rotate_points(design.platform_joints, np.asarray(R, dtype=float))


def rotate_points(points: Array, R: Array) -> Array:
    """R_j x_i for fixed points x (k, 3) and rotations R (n, 3, 3) -> (n, k, 3).

    One (n, 9) @ (9, 3k) matrix product: with the points folded into a constant matrix
    BLAS does the work in one call, ~10x faster than a broadcast batched matmul of 3x3s.
    """
    k = points.shape[0]
    # M[r, c, i, s] = x_i[c] if s == r: then (R.reshape(n, 9) @ M)[j, i, r] = (R_j x_i)[r].
    M = np.zeros((3, 3, k, 3))
    for r in range(3):
        M[r, :, :, r] = points.T
    out: Array = (R.reshape(-1, 9) @ M.reshape(9, 3 * k)).reshape(*R.shape[:-2], k, 3)
    return out


def leg_vectors(design: Design, p: ArrayLike, R: ArrayLike) -> Array:
    """Leg vectors l_i = p + R a_i - b_i (n, 6, 3) [m], base frame."""
    p_arr, R_arr = _poses(p, R)
    out = platform_joints_in_base(design, R_arr)
    out -= design.base_joints[None]
    out += p_arr[:, None, :]
    return out


def leg_lengths(design: Design, p: ArrayLike, R: ArrayLike) -> Array:
    """Leg lengths |l_i| (n, 6) [m]."""
    return vector_norms(leg_vectors(design, p, R))


def inverse_kinematics(design: Design, p: ArrayLike, R: ArrayLike) -> Array:
    """Drive displacements q_i = (|l_i| - L0_i) / s_i (n, 6) [m] that put the platform at (p, R)."""
    out: Array = (leg_lengths(design, p, R) - design.leg_offsets[None, :]) / design.leg_scales
    return out


def residuals(design: Design, p: ArrayLike, R: ArrayLike, q: ArrayLike) -> Array:
    """r_ij = L0_i + s_i q_ij - |l_ij| (n, 6) [m] for measured displacements q (n, 6)."""
    lengths = design.leg_offsets + design.leg_scales * np.asarray(q, dtype=float)
    out: Array = lengths - leg_lengths(design, p, R)
    return out


def inverse_jacobian(design: Design, p: ArrayLike, R: ArrayLike) -> Array:
    """J_x (n, 6, 6): dL/dx for a pose increment x = (dp [m], dphi [rad]) in base axes.

    Row i is [u_i^T, (R a_i x u_i)^T]; dphi rotates the platform about base axes, R <- exp(dphi) R.
    """
    p_arr, R_arr = _poses(p, R)
    Ra = platform_joints_in_base(design, R_arr)
    legs = p_arr[:, None, :] + Ra - design.base_joints[None]
    u = legs / vector_norms(legs)[..., None]
    out: Array = np.concatenate([u, cross3(Ra, u)], axis=-1)
    return out


def chain_blocks(u: Array, R: Array, q: Array | None, model: Model) -> Array:
    """Per-leg residual Jacobians (n, 6, 6|7|8) from unit leg vectors u (n, 6, 3).

    dr/da_i = -u_ij^T R_j, dr/db_i = +u_ij^T, dr/dL0_i = +1, dr/ds_i = q_ij (model 48,
    which needs the displacements q (n, 6) [m]).
    """
    blocks = [-(u @ R), u]
    if model >= 42:
        blocks.append(np.ones((*u.shape[:2], 1)))
    if model == 48:
        if q is None:
            raise ValueError("model 48: the leg-scale Jacobian needs the displacements q")
        blocks.append(np.asarray(q, dtype=float)[..., None])
    out: Array = np.concatenate(blocks, axis=-1)
    return out


def residual_jacobian_blocks(
    design: Design, p: ArrayLike, R: ArrayLike, model: Model = 36, q: ArrayLike | None = None
) -> Array:
    """Per-leg residual Jacobians (n, 6, 6|7|8): dr_ij / d(a_i, b_i[, L0_i[, s_i]]).

    Each leg depends on its own parameters only, so these blocks are the whole Jacobian
    (see `residual_jacobian`); model 48 needs the measured displacements q (n, 6) [m].
    """
    check_model(model)
    p_arr, R_arr = _poses(p, R)
    legs = leg_vectors(design, p_arr, R_arr)
    u = legs / vector_norms(legs)[..., None]
    return chain_blocks(u, R_arr, None if q is None else np.asarray(q, dtype=float), model)


def assemble_jacobian(blocks: Array, model: Model = 36) -> Array:
    """Dense residual Jacobian (n, 6, model) from per-leg blocks (n, 6, 6|7|8), theta order."""
    n = blocks.shape[0]
    J = np.zeros((n, N_LEGS, model))
    for i in range(N_LEGS):
        J[:, i, 6 * i : 6 * i + 6] = blocks[:, i, :6]
        if model >= 42:
            J[:, i, 36 + i] = blocks[:, i, 6]
        if model == 48:
            J[:, i, 42 + i] = blocks[:, i, 7]
    return J


def residual_jacobian(
    design: Design, p: ArrayLike, R: ArrayLike, model: Model = 36, q: ArrayLike | None = None
) -> Array:
    """Dense residual Jacobian dr/dtheta (n, 6, model) in the paper's parameter order."""
    return assemble_jacobian(residual_jacobian_blocks(design, p, R, model, q), model)
