"""Forward kinematics: FK(IK(x)) = x, leg-length precision, and honest failure reports."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import ConvergenceError, WorkspaceError
from calib.fk import DEFAULT_TOLERANCE, condition_numbers, forward_kinematics, home_pose
from calib.geometry import Design, default_design, hexapod_design
from calib.kinematics import inverse_kinematics, leg_lengths
from calib.rotations import pose_error, rotvec_to_matrix

Array = np.ndarray

DESIGNS = {
    "default": default_design(),
    "micro": hexapod_design(0.025, 0.015, 20.0, 20.0, 0.03, 0.01),
    "large": hexapod_design(1.5, 0.9, 20.0, 20.0, 1.8, 0.6),
}


def workspace_poses(design: Design, n: int, rng: np.random.Generator) -> tuple[Array, Array]:
    """n poses around home (+-10 % of the platform radius, +-0.1 rad) kept inside the stroke."""
    p0, R0 = home_pose(design)
    radius = float(np.max(np.linalg.norm(design.platform_joints, axis=1)))
    p = p0 + rng.uniform(-0.1, 0.1, (4 * n, 3)) * radius
    R = rotvec_to_matrix(rng.uniform(-0.1, 0.1, (4 * n, 3))) @ R0
    q = inverse_kinematics(design, p, R)
    assert design.stroke is not None
    inside = np.all((q >= design.stroke[0]) & (q <= design.stroke[1]), axis=1)
    assert inside.sum() >= n
    keep = np.flatnonzero(inside)[:n]
    return p[keep], R[keep]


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
    with pytest.raises((ConvergenceError, WorkspaceError), match=r"pose\(s\) 1, 2"):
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
    small, large = hexapod_design(0.025, 0.015, 20, 20, 0.03, 0.01), default_design()
    dp = rng.uniform(-0.01, 0.01, (5, 3))
    c_small = condition_numbers(small, home_pose(small)[0] + dp * 0.05, w)
    c_large = condition_numbers(large, home_pose(large)[0] + dp, w)
    # Same shape scaled by 20: J_x is the same once rotations are scaled by the platform size.
    np.testing.assert_allclose(c_small, c_large, rtol=1e-9)
