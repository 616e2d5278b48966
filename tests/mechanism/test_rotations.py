"""Rotation helpers against scipy and against each other."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from calib.mechanism.rotations import (
    matrix_to_quat,
    matrix_to_rotvec,
    pose_error,
    quat_to_matrix,
    rotvec_to_matrix,
    rpy_to_matrix,
    skew,
    wxyz_to_xyzw,
    xyzw_to_wxyz,
)


def test_quaternions_match_scipy_in_wxyz_order() -> None:
    rng = np.random.default_rng(70)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    expected = Rotation.from_quat(wxyz_to_xyzw(q)).as_matrix()
    np.testing.assert_allclose(quat_to_matrix(q), expected, atol=1e-15)
    back = matrix_to_quat(quat_to_matrix(q))
    np.testing.assert_allclose(back, np.where(q[:, :1] < 0, -q, q), atol=1e-15)
    np.testing.assert_array_equal(xyzw_to_wxyz(wxyz_to_xyzw(q)), q)
    np.testing.assert_array_equal(wxyz_to_xyzw([1.0, 2.0, 3.0, 4.0]), [2.0, 3.0, 4.0, 1.0])


def test_rotvec_matches_scipy_including_tiny_angles() -> None:
    rng = np.random.default_rng(71)
    w = rng.normal(size=(40, 3))
    w *= (np.logspace(-12, 0.4, 40) / np.linalg.norm(w, axis=1))[:, None]  # angles below pi
    np.testing.assert_allclose(rotvec_to_matrix(w), Rotation.from_rotvec(w).as_matrix(), atol=2e-16)
    np.testing.assert_allclose(matrix_to_rotvec(rotvec_to_matrix(w)), w, rtol=1e-9, atol=1e-16)
    np.testing.assert_array_equal(
        rotvec_to_matrix(np.zeros((2, 3))), np.broadcast_to(np.eye(3), (2, 3, 3))
    )


def test_matrix_conversions_are_scipys_in_every_branch() -> None:
    """The numpy Shepperd conversion gives scipy's quaternions bit for bit, and its
    rotation vectors to round-off, whichever of trace and diagonal is largest: random
    rotations, angles near 0 and near pi (where the vector's sign is the quaternion's)."""
    rng = np.random.default_rng(73)
    axes = rng.normal(size=(300, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, np.pi, 100), rng.uniform(0, 1e-6, 100),
                             np.pi - rng.uniform(0, 1e-6, 100)])  # fmt: skip
    R = Rotation.from_rotvec(axes * angles[:, None]).as_matrix()
    expected = xyzw_to_wxyz(Rotation.from_matrix(R).as_quat())
    np.testing.assert_array_equal(
        matrix_to_quat(R), np.where(expected[:, :1] < 0, -expected, expected)
    )
    np.testing.assert_allclose(matrix_to_rotvec(R), Rotation.from_matrix(R).as_rotvec(), atol=4e-15)
    assert matrix_to_quat(np.eye(3)).shape == (4,) and matrix_to_rotvec(
        R[:4].reshape(2, 2, 3, 3)
    ).shape == (2, 2, 3)


def test_rpy_and_skew() -> None:
    rng = np.random.default_rng(72)
    a = rng.uniform(-1, 1, (10, 3))
    expected = Rotation.from_euler("xyz", a).as_matrix()  # extrinsic x, y, z
    np.testing.assert_allclose(rpy_to_matrix(a), expected, atol=1e-15)
    v, u = rng.normal(size=(2, 10, 3))
    np.testing.assert_allclose((skew(v) @ u[..., None])[..., 0], np.cross(v, u), atol=1e-15)


def test_pose_error_of_a_known_offset() -> None:
    R = rotvec_to_matrix(np.array([[0.1, -0.2, 0.3]]))
    dR = rotvec_to_matrix(np.array([[1e-4, 0.0, -2e-4]]))
    err = pose_error(np.array([[1.0, 2.0, 3.0]]), dR @ R, np.array([[1.0, 2.0, 2.5]]), R)
    np.testing.assert_allclose(err, [[0.0, 0.0, 0.5, 1e-4, 0.0, -2e-4]], atol=1e-15)
