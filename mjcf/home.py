"""The home pose of a design: where the model is built and its keyframe closes every loop."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import ConvergenceError, DesignError, WorkspaceError
from calib.mechanism.design import N_LEGS, Design
from calib.mechanism.fk import home_pose
from calib.mechanism.ik import leg_vectors
from mjcf.physical import physical_design, true_displacements, true_poses

Array = NDArray[np.float64]

# A leg shorter than this at home has no direction: the U-joint frame is undefined.
_MIN_LEG_LENGTH = 1e-6  # [m]


def home_state(
    design: Design, home: tuple[ArrayLike, ArrayLike] | None = None
) -> tuple[Array, Array, Array]:
    """Home pose p (3,), R (3, 3) and its displacements q (6,) [m] = IK(home).

    The default home is the FK of mid-stroke (q = 0 without a stroke); q are commanded
    displacements, the slides stand at s q (mjcf.physical).
    """
    if home is None:
        q_mid = 0.0 if design.stroke is None else 0.5 * (design.stroke[0] + design.stroke[1])
        try:
            p, R = home_pose(physical_design(design))
            if q_mid != 0.0 and np.any(design.leg_scales != 1.0):
                # Mid-stroke commands move the slides by s q_mid, not q_mid.
                fk = true_poses(design, np.full((1, N_LEGS), q_mid), p, R).raise_on_failure()
                p, R = fk.positions[0], fk.rotations[0]
        except (ConvergenceError, WorkspaceError) as exc:
            # FK speaks of "pose 0"; the user wrote leg lengths, so name those fields.
            lengths = design.leg_offsets + design.leg_scales * q_mid
            raise DesignError(
                "fields leg_offsets, leg_scales and stroke: the legs at mid-stroke "
                f"(L0 + s q_mid = {lengths.min():.4g} to {lengths.max():.4g} m) cannot reach "
                f"a home pose between base_joints and platform_joints ({exc})"
            ) from None
    else:
        p, R = np.asarray(home[0], dtype=float), np.asarray(home[1], dtype=float)
    q = true_displacements(design, p[None], R[None])[0]
    return p, R, q


def check_design(design: Design, home: tuple[ArrayLike, ArrayLike] | None = None) -> None:
    """Reject a design MuJoCo cannot represent: a leg of (near) zero length at home."""
    p, R, _ = home_state(design, home)
    lengths = np.linalg.norm(leg_vectors(design, p[None], R[None])[0], axis=1)
    for i, length in enumerate(lengths):
        if not length > _MIN_LEG_LENGTH:
            raise DesignError(
                f"fields base_joints and platform_joints: leg {i + 1}: length {length:.3g} m"
                " at home; b_i and a_i coincide"
            )
