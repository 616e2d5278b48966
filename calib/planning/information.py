"""Per-pose information blocks and pose sensitivities for planning (calib.statistics.fisher,
DESIGN.md).

A pose contributes its whitened residual rows `B_j = L_j^-1 dr_j/dx` (r, P) to the Fisher
information, `F = sum_j B_j^T B_j`; choosing poses is choosing blocks. A pose tracker
gives r = 6 leg residuals; a point tracker r = 3 coordinates per target
(calib.statistics.fisher.point_information_blocks), with the targets among the unknowns.

With `--frame tracker` the frames are identified too: P = model + 12, and twelve
directions are the gauge (calib.estimation.gauge). The planner then works in the coordinates of
the gauge-fixed steps, `x = U z` with U (P, p) the orthonormal basis of
`calib.estimation.gauge.allowed_directions`, so its blocks are `B_j U` (r, p) and the bound of the
gauge-fixed parameters is `U (U^T F U)^-1 U^T` (DESIGN.md). Without frames U = I. A point
tracker's unknowns include its targets, and its gauge always moves the platform frame.

Pose prediction: at commanded legs q, the forward kinematics pose x(theta) keeps the
residual at zero, `dr/dx dx + dr/dtheta dtheta = 0` with `dr/dx = -J_x`, so
`dx/dtheta = J_x^-1 dr/dtheta` (6, model) [m/m, rad/m]; a parameter covariance Sigma gives
the predicted pose covariance `S Sigma S^T` (6, 6) at that pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import InputError
from calib.estimation.gauge import allowed_directions
from calib.estimation.point_problem import gauge_basis, point_names
from calib.estimation.problem import N_FRAME
from calib.estimation.registration import FRAME_PARAMETER_NAMES
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.design import Design, Model, check_model, parameter_names
from calib.mechanism.frames import Frames, Transform, check_frame
from calib.mechanism.ik import inverse_jacobian, inverse_kinematics, residual_jacobian
from calib.observations.noise import PoseNoise
from calib.observations.points import PointNoise
from calib.planning.candidates import PoseSet
from calib.planning.chain_information import (
    ChainSpace,
    chain_information_blocks,
    chain_sensitivity,
)
from calib.statistics.fisher import point_information_blocks, whitened_system

Array = NDArray[np.float64]
# The fixed tracker placement of --frame tracker planning. The theta bound does not
# depend on base_in_tracker at all (the frame columns change by an invertible map, which
# the Schur complement ignores); marker_in_platform moves the lever of the orientation
# noise, so the target sits at the platform origin, as in base-frame planning.
TRACKER_DISTANCE = 3.0  # [m] from the base origin along base x


def planning_frames(design: Design) -> Frames:
    """The frames assumed for `--frame tracker`: a tracker 3 m away, the target at the origin.

    The tracker sits at c = (3 m, 0, height of the base joints' centroid) in base
    coordinates, its axes parallel to the base's: T_tb maps base points x to x - c.
    """
    centre = np.array([TRACKER_DISTANCE, 0.0, float(design.base_joints[:, 2].mean())])
    return Frames(Transform(-centre, np.eye(3)), Transform.identity())


def rotation_scale(design: Design | ChainSet) -> float:
    """The platform's size [m]: rms distance of the a_i from their centroid.

    It turns orientation errors [rad] into the displacement they cause at the joints [m],
    so position and orientation can be summed in one criterion.
    """
    a = design.platform_joints
    return float(np.sqrt(np.mean(np.sum((a - a.mean(axis=0)) ** 2, axis=1)))) or 1.0


@dataclass(frozen=True, eq=False)
class InformationSpace:
    """The coordinates the planner works in.

    Attributes:
        design: the nominal design.
        model: 36, 42 or 48.
        tracker: "pose" (6 leg residuals per pose) or "points" (3 coordinates per target).
        noise: the measurement noise weighted by (PoseNoise or PointNoise).
        basis: (P, p) orthonormal basis U of the gauge-fixed steps (identity for a pose
            tracker in the base frame).
        names: (P,) names of the full parameter vector (theta, frames, targets).
        frames: a pose tracker's fixed frames, or None (poses in the base frame).
        targets: (m, 3) a point tracker's nominal targets [m, platform frame], else None.
        base_in_tracker: a point tracker's fixed placement, or None (base frame).
    """

    design: Design
    model: Model
    tracker: str
    noise: PoseNoise | PointNoise
    basis: Array
    names: tuple[str, ...]
    frames: Frames | None = None
    targets: Array | None = None
    base_in_tracker: Transform | None = None

    @property
    def size(self) -> int:
        """p: the number of identifiable coordinates."""
        return int(self.basis.shape[1])

    @property
    def rows(self) -> int:
        """Whitened residual rows per pose: 6, or 3 per target."""
        return 6 if self.targets is None else 3 * int(self.targets.shape[0])

    @property
    def reduced(self) -> bool:
        """True when the basis is not the identity (gauge-fixed coordinates)."""
        return self.frames is not None or self.targets is not None

    @property
    def theta_basis(self) -> Array:
        """(model, p): the rows of U that map z to theta."""
        out: Array = self.basis[: self.model]
        return out

    @property
    def length_columns(self) -> NDArray[np.intp]:
        """theta indices of the lengths [m]: the joints, and the offsets (42, 48)."""
        return np.arange(36 if self.model == 36 else 42, dtype=np.intp)

    @property
    def scale_columns(self) -> NDArray[np.intp]:
        """theta indices of the leg scales [-] (model 48), else empty."""
        return (
            np.arange(42, self.model, dtype=np.intp) if self.model == 48 else np.zeros(0, np.intp)
        )


# What the planner works in: a UPS design's space, or a chain machine's.
Space = InformationSpace | ChainSpace


def ups_space(space: Space) -> InformationSpace:
    """`space` when it is a UPS design's; InputError for a chain machine (what the
    non-geometric terms' planning, calib.planning.term_plan, takes so far)."""
    if isinstance(space, InformationSpace):
        return space
    raise InputError(f"--terms: not planned for the {space.design.architecture} nominal yet")


def information_space(
    design: Design, noise: PoseNoise, model: Model, frame: str, frames: Frames | None = None
) -> InformationSpace:
    """A pose tracker's space in `frame` ("base" or "tracker"); CalibError if noise cannot weight.

    With "tracker" the frames are `frames` (e.g. registered from measurements), else
    `planning_frames(design)`.
    """
    check_model(model)
    check_frame(frame)
    noise.require_weighting()
    names = parameter_names(model)
    if frame == "tracker":
        U = allowed_directions(design, model, N_FRAME)
        chosen = planning_frames(design) if frames is None else frames
        return InformationSpace(
            design, model, "pose", noise, U, names + FRAME_PARAMETER_NAMES, frames=chosen
        )
    return InformationSpace(design, model, "pose", noise, np.eye(model), names)


def point_information_space(
    design: Design, targets: ArrayLike, noise: PointNoise, model: Model, frame: str
) -> InformationSpace:
    """A point tracker's space: theta, base_in_tracker ("tracker" frame), the targets.

    Its gauge (calib.estimation.point_problem.gauge_basis): the platform frame always, the base
    frame too when the tracker measures in its own frame. In the "tracker" frame it sits
    where `planning_frames` puts a pose tracker.
    """
    check_model(model)
    check_frame(frame)
    c = np.array(targets, dtype=float)
    if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] < 1:
        raise InputError(f"targets: expected (m, 3) target positions, got shape {c.shape}")
    c.setflags(write=False)
    tracker = frame == "tracker"
    U = gauge_basis(design, model, c.shape[0], tracker)
    names = point_names(model, c.shape[0], tracker)
    tb = planning_frames(design).base_in_tracker if tracker else None
    return InformationSpace(design, model, "points", noise, U, names, targets=c, base_in_tracker=tb)


