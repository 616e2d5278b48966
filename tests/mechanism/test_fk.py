"""Forward kinematics: FK(IK(x)) = x, leg-length precision, and honest failure reports."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import ConvergenceError, WorkspaceError
from calib.mechanism.design import default_design
from calib.mechanism.fk import (
    DEFAULT_TOLERANCE,
    SINGULAR_CONDITION,
    _rotation_scale,
    condition_numbers,
    forward_kinematics,
    home_pose,
)
from calib.mechanism.fk_newton import condition_from_inverse
from calib.mechanism.ik import inverse_jacobian, inverse_kinematics, leg_lengths
from calib.mechanism.rotations import pose_error, rotvec_to_matrix
from tests.designs import DESIGNS
from tests.workspace import workspace_poses

Array = np.ndarray


@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_fk_inverts_ik(name: str) -> None:
    design = DESIGNS[name]
    p, R = workspace_poses(design, 500, np.random.default_rng(10))
    q = inverse_kinematics(design, p, R)
    fk = forward_kinematics(design, q)
    assert fk.ok.all()
    assert fk.leg_error.max() <= DEFAULT_TOLERANCE
    np.testing.assert_array_less(
        np.abs(leg_lengths(design, fk.positions, fk.rotations) - leg_lengths(design, p, R)),
        DEFAULT_TOLERANCE,
    )
    # Leg errors of 1e-13 m through cond(J_x) ~ 10 (scaled) give pose errors ~1e-12 m and
    # ~1e-12 m / radius in rotation.
    err = pose_error(fk.positions, fk.rotations, p, R)
    radius = float(np.max(np.linalg.norm(design.platform_joints, axis=1)))
    assert np.abs(err[:, :3]).max() <= 1e-12
    assert np.abs(err[:, 3:]).max() * radius <= 1e-12
    assert fk.iterations.max() <= 8


def test_fk_inverts_ik_with_leg_scales() -> None:
    base = DESIGNS["default"]
    scales = np.array([1.06, 0.95, 1.0, 1.02, 0.99, 1.0])  # up to the 6 % seen on a real leg
    design = base.with_theta(np.concatenate([base.to_theta(42), scales]))
    p, R = workspace_poses(design, 200, np.random.default_rng(12))
    q = inverse_kinematics(design, p, R)
    # q is the displacement read by the encoders: L = L0 + s q.
    np.testing.assert_allclose(
        design.leg_offsets + scales * q, leg_lengths(design, p, R), rtol=0, atol=1e-15
    )
    fk = forward_kinematics(design, q)
    assert fk.ok.all()
    err = pose_error(fk.positions, fk.rotations, p, R)
    assert np.abs(err).max() <= 1e-11


def test_home_pose_puts_every_leg_at_mid_stroke() -> None:
    design = default_design()
    p, R = home_pose(design)
    assert design.stroke is not None
    q = inverse_kinematics(design, p[None], R[None])
    np.testing.assert_allclose(q, np.mean(design.stroke), rtol=0, atol=DEFAULT_TOLERANCE)
    # The symmetric design's home has no rotation and sits on the axis.
    np.testing.assert_allclose(R, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(p[:2], 0.0, atol=1e-14)


def test_explicit_start_is_used() -> None:
    design = default_design()
    p, R = workspace_poses(design, 20, np.random.default_rng(11))
    fk = forward_kinematics(design, inverse_kinematics(design, p, R), p, R)
    assert fk.ok.all()
    np.testing.assert_array_equal(fk.iterations, 0)


def test_unreachable_lengths_are_reported_not_returned() -> None:
    design = default_design()
    p, R = workspace_poses(design, 3, np.random.default_rng(12))
    q = inverse_kinematics(design, p, R)
    q[1] += np.array([0.0, 0.0, 0.0, 0.0, 0.0, 2.0])  # one leg 2 m longer: no such pose
    q[2, :] = -design.leg_offsets + 1e-3  # all legs nearly zero length
    fk = forward_kinematics(design, q)
    np.testing.assert_array_equal(fk.ok, [True, False, False])
    assert fk.leg_error[1] > 1e-3
    with pytest.raises((ConvergenceError, WorkspaceError), match=r"pose index\(es\) 1, 2"):
        fk.raise_on_failure()


def test_near_singular_pose_is_flagged() -> None:
    design = default_design()
    # Platform in the base plane: every leg is horizontal, so J_x loses the z direction.
    p = np.array([[0.0, 0.0, 1e-9]])
    R = np.eye(3)[None]
    assert condition_numbers(design, p, R)[0] > 1e8
    fk = forward_kinematics(design, inverse_kinematics(design, p, R), p, R)
    assert fk.singular[0] and not fk.ok[0]
    with pytest.raises(WorkspaceError, match="near-singular Jacobian at pose"):
        fk.raise_on_failure()


def test_condition_number_does_not_depend_on_size() -> None:
    rng = np.random.default_rng(13)
    w = rotvec_to_matrix(rng.uniform(-0.1, 0.1, (5, 3)))
    small, large = DESIGNS["micro"], DESIGNS["default"]
    dp = rng.uniform(-0.01, 0.01, (5, 3))
    c_small = condition_numbers(small, home_pose(small)[0] + dp * 0.05, w)
    c_large = condition_numbers(large, home_pose(large)[0] + dp, w)
    # Same shape scaled by 20: J_x is the same once rotations are scaled by the platform size.
    np.testing.assert_allclose(c_small, c_large, rtol=1e-9)


def test_condition_from_a_nearby_inverse_is_a_tight_upper_bound() -> None:
    """FK reuses the inverse of its last inversion for the singularity check.

    X = JX^-1 for a nearby JX: with E = X J - I, |J^-1|_1 <= |X|_1 / (1 - |E|_1), and
    |E|_1 <= |X|_1 |J - JX|_1 + round-off, so the reused value is never below the exact
    one and close above it; a stale inverse (eta >= 0.1) gives NaN (computed exactly).
    """
    design = default_design()
    p, R = workspace_poses(design, 200, np.random.default_rng(14))
    J = inverse_jacobian(design, p, R)
    exact = condition_numbers(design, p, R)
    rng = np.random.default_rng(15)
    # Inverses of Jacobians perturbed by 1e-6 (fresh-looking) and by 0.3 (stale).
    near_J = J + 1e-6 * rng.normal(size=J.shape)
    stale_J = J + 0.3 * rng.normal(size=J.shape)

    def soa(M: Array) -> Array:  # (n, 6, 6) -> (6, 6, n), the layout of calib.mechanism.fk_newton
        return np.ascontiguousarray(M.transpose(1, 2, 0))

    s = _rotation_scale(design)
    bound = condition_from_inverse(soa(J), soa(np.linalg.inv(near_J)), soa(near_J), s)
    assert np.all(bound >= exact * (1 - 1e-12))  # an upper bound, up to round-off
    # eta ~ 1e-6 * |X| * |dJ|: the bound is within 1e-4 of the exact value here.
    np.testing.assert_allclose(bound, exact, rtol=1e-4)
    stale = condition_from_inverse(soa(J), soa(np.linalg.inv(stale_J)), soa(stale_J), s)
    assert np.all(np.isnan(stale))


def test_fk_singular_flags_match_the_exact_condition_at_the_solution() -> None:
    # From home down to the platform-in-base-plane singularity (heights 1e-9..0.5 m):
    # FK iterates through its inverting / chord path, and the flags it reports must be
    # those of the exact condition number at the poses it returns.
    design = default_design()
    h = np.logspace(-9, -0.3, 30)
    p = np.stack([np.zeros(30), np.zeros(30), h], axis=1)
    R = np.broadcast_to(np.eye(3), (30, 3, 3))
    fk = forward_kinematics(design, inverse_kinematics(design, p, R))
    exact = condition_numbers(design, fk.positions, fk.rotations)
    np.testing.assert_array_equal(fk.singular, exact > SINGULAR_CONDITION)
    assert fk.singular[:5].all() and not fk.singular[-5:].any()
    # What the flag protects against: leg lengths met to 1e-13 m, yet the pose is wrong
    # by far more than 1e-12 m where cond is large (|dz| ~ cond * leg error).
    assert np.all(fk.converged[:5])
    assert np.abs(fk.positions[0, 2] - h[0]) > 1e-9
    # First order, |dx|_1 <= |J^-1|_1 |dL|_1 <= (cond / 2) * 6 * tol: |J|_1 >= 2 because
    # each row holds a unit vector in the first three columns.
    ok = ~fk.singular
    dp = np.abs(fk.positions[ok] - p[ok]).sum(axis=1)
    assert np.all(dp <= 3 * exact[ok] * DEFAULT_TOLERANCE)
