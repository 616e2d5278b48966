"""Planning information of a PUS or RSS machine, through the chain observation model.

The per-pose blocks the exchange (calib.planning.exchange) chooses from: `B_j U` (6, p),
`B_j = L_j^-1 dr_j/dtheta` (6, P) the whitened rows of the chain observation model
(calib.estimation.chain_model) at noise-free data of the nominal, the encoders from its
inverse kinematics (m for PUS carriages, rad for RSS motors). In the base frame P =
model and U = I; with a tracker in its own frame (`frame="tracker"`) the twelve frame
increments follow theta (P = model + 12) and U (P, P - 12) is the orthonormal basis of
the gauge of calib.estimation.chain_gauge (the base frame fitted to the nominal b_i,
the platform frame to the a_i), as calib.planning.information does for UPS. Their sum
`F = sum_j U^T B_j^T B_j U` is the information whose inverse gives the gauge-fixed
bound `U F^-1 U^T` of calib.statistics.fisher for the same poses.

Pose prediction: at fixed actuators q the FK pose keeps the residual at zero,
`dr/dx dx + dr/dtheta dtheta = 0`, so `dx/dtheta = -(dr/dx)^-1 dr/dtheta` (6, model)
(for UPS chains dr/dx = -J_x: calib.planning.information's `J_x^-1 dr/dtheta`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.errors import InputError
from calib.estimation.chain_gauge import base_points, chain_gauge_basis
from calib.estimation.chain_model import chain_linearise
from calib.estimation.chain_procedure import architecture_name, nominal_chains
from calib.estimation.problem import N_FRAME
from calib.estimation.registration import FRAME_PARAMETER_NAMES
from calib.mechanism.chains.interface import ChainSet, dense_jacobian
from calib.mechanism.chains.kinds import DEFAULT_MODELS
from calib.mechanism.chains.pus_design import PusDesign
from calib.mechanism.chains.rss_design import RssDesign
from calib.mechanism.design import Design
from calib.mechanism.frames import Frames, Transform, check_frame, platform_in_tracker
from calib.mechanism.rotations import matrix_to_quat
from calib.observations.noise import PoseNoise
from calib.observations.points import PointNoise
from calib.observations.poses import Measurements
from calib.planning.candidates import PoseSet

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]
# Where the planner puts the tracker of `frame="tracker"`: as calib.planning.information
# does for UPS (the bound of theta does not depend on base_in_tracker; the target sits
# at the platform origin).
TRACKER_DISTANCE = 3.0  # [m] from the base origin along base x


def chain_planning_frames(chains: ChainSet) -> Frames:
    """A tracker 3 m away along base x at the height of the b_i, axes parallel to the
    base's, the target at the platform origin."""
    b = base_points(chains)
    centre = np.array([TRACKER_DISTANCE, 0.0, float(b[:, 2].mean())])
    return Frames(Transform(-centre, np.eye(3)), Transform.identity())


# The chain machines' default box: +-0.3 of the platform radius in x, y, z (with the
# default +-0.2 rad 34-40 % of the box is inside the reference designs' strokes). D-optimal
# poses there identify the reference machines 7-9x better than random ones within +-10 %
# (README, "Other architectures": benchmarks/chain_pose_choice.py).
TRANSLATION_OF_RADIUS = 0.3


def chain_translation(chains: ChainSet) -> float:
    """The default box half-width [m]: TRANSLATION_OF_RADIUS of the largest |a_i|."""
    return TRANSLATION_OF_RADIUS * float(np.max(np.linalg.norm(chains.platform_joints, axis=1)))


def plan_machine(
    geometry: Design | PusDesign | RssDesign, model: int | None, source: str
) -> Design | ChainSet:
    """What to plan for: a UPS `geometry` itself (its model is the options'), else its
    chains with `model` (None: the architecture's smallest, 54 or 66); CalibError naming
    `source` when the model does not fit the architecture."""
    if isinstance(geometry, Design):
        if model is not None and model not in (36, 42, 48):
            raise InputError(
                f"model: {model} does not fit the nominal's architecture UPS ({source}); "
                "UPS takes --model 36, 42 or 48"
            )
        return geometry
    kind = architecture_name(geometry)
    return nominal_chains(geometry, DEFAULT_MODELS[kind] if model is None else model, source)


def _group(name: str) -> int:
    """0: a length [m]; 1: a direction or angle [rad]; 2: a drive scale [-]."""
    if name.startswith("s_"):
        return 2
    return 1 if name.endswith(("t1", "t2")) or name.startswith("phi0") else 0


