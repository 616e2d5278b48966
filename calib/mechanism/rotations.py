"""Rotations, batched on the leading axis.

Quaternions are scalar-first `wxyz` (MuJoCo's order) everywhere in the project;
`wxyz_to_xyzw` / `xyzw_to_wxyz` are the only crossings to scipy's and Rerun's order.
A rotation matrix `R` maps platform coordinates into base coordinates.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def wxyz_to_xyzw(quat: ArrayLike) -> Array:
    """(..., 4) wxyz -> (..., 4) xyzw."""
    q = np.asarray(quat, dtype=float)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def xyzw_to_wxyz(quat: ArrayLike) -> Array:
    """(..., 4) xyzw -> (..., 4) wxyz."""
    q = np.asarray(quat, dtype=float)
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def quat_to_matrix(quat: ArrayLike) -> Array:
    """Unit quaternions (..., 4) wxyz -> rotation matrices (..., 3, 3). Normalises its input."""
    q = np.asarray(quat, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    R = np.empty((*q.shape[:-1], 3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quat(R: ArrayLike) -> Array:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) wxyz with w >= 0.

    Shepperd's method, as scipy's Rotation.from_matrix: the quaternion from the largest
    of trace, R_00, R_11, R_22 (no division by a small component), then normalised. In
    numpy: scipy.spatial's import alone costs a command line a fifth of a second.
    """
    M = np.asarray(R, dtype=float)
    F = M.reshape(-1, 3, 3)
    diag = np.stack([F[:, 0, 0], F[:, 1, 1], F[:, 2, 2]], axis=1)
    trace = diag.sum(axis=1)
    choice = np.argmax(np.column_stack([diag, trace]), axis=1)
    q = np.empty((F.shape[0], 4))  # xyzw
    for i in range(3):
        rows = choice == i
        j, k = (i + 1) % 3, (i + 2) % 3
        G = F[rows]
        q[rows, i] = 1.0 - trace[rows] + 2.0 * G[:, i, i]
        q[rows, j] = G[:, j, i] + G[:, i, j]
        q[rows, k] = G[:, k, i] + G[:, i, k]
        q[rows, 3] = G[:, k, j] - G[:, j, k]
    rows = choice == 3
    G = F[rows]
    q[rows, 0] = G[:, 2, 1] - G[:, 1, 2]
    q[rows, 1] = G[:, 0, 2] - G[:, 2, 0]
    q[rows, 2] = G[:, 1, 0] - G[:, 0, 1]
    q[rows, 3] = 1.0 + trace[rows]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    out = xyzw_to_wxyz(q).reshape(*M.shape[:-2], 4)
    return np.where(out[..., :1] < 0, -out, out)


def skew(v: ArrayLike) -> Array:
    """Cross-product matrices (..., 3, 3) of vectors (..., 3): skew(v) @ w = v x w."""
    v = np.asarray(v, dtype=float)
    S = np.zeros((*v.shape, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def rotvec_to_matrix(rotvec: ArrayLike) -> Array:
    """Rotation vectors (..., 3) [rad] -> matrices (..., 3, 3) by Rodrigues' formula.

    R = I + a K + b K^2 with K = skew(w), a = sin(t)/t and b = (1 - cos t)/t^2 written as
    sinc(t/2)^2 / 2, which keeps full precision at small angles (no cancellation in
    1 - cos t, no branch at t = 0). Element by element: no (..., 3, 3) temporaries.
    """
    w = np.asarray(rotvec, dtype=float)
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    xx, yy, zz = x * x, y * y, z * z
    theta = np.sqrt(xx + yy + zz)
    a = np.sinc(theta / np.pi)  # numpy's sinc is sin(pi u) / (pi u), 1 at u = 0
    half = np.sinc(theta / (2.0 * np.pi))
    b = 0.5 * half * half
    R = np.empty((*w.shape[:-1], 3, 3))
    bxy, bxz, byz = b * x * y, b * x * z, b * y * z
    ax, ay, az = a * x, a * y, a * z
    R[..., 0, 0] = 1.0 - b * (yy + zz)
    R[..., 1, 1] = 1.0 - b * (xx + zz)
    R[..., 2, 2] = 1.0 - b * (xx + yy)
    R[..., 0, 1] = bxy - az
    R[..., 1, 0] = bxy + az
    R[..., 0, 2] = bxz + ay
    R[..., 2, 0] = bxz - ay
    R[..., 1, 2] = byz - ax
    R[..., 2, 1] = byz + ax
    return R


def matrix_to_rotvec(R: ArrayLike) -> Array:
    """Rotation matrices (..., 3, 3) -> rotation vectors (..., 3) [rad], angle in [0, pi].

    Through the quaternion (w >= 0): angle 2 atan2(|v|, w), the vector v times
    angle / sin(angle / 2), its Taylor series below 1e-3 rad (as scipy's as_rotvec).
    """
    q = matrix_to_quat(R)
    w, v = q[..., 0], q[..., 1:]
    angle = 2.0 * np.arctan2(np.linalg.norm(v, axis=-1), w)
    small = angle <= 1e-3
    a2 = angle * angle
    safe = np.where(small, 1.0, angle)
    scale = np.where(small, 2.0 + a2 / 12.0 + 7.0 * a2 * a2 / 2880.0, safe / np.sin(safe / 2.0))
    out: Array = scale[..., None] * v
    return out


def rpy_to_matrix(rpy: ArrayLike) -> Array:
    """Roll-pitch-yaw (..., 3) [rad], fixed axes X then Y then Z: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    a = np.asarray(rpy, dtype=float)
    cr, sr = np.cos(a[..., 0]), np.sin(a[..., 0])
    cp, sp = np.cos(a[..., 1]), np.sin(a[..., 1])
    cy, sy = np.cos(a[..., 2]), np.sin(a[..., 2])
    R = np.empty((*a.shape[:-1], 3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def pose_error(p: ArrayLike, R: ArrayLike, p_ref: ArrayLike, R_ref: ArrayLike) -> Array:
    """Pose error (n, 6): p - p_ref [m] and the rotation vector of R R_ref^T [rad], base axes."""
    dp = np.asarray(p, dtype=float) - np.asarray(p_ref, dtype=float)
    dR = np.asarray(R, dtype=float) @ np.swapaxes(np.asarray(R_ref, dtype=float), -1, -2)
    return np.concatenate([dp, matrix_to_rotvec(dR)], axis=-1)
