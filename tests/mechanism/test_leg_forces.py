"""Leg forces of a load (calib.mechanism.terms.leg_forces): the batched solve against
numpy's per-pose solve, and a pose where the legs cannot hold the load."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from calib.errors import WorkspaceError
from calib.mechanism.design import default_design
from calib.mechanism.ik import cross3, rotate_points, vector_norms
from calib.mechanism.terms import Load, leg_forces
from tests.tracker_data import poses


def test_batched_forces_are_numpys_solve_to_round_off() -> None:
    design = default_design()
    rng = np.random.default_rng(4)
    p, R = poses(design, 300, rng)
    mass = rng.uniform(0.0, 500.0, 300)
    load = Load(500.0, (0.01, -0.02, 0.05))
    Ra = rotate_points(design.platform_joints, R)
    legs = Ra - design.base_joints[None] + p[:, None, :]
    u = legs / vector_norms(legs)[..., None]
    Jx = np.concatenate([u, cross3(Ra, u)], axis=-1)
    weight = mass[:, None] * np.asarray(load.gravity)[None]
    w = np.concatenate([weight, cross3(R @ np.asarray(load.com), weight)], axis=-1)
    expected = np.linalg.solve(np.swapaxes(Jx, -1, -2), w[..., None])[..., 0]
    f = leg_forces(design, p, R, mass, load)
    scale = np.max(np.abs(expected))
    # cond(J_x) <= ~100 in this workspace: both solves agree to ~1e2 eps of the largest force.
    np.testing.assert_allclose(f, expected, rtol=0, atol=1e-13 * scale)


def test_a_singular_pose_is_named_not_nan() -> None:
    design = default_design()
    # Every platform joint on the platform's z axis: no leg exerts a moment about it, so the
    # z-moment row of J_x^T is exactly zero at R = I and the load cannot be held.
    on_axis = np.zeros((6, 3))
    on_axis[:, 2] = np.linspace(-0.05, 0.05, 6)
    axial = dataclasses.replace(design, platform_joints=on_axis)
    p = np.array([[0.0, 0.0, 0.6], [0.01, 0.0, 0.6]])
    R = np.stack([np.eye(3), np.eye(3)])
    with pytest.raises(WorkspaceError, match="pose 1"):
        leg_forces(axial, p, R, np.full(2, 10.0), Load(10.0, (0.01, 0.0, 0.0)))
