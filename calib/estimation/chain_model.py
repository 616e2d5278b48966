"""The observation model of a pose tracker on any chain kind (calib.estimation.observation).

The kinematics come from a ChainSet (calib.mechanism.chains): residual r (n, 6) [m of
rod length], its pose derivative G = dr/dx (n, 6, 6), its actuator derivative
dr_i/dq_i (n, 6) and the per-chain parameter blocks. Poses in the base frame: unknowns
theta (the chain set's model), no gauge; with a tracker in its own frame, the twelve
frame increments of calib.estimation.problem too, and the gauge of
calib.estimation.chain_gauge. The chains are stepped in the chart centred at them
(`with_theta(to_theta() + step)`, unit vectors included). The tracker-frame start: the
nominal's FK of the encoders, the closed-form frames (calib.estimation.registration),
then Gauss-Newton of the one core on the frame columns.

Noise (the pose tracker's, as calib.estimation.problem states it): to first order

    C_j = sigma_p^2 G_p G_p^T + sigma_r^2 G_r G_r^T + sigma_q^2 diag(dr/dq)^2   (6, 6) [m^2]

with G_p, G_r the position and rotation columns of G. For UPS chains these are
problem.linearise's numbers (G = -J_x), to round-off.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError, ConvergenceError
from calib.estimation.chain_gauge import chain_gauge_basis, chain_gauge_transforms, chains_in_gauge
from calib.estimation.core import register, weighted_system
from calib.estimation.gauge import frames_in_gauge
from calib.estimation.geometry_share import GeometryShare
from calib.estimation.held_out import Holdout, pose_holdout
from calib.estimation.observation import Linearised
from calib.estimation.paper import SolverOptions, check_distinct_poses
from calib.estimation.pose_model import PoseCampaign
from calib.estimation.problem import N_FRAME, base_poses, frame_pose_derivatives, update_frames
from calib.estimation.registration import (
    FRAME_PARAMETER_NAMES,
    Registration,
    frames_from_kinematics,
)
from calib.mechanism.chains.fk import forward_kinematics
from calib.mechanism.chains.interface import ChainSet, placed_blocks
from calib.mechanism.chains.kinds import reported_actuator_unit
from calib.mechanism.design import N_LEGS
from calib.mechanism.frames import Frames
from calib.mechanism.terms import Covariates, Load
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.statistics.actuator_trends import (
    ActuatorTrend,
    actuator_trends,
    significant_actuator_trends,
)
from calib.statistics.whiten import inverse_from_whitened, whitening

Array = NDArray[np.float64]
_HINT = (
    "the data do not fit the nominal design (swapped or mislabelled encoder columns, wrong "
    "units: m for PUS carriages, rad for RSS motors, wrong nominal?) or the noise figures "
    "weight them far from their real accuracy (try --noise estimate)"
)


@dataclass(frozen=True, eq=False)
class ChainLinearisation:
    """The chain problem at one estimate.

    Attributes:
        residuals: (n, 6) r_ij [m]. jacobian: (n, 6, P) dr/dtheta.
        cholesky: (n, 6, 6) lower factors of C_j. whitened: (n, 6). whitened_jacobian:
        (n, 6, P). pose_jacobian: (n, 6, 6) G. actuator: (n, 6) dr/dq.
        inputs: the chains, measurements, noise and frames it was computed from.
    """

    residuals: Array
    jacobian: Array
    cholesky: Array
    whitened: Array
    whitened_jacobian: Array
    pose_jacobian: Array
    actuator: Array
    inputs: tuple[object, ...] = field(default=(), repr=False)

    def computed_from(self, *inputs: object) -> bool:
        """True when computed from these very objects (identity: frozen values)."""
        return len(inputs) == len(self.inputs) and all(
            a is b for a, b in zip(inputs, self.inputs, strict=True)
        )

    def cofactors(self) -> Array:
        """(3, n, 6, 6) Q_k with C_j = sum_k sigma_k^2 Q_kj (position, rotation, encoder)."""
        Gp, Gr = self.pose_jacobian[..., :3], self.pose_jacobian[..., 3:]
        n = Gp.shape[0]
        Q = np.empty((3, n, N_LEGS, N_LEGS))
        Q[0] = Gp @ np.swapaxes(Gp, -1, -2)
        Q[1] = Gr @ np.swapaxes(Gr, -1, -2)
        Q[2] = self.actuator[:, :, None] ** 2 * np.eye(N_LEGS)[None]
        return Q


def chain_linearise(
    chains: ChainSet, measurements: Measurements, noise: PoseNoise, frames: Frames | None = None
) -> ChainLinearisation:
    """Residuals, Jacobian and whitening at `chains` (module doc); with `frames` the
    measured poses are a target's in the tracker frame and the twelve frame increments of
    calib.estimation.problem follow theta."""
    p, R = base_poses(measurements, frames)
    q = measurements.encoders
    r, G, dq, blocks = chains.linearisation(p, R, q)
    Gp, Gr = G[..., :3], G[..., 3:]
    if frames is not None:
        # The rotation noise turns the platform about the target origin R p_pm.
        Gr = Gr + Gp @ skew_rows(R @ frames.marker_in_platform.position)
    C = noise.sigma_position**2 * (Gp @ np.swapaxes(Gp, -1, -2))
    C += noise.sigma_rotation**2 * (Gr @ np.swapaxes(Gr, -1, -2))
    C.reshape(-1, N_LEGS * N_LEGS)[:, :: N_LEGS + 1] += noise.sigma_encoder**2 * dq**2
    L = whitening(C)
    Linv = np.linalg.inv(L)
    w: Array = np.einsum("nij,nj->ni", Linv, r)
    J = placed_blocks(chains, blocks, 0 if frames is None else N_FRAME)
    if frames is not None:
        J[..., chains.model :] = G @ frame_pose_derivatives(frames, p, R)
    W: Array = Linv @ J
    pose = G if frames is None else np.concatenate([Gp, Gr], axis=-1)
    return ChainLinearisation(r, J, L, w, W, pose, dq, (chains, measurements, noise, frames))


def skew_rows(v: Array) -> Array:
    """[v]x (n, 3, 3) of vectors v (n, 3)."""
    out = np.zeros((v.shape[0], 3, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    out[:, 1, 0], out[:, 2, 0], out[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return out


@dataclass(frozen=True, eq=False)
class ChainEstimate:
    """Chains and, with a tracker in its own frame, the measuring frames."""

    chains: ChainSet
    frames: Frames | None = None


@dataclass(frozen=True, eq=False)
class ChainObservations(PoseCampaign):
    """Full poses of the platform (base frame) or of a target (tracker frame, `tracker`),
    for the chains of `reference`.

    `what` names the data in identifiability errors, `source` in the covariance's.
    """

    reference: ChainSet
    measurements: Measurements
    noise: PoseNoise
    tracker: bool = False
    source: str = "measurements"
    what: str = "measurements (joint GLS)"
    leg_offset: Array | None = None
    poses_follow_lengths = False  # the poses are measured, not implied by the actuators

    @property
    def model(self) -> int:
        return self.reference.model

    @property
    def names(self) -> tuple[str, ...]:
        frames = FRAME_PARAMETER_NAMES if self.tracker else ()
        return self.reference.parameter_names() + frames

    @property
    def instrument_unknowns(self) -> int:
        return N_FRAME if self.tracker else 0

    def frame_columns(self) -> slice | None:
        return slice(self.model, self.model + N_FRAME) if self.tracker else None

    def linearise(
        self, estimate: ChainEstimate, previous: Any = None, leg_offset: Array | None = None
    ) -> ChainLinearisation:
        """The problem at `estimate`; `leg_offset` e (n, 6) [m or rad] added to the
        actuator readings (else the model's own, `self.leg_offset`)."""
        e = self.leg_offset if leg_offset is None else leg_offset
        m = self.measurements
        if e is not None:
            m = dataclasses.replace(m, encoders=m.encoders + e)
        return chain_linearise(estimate.chains, m, self.noise, estimate.frames)

    def update(self, estimate: ChainEstimate, step: Array) -> ChainEstimate:
        chains = estimate.chains.with_theta(estimate.chains.to_theta() + step[: self.model])
        frames = estimate.frames
        return ChainEstimate(
            chains, None if frames is None else update_frames(frames, step[self.model :])
        )

    @cached_property
    def _basis(self) -> Array | None:
        return chain_gauge_basis(self.reference, N_FRAME) if self.tracker else None

    def gauge_basis(self) -> Array | None:
        return self._basis

    def regauge(
        self, estimate: ChainEstimate, previous: Any = None
    ) -> tuple[ChainEstimate, ChainLinearisation]:
        if estimate.frames is not None:
            G, H = chain_gauge_transforms(estimate.chains, self.reference)
            estimate = ChainEstimate(
                chains_in_gauge(estimate.chains, G, H), frames_in_gauge(estimate.frames, G, H)
            )
        elif isinstance(previous, ChainLinearisation) and previous.computed_from(
            estimate.chains, self.measurements, self.noise, None
        ):
            return estimate, previous  # the base frame has no gauge: the problem is at hand
        return estimate, self.linearise(estimate)

    def start(self) -> ChainEstimate:
        if not self.tracker:
            return ChainEstimate(self.reference)
        return ChainEstimate(self.reference, register_chain_frames(self).frames)

    def result_fields(self, estimate: ChainEstimate, covariance: Array) -> dict[str, Any]:
        frames, m = estimate.frames, self.model
        return {
            "design": estimate.chains.design,
            "frames": frames,
            "frame_covariance": None if frames is None else covariance[m:, m:],
            "noise": self.noise,
        }

    def weighting_note(self) -> str:
        unit = reported_actuator_unit(self.reference.architecture)
        return f"weighted by {self.noise.describe(unit)}"

    def divergence_hint(self) -> str:
        return _HINT

    def check_poses(self, extra: int = 0) -> None:
        """Enough distinct poses for the chain's parameters and `extra` more per chain."""
        check_distinct_poses(self.measurements, self.model // N_LEGS + extra)

    def cofactors(self, lin: Any) -> Array:
        if not isinstance(lin, ChainLinearisation):
            raise CalibError("chain cofactors: not a chain linearisation")
        return lin.cofactors()

    def held_out_start(self) -> ChainEstimate:
        """The reference and, in the tracker frame, the frames in closed form from the
        reference's FK of the encoders (calib.estimation.registration)."""
        if not self.tracker:
            return ChainEstimate(self.reference)
        m = self.measurements
        fk = forward_kinematics(self.reference, m.encoders)
        return ChainEstimate(
            self.reference,
            frames_from_kinematics(fk.positions, fk.rotations, fk.ok, m, self.source),
        )

    def check_held_out(self, estimate: ChainEstimate, lin: Linearised) -> None:
        """Nothing beyond the FK of every pose (held_out)."""

    def held_out(
        self, estimate: ChainEstimate, lin: Linearised, iterations: int, share: GeometryShare
    ) -> Holdout:
        """The chain residuals and, the pose model's own figure, the pose errors: FK of the
        measured actuators against the measured pose (WorkspaceError naming the line of the
        first pose where it fails)."""
        m, frames = self.measurements, estimate.frames
        p, R = base_poses(m, frames)
        fk = forward_kinematics(estimate.chains, m.encoders, p, R)
        return pose_holdout(
            lin.residuals,
            fk,
            p,
            R,
            frames,
            lin.whitened,
            share,
            self.source,
            "actuators",
            "chain",
        )

    @property
    def covariates(self) -> Covariates | None:
        return self.measurements.covariates

    def covariate_poses(
        self, estimate: ChainEstimate, lin: Linearised | None
    ) -> tuple[Array, Array]:
        """The platform poses (n, 3), (n, 3, 3) in the base frame at `estimate`."""
        return base_poses(self.measurements, estimate.frames)

    def leg_jacobian(self, estimate: ChainEstimate, lin: Linearised) -> Array:
        """dr/de (n, 6, 6) of an additive actuator offset e: diag(dr_i/dq_i)."""
        if not isinstance(lin, ChainLinearisation):
            raise CalibError("chain leg Jacobian: not a chain linearisation")
        out: Array = lin.actuator[:, :, None] * np.eye(N_LEGS)[None]
        return out

    def load_forces(
        self, estimate: ChainEstimate, lin: Linearised | None, mass: Array, load: Load
    ) -> Array | None:
        """None: the chain interface gives no statics (no compliance candidate)."""
        return None

    def actuator_tests(
        self, estimate: ChainEstimate, leg_offset: Array | None = None
    ) -> list[ActuatorTrend]:
        """Each chain's added-variable test of a drive scale at `estimate`
        (calib.statistics.actuator_trends), in the free unknowns."""
        lin = self.linearise(estimate, None, leg_offset)
        scale = (lin.actuator * self.measurements.encoders)[:, :, None] * np.eye(N_LEGS)[None]
        return drive_scale_tests(lin, self.gauge_basis(), scale)

    def trends(
        self, estimate: ChainEstimate, alpha: float, leg_offset: Array | None = None
    ) -> tuple[str, ...]:
        """Per-chain messages where the residuals follow the actuator beyond what the
        model's parameters take up, at family-wise significance alpha."""
        if not self.trend_test():
            return ()
        return actuator_trend_messages(self.actuator_tests(estimate, leg_offset), self.model, alpha)


def drive_scale_tests(lin: Linearised, U: Array | None, scale: Array) -> list[ActuatorTrend]:
    """Each chain's added-variable test of a drive scale (calib.statistics.actuator_trends)
    on the problem `lin` of pose or point data: `scale` (n, d, 6) the residuals' change per
    relative scale of each chain's drive [m], whitened by lin's factors; the model's own
    columns in the free unknowns (U: the gauge basis, None without a gauge)."""
    w, A = weighted_system(lin, U, lin.whitened_jacobian.shape[-1], None)
    B = np.asarray(np.linalg.solve(lin.cholesky, scale), dtype=np.float64)
    return actuator_trends(w, A, B.reshape(-1, N_LEGS))


def actuator_trend_messages(
    tests: list[ActuatorTrend], model: int, alpha: float
) -> tuple[str, ...]:
    """The per-chain messages of the drive-scale tests significant at family-wise `alpha`
    (pose or point data of a chain machine of parameter model `model`)."""
    hint = " (try --model 60)" if model == 54 else " (a drive error the model does not hold)"
    return tuple(
        f"leg {t.leg}: residuals follow its actuator beyond the model's parameters "
        f"(relative scale {t.scale:.3g}, t = {t.t:.3g}): a drive scale error{hint}"
        for t in significant_actuator_trends(tests, alpha)
    )


def register_chain_frames(obs: ChainObservations) -> Registration:
    """The frames of a tracker-frame campaign with the chains `obs.reference` fixed: the
    closed-form start from the chains' FK of the encoders, then the core's Gauss-Newton on
    the frame columns (as calib.estimation.pose_model.register_frames for UPS)."""
    source = obs.source
    try:
        found = register(obs, obs.held_out_start(), SolverOptions())
    except ConvergenceError as exc:
        raise ConvergenceError(
            f"{source}: registration diverged ({exc}); swapped or mislabelled encoder "
            "columns, or a wrong geometry?"
        ) from None
    lin, registered = found.lin, found.estimate.frames
    if registered is None:
        raise CalibError(f"{source}: registration lost its frames")
    A = lin.whitened_jacobian[..., obs.model :].reshape(-1, N_FRAME)
    return Registration(
        registered, found.status, len(found.trace),
        float(np.sqrt(np.mean(lin.residuals**2))), inverse_from_whitened(A), lin.whitened,
    )  # fmt: skip
