"""calib.mechanism.fk_newton: the batched elimination against numpy, and poses independent of their
batch."""

from __future__ import annotations

import numpy as np
import pytest

from calib.mechanism.design import Design, default_design
from calib.mechanism.fk import forward_kinematics, home_pose
from calib.mechanism.fk_newton import solve_batched
from calib.mechanism.ik import inverse_jacobian, inverse_kinematics, leg_lengths
from calib.mechanism.rotations import rotvec_to_matrix
from tests.designs import DESIGNS
from tests.workspace import workspace_poses

Array = np.ndarray


def test_batched_elimination_equals_numpy_and_pivots() -> None:
    rng = np.random.default_rng(20)
    m = 500
    J = rng.normal(size=(m, 6, 6))
    # Half of them with a tiny leading pivot: without row exchanges they would lose
    # about 12 digits.
    J[: m // 2, 0, 0] = 1e-12
    B = rng.normal(size=(m, 6, 2))
    M = np.concatenate([J, B], axis=2).transpose(1, 2, 0).copy()  # (6, 8, m)
    X = solve_batched(M).transpose(2, 0, 1)
    expected = np.linalg.solve(J, B)
    scale = np.abs(expected).max(axis=(1, 2)) * np.linalg.cond(J)
    assert np.all(np.abs(X - expected).max(axis=(1, 2)) <= 1e-14 * scale)


def test_a_singular_system_gives_non_finite_values_not_an_error() -> None:
    J = np.zeros((6, 6, 3))
    J[:, :, 1] = np.eye(6)
    J[:, :, 2] = np.nan
    M = np.concatenate([J, np.ones((6, 1, 3))], axis=1)
    X = solve_batched(M)[:, 0]
    assert not np.isfinite(X[:, 0]).all()
    np.testing.assert_array_equal(X[:, 1], np.ones(6))
    assert np.isnan(X[:, 2]).all()


def test_a_pose_does_not_depend_on_the_poses_solved_with_it() -> None:
    # Chunks, the dense/sparse bookkeeping and row exchanges are per pose: a pose solved
    # alone or among 5000 (three chunks, some converging a step earlier) comes out the same.
    design = default_design()
    p, R = workspace_poses(design, 5000, np.random.default_rng(21))
    q = inverse_kinematics(design, p, R)
    together = forward_kinematics(design, q)
    for k in (0, 2047, 2048, 4999):
        alone = forward_kinematics(design, q[k : k + 1])
        assert np.abs(alone.positions[0] - together.positions[k]).max() <= 1e-15
        assert np.abs(alone.rotations[0] - together.rotations[k]).max() <= 1e-15
        assert alone.iterations[0] == together.iterations[k]


def plain_newton(design: Design, q: Array) -> tuple[Array, Array]:
    """Reference: batched Newton from home with numpy's solve, run to round-off."""
    p0, R0 = home_pose(design)
    target = design.leg_offsets + design.leg_scales * q
    p, R = np.repeat(p0[None], len(q), axis=0), np.repeat(R0[None], len(q), axis=0)
    for _ in range(8):
        err = target - leg_lengths(design, p, R)
        step = np.linalg.solve(inverse_jacobian(design, p, R), err[..., None])[..., 0]
        p, R = p + step[:, :3], rotvec_to_matrix(step[:, 3:]) @ R
    return p, R


@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_poses_agree_with_a_plain_newton_to_1e13_m(name: str) -> None:
    design = DESIGNS[name]
    p, R = workspace_poses(design, 3000, np.random.default_rng(22))
    q = inverse_kinematics(design, p, R)
    fk = forward_kinematics(design, q)
    assert fk.ok.all()
    p_ref, R_ref = plain_newton(design, q)
    # Per metre of leg (the tolerance is on leg lengths); rotations per platform radius.
    legs = max(1.0, float(np.mean(design.leg_offsets)))
    radius = float(np.max(np.linalg.norm(design.platform_joints, axis=1)))
    assert np.abs(fk.positions - p_ref).max() <= 1e-13 * legs
    assert np.abs(fk.rotations - R_ref).max() * radius <= 1e-13 * legs