@dataclass(frozen=True, eq=False)
class ChainSpace:
    """The coordinates the planner works in for a chain machine (the attributes of
    calib.planning.information.InformationSpace that planning reads).

    Attributes:
        design: the nominal chains (their model is the one planned for).
        noise: the pose tracker's noise weighted by.
        basis: (P, p) orthonormal basis U of the gauge-fixed steps (identity in the
            base frame).
        names: (P,) names of theta and, in the tracker frame, of the frame increments.
        frames: the tracker's fixed frames, or None (poses in the base frame).
    """

    design: ChainSet
    noise: PoseNoise
    basis: Array
    names: tuple[str, ...]
    frames: Frames | None = None

    @property
    def tracker(self) -> str:
        """A pose tracker's (the only kind a chain machine plans for)."""
        return "pose"

    @property
    def targets(self) -> None:
        """No point targets."""
        return None

    @property
    def model(self) -> int:
        """The number of chain parameters (54, 60 or 66)."""
        return self.design.model

    @property
    def size(self) -> int:
        """p: the number of identifiable coordinates."""
        return int(self.basis.shape[1])

    @property
    def rows(self) -> int:
        """Whitened residual rows per pose: one per chain."""
        return 6

    @property
    def reduced(self) -> bool:
        """True in the tracker frame (gauge-fixed coordinates)."""
        return self.frames is not None

    @property
    def theta_basis(self) -> Array:
        """(model, p): the rows of U that map z to theta."""
        out: Array = self.basis[: self.model]
        return out

    @property
    def length_columns(self) -> IntArray:
        """theta indices of the lengths [m]: a_i, b_i, rod and crank lengths."""
        return self._columns(0)

    @property
    def scale_columns(self) -> IntArray:
        """theta indices of the drive scales s_i [-] (model 60), else empty."""
        return self._columns(2)

    def _columns(self, group: int) -> IntArray:
        names = self.names[: self.model]
        return np.array([k for k, n in enumerate(names) if _group(n) == group], dtype=np.intp)


def chain_space(
    chains: ChainSet, noise: PoseNoise, frame: str = "base", frames: Frames | None = None
) -> ChainSpace:
    """A pose tracker's space for `chains` in `frame` ("base" or "tracker"; there the
    frames are `frames`, e.g. registered from measurements, else chain_planning_frames);
    CalibError if the noise cannot weight."""
    check_frame(frame)
    noise.require_weighting()
    names = chains.parameter_names()
    if frame == "tracker":
        chosen = chain_planning_frames(chains) if frames is None else frames
        U = chain_gauge_basis(chains, N_FRAME)
        return ChainSpace(chains, noise, U, names + FRAME_PARAMETER_NAMES, chosen)
    return ChainSpace(chains, noise, np.eye(chains.model), names)


def planned_chain_space(
    chains: ChainSet,
    noise: PoseNoise | PointNoise,
    model: int,
    terms: tuple[str, ...],
    frame: str,
    frames: Frames | None = None,
) -> ChainSpace:
    """chain_space for planning options; InputError naming an option chains do not take."""
    kind = chains.architecture
    if not isinstance(noise, PoseNoise):
        raise InputError(f"--tracker points: the {kind} nominal plans for a pose tracker only")
    if terms:
        raise InputError(f"--terms: not planned for the {kind} nominal yet")
    if model != chains.model:
        raise InputError(f"model: {model} is not the model {chains.model} of the {kind} chains")
    return chain_space(chains, noise, frame, frames)


def chain_measurements(
    chains: ChainSet, poses: PoseSet, frames: Frames | None = None
) -> Measurements:
    """Noise-free data of `chains` at `poses` (base frame): the poses (with `frames`: the
    target's in the tracker frame) and their IK encoders."""
    q = chains.inverse_kinematics(poses.positions, poses.rotations)
    p, R = poses.positions, poses.rotations
    if frames is not None:
        p, R = platform_in_tracker(frames, np.asarray(p), np.asarray(R))
    return Measurements(p, matrix_to_quat(R), q)


def chain_full_blocks(space: ChainSpace, poses: PoseSet) -> Array:
    """B_j (n, 6, P) [1/SI]: each pose's whitened residual rows, before the gauge."""
    m = chain_measurements(space.design, poses, space.frames)
    return chain_linearise(space.design, m, space.noise, space.frames).whitened_jacobian


def chain_information_blocks(space: ChainSpace, poses: PoseSet) -> Array:
    """B_j U (n, 6, p) (module doc)."""
    B = chain_full_blocks(space, poses)
    if not space.reduced:
        return B
    out: Array = B @ space.basis
    return out


def chain_sensitivity(space: ChainSpace, poses: PoseSet) -> Array:
    """dx/dz (n, 6, p): the FK pose change (dp [m], dphi [rad]) per reduced step (module doc)."""
    chains, p, R = space.design, poses.positions, poses.rotations
    q = chains.inverse_kinematics(p, R)
    S = -np.linalg.solve(chains.pose_jacobian(p, R, q), dense_jacobian(chains, p, R, q))
    out: Array = S @ space.theta_basis
    return out
