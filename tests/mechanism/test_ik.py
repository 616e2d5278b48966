"""Inverse kinematics and its Jacobians against explicit formulas and finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from calib.mechanism.design import Design, default_design
from calib.mechanism.ik import (
    assemble_jacobian,
    inverse_jacobian,
    inverse_kinematics,
    leg_lengths,
    residual_jacobian,
    residual_jacobian_blocks,
    residuals,
)
from calib.mechanism.rotations import rotvec_to_matrix
from tests.designs import DESIGNS

Array = np.ndarray


def random_poses(design: Design, n: int, rng: np.random.Generator) -> tuple[Array, Array]:
    """n poses (n, 3), (n, 3, 3) around home: +-10 % of the platform radius, +-0.1 rad."""
    radius = float(np.max(np.linalg.norm(design.platform_joints, axis=1)))
    height = float(np.mean(design.leg_offsets))
    p = np.array([0.0, 0.0, height]) + rng.uniform(-0.1, 0.1, (n, 3)) * radius
    return p, rotvec_to_matrix(rng.uniform(-0.1, 0.1, (n, 3)))


@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_inverse_kinematics_matches_the_leg_formula(name: str) -> None:
    design = DESIGNS[name]
    p, R = random_poses(design, 5, np.random.default_rng(1))
    q = inverse_kinematics(design, p, R)
    for j in range(5):
        for i in range(6):
            leg = p[j] + R[j] @ design.platform_joints[i] - design.base_joints[i]
            expected = np.sqrt(np.sum(leg**2)) - design.leg_offsets[i]
            # Same arithmetic up to summation order: a few ulps of the leg length.
            assert q[j, i] == pytest.approx(expected, abs=8 * np.spacing(np.sqrt(np.sum(leg**2))))
    np.testing.assert_array_equal(residuals(design, p, R, q), 0.0 * q)


@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_inverse_jacobian_matches_finite_differences(name: str) -> None:
    design = DESIGNS[name]
    p, R = random_poses(design, 4, np.random.default_rng(2))
    J = inverse_jacobian(design, p, R)
    # Central differences: truncation ~h^2 * L''' and round-off ~eps L / h; h = 1e-6 of
    # the leg length balances them near 1e-12 relative, so 1e-8 relative is a safe bound.
    scale = float(np.mean(design.leg_offsets))
    h = 1e-6 * scale
    fd = np.empty_like(J)
    for k in range(6):
        dx = np.zeros(6)
        dx[k] = h if k < 3 else h / scale
        step = dx[k]
        plus = leg_lengths(design, p + dx[:3], rotvec_to_matrix(dx[3:]) @ R)
        minus = leg_lengths(design, p - dx[:3], rotvec_to_matrix(-dx[3:]) @ R)
        fd[..., k] = (plus - minus) / (2 * step)
    col_scale = np.array([1, 1, 1, scale, scale, scale])
    np.testing.assert_allclose(J / col_scale, fd / col_scale, rtol=0, atol=1e-8)


@pytest.mark.parametrize("model", [36, 42, 48])
@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_residual_jacobian_matches_finite_differences(name: str, model: int) -> None:
    # Scales off 1 so that dr/dL0 = 1 and dr/ds = q are checked away from the nominal.
    design = DESIGNS[name].with_theta(
        np.concatenate([DESIGNS[name].to_theta(42), [1.01, 0.99, 1.02, 0.98, 1.0, 1.03]])
    )
    p, R = random_poses(design, 7, np.random.default_rng(3))
    q = np.random.default_rng(4).uniform(0, 0.1, (7, 6))
    J = residual_jacobian(design, p, R, model, q)  # type: ignore[arg-type]
    assert J.shape == (7, 6, model)
    theta = design.to_theta(48)
    h = 1e-6 * float(np.mean(design.leg_offsets))
    fd = np.empty_like(J)
    for k in range(model):
        e = np.zeros(48)
        e[k] = h
        plus = residuals(design.with_theta(theta + e), p, R, q)
        minus = residuals(design.with_theta(theta - e), p, R, q)
        fd[..., k] = (plus - minus) / (2 * h)
    # Dimensionless entries of order 1; the central-difference error is ~1e-10 (see above).
    np.testing.assert_allclose(J, fd, rtol=0, atol=1e-8)
    # Each leg depends on its own chain only: the other entries are exactly zero.
    blocks = residual_jacobian_blocks(design, p, R, model, q)  # type: ignore[arg-type]
    np.testing.assert_array_equal(assemble_jacobian(blocks, model), J)  # type: ignore[arg-type]
    assert np.count_nonzero(J) == np.count_nonzero(blocks)


def test_batched_equals_one_pose_at_a_time() -> None:
    design = default_design()
    p, R = random_poses(design, 6, np.random.default_rng(5))
    J = inverse_jacobian(design, p, R)
    B = residual_jacobian_blocks(design, p, R, 42)
    for j in range(6):
        np.testing.assert_allclose(inverse_jacobian(design, p[j : j + 1], R[j : j + 1])[0], J[j])
        np.testing.assert_allclose(
            residual_jacobian_blocks(design, p[j : j + 1], R[j : j + 1], 42)[0], B[j]
        )


def test_pose_shapes_are_checked() -> None:
    design = default_design()
    with pytest.raises(ValueError, match=r"p: expected shape \(n, 3\)"):
        inverse_kinematics(design, np.zeros(3), np.eye(3))
    with pytest.raises(ValueError, match=r"R: expected shape \(2, 3, 3\)"):
        inverse_kinematics(design, np.zeros((2, 3)), np.eye(3))
