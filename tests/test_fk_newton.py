"""calib.fk_newton: the batched elimination against numpy, and poses independent of their batch."""

from __future__ import annotations

import numpy as np

from calib.fk import forward_kinematics
from calib.fk_newton import solve_batched
from calib.geometry import default_design
from calib.kinematics import inverse_kinematics
from tests.test_fk import workspace_poses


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