def information_blocks(space: Space, poses: PoseSet) -> Array:
    """B_j U (n, r, p) [1/m for joints]: whitened residual rows of each pose, reduced
    (calib.planning.chain_information for a chain machine)."""
    if isinstance(space, ChainSpace):
        return chain_information_blocks(space, poses)
    p, R = poses.positions, poses.rotations
    if space.targets is not None and isinstance(space.noise, PointNoise):
        blocks = point_information_blocks(
            space.design, space.targets, p, R, space.noise, space.model, space.base_in_tracker
        )
    elif space.targets is None and isinstance(space.noise, PoseNoise):
        W = whitened_system(space.design, p, R, space.noise, space.model, space.frames)
        blocks = W.reshape(len(poses), 6, W.shape[1])
    else:
        raise InputError(
            "information space: targets go with a PointNoise and no targets with a PoseNoise, "
            f"got {'targets' if space.targets is not None else 'no targets'} and a "
            f"{type(space.noise).__name__}"
        )
    if not space.reduced:
        return blocks
    out: Array = blocks @ space.basis
    return out


def pose_sensitivity(space: Space, poses: PoseSet) -> Array:
    """dx/dz (n, 6, p): the FK pose change (dp [m], dphi [rad]) per reduced parameter step."""
    if isinstance(space, ChainSpace):
        return chain_sensitivity(space, poses)
    d, p, R = space.design, poses.positions, poses.rotations
    q = inverse_kinematics(d, p, R)
    S = np.linalg.solve(inverse_jacobian(d, p, R), residual_jacobian(d, p, R, space.model, q))
    out: Array = S @ space.theta_basis
    return out
