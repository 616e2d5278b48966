"""calib.mechanism.fk_single: one pose per call, warm-started, agrees with the batched solver."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import ConvergenceError, WorkspaceError
from calib.mechanism.fk import forward_kinematics, home_pose
from calib.mechanism.fk_kernel import OK, compiled, tick
from calib.mechanism.fk_single import SinglePoseFK
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import rotvec_to_matrix
from tests.designs import DESIGNS


@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_a_trajectory_agrees_with_the_batched_solver(name: str) -> None:
    design = DESIGNS[name]
    design = design.with_theta(np.concatenate([design.to_theta(42), np.linspace(0.98, 1.03, 6)]))
    p0, R0 = home_pose(design)
    r = float(np.max(np.linalg.norm(design.platform_joints, axis=1)))
    t = np.linspace(0.0, 1.0, 400)
    p = p0 + 0.15 * r * np.stack(
        [np.sin(2 * np.pi * t), np.cos(2 * np.pi * t) - 1, np.sin(4 * np.pi * t)], 1
    )
    R = (
        rotvec_to_matrix(
            0.1
            * np.stack([np.sin(2 * np.pi * t), np.sin(3 * np.pi * t), 1 - np.cos(2 * np.pi * t)], 1)
        )
        @ R0
    )
    q = inverse_kinematics(design, p, R)
    fk = SinglePoseFK(design)
    out = [fk.solve(qi) for qi in q]
    batched = forward_kinematics(design, q)
    assert batched.ok.all()
    P = np.array([o[0] for o in out])
    RR = np.array([o[1] for o in out])
    # Both stop at leg errors <= 1e-13 m, and agree to 1e-13 m per metre of leg
    # (measured 8e-14 m on the default machine, 1.1e-13 m on the 3 m one with 1.8 m legs).
    # Rotations are known to (leg error / platform size), hence the radius factor.
    legs = max(1.0, float(np.mean(design.leg_offsets)))
    assert np.abs(P - batched.positions).max() <= 1e-13 * legs
    assert np.abs(RR - batched.rotations).max() * r <= 1e-13 * legs
    # The warm start stays a rotation: no drift along the trajectory.
    assert np.abs(RR[-1] @ RR[-1].T - np.eye(3)).max() <= 1e-15


def test_unreachable_and_singular_poses_raise() -> None:
    design = DESIGNS["default"]
    fk = SinglePoseFK(design)
    with pytest.raises(ConvergenceError):
        # Legs of 1 % of their offset cannot join a 0.3 m platform to a 0.5 m base.
        fk.solve(-0.99 * design.leg_offsets)
    # A platform lying in the base plane: all legs horizontal, J_x singular.
    flat = SinglePoseFK(design)
    p0, R0 = home_pose(design)
    q_flat = inverse_kinematics(design, np.array([[0.0, 0.0, 1e-9]]), R0[None])[0]
    with pytest.raises((WorkspaceError, ConvergenceError)):
        flat.solve(q_flat)
    # After a failure the solver still works from a sensible start.
    fk.reset(p0, R0)
    p, _ = fk.solve(inverse_kinematics(design, p0[None], R0[None])[0])
    assert np.abs(p - p0).max() <= 1e-12


def test_the_kernel_is_compiled_and_equals_its_python_source() -> None:
    # numba is a dependency: a silent fallback to the (1000x slower) plain function would
    # still pass every other test.
    assert compiled()
    design = DESIGNS["default"]
    fk = SinglePoseFK(design)
    p0, R0 = home_pose(design)
    rng = np.random.default_rng(3)
    p = p0 + rng.uniform(-0.02, 0.02, 3)
    R = rotvec_to_matrix(rng.uniform(-0.05, 0.05, 3)) @ R0
    q = inverse_kinematics(design, p[None], R[None])[0]
    p_fast, R_fast = fk.solve(q)
    # The plain Python function on the same inputs (as SinglePoseFK passes them).
    target = design.leg_offsets + design.leg_scales * q
    pp, RR = p0.copy(), R0.copy()
    state = fk._state.copy()
    state[3] = 0.0
    out = np.zeros(2)
    args = (np.array(design.platform_joints), np.array(design.base_joints), target)
    assert tick(*args, pp, RR, np.zeros(3), np.eye(3), state, out) == OK
    assert np.abs(pp - p_fast).max() <= 1e-15
    assert np.abs(RR - R_fast).max() <= 1e-15
    assert np.abs(pp - p).max() <= 1e-13
