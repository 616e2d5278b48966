"""The observation model of a pose tracker (calib.estimation.observation), and registration.

Residuals, Jacobians and covariance are calib.estimation.problem's (the inverse-kinematic
leg residual at the measured pose): d = 6 per pose, unknowns theta (model) and, with a
tracker in its own frame, the twelve frame increments; the gauge is the twelve
directions of DESIGN.md. The start: the nominal and, in the tracker frame, the frames
registered to it (register_frames: the closed-form start of
calib.estimation.registration, then Gauss-Newton of the one core on the frame columns).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property
from typing import Any, ClassVar, Self

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError
from calib.estimation.core import register
from calib.estimation.gauge import (
    allowed_directions,
    design_in_gauge,
    frames_in_gauge,
    gauge_transforms,
)
from calib.estimation.geometry_share import GeometryShare
from calib.estimation.held_out import Holdout, pose_holdout
from calib.estimation.observation import Linearised
from calib.estimation.paper import SolverOptions, check_distinct_poses
from calib.estimation.problem import (
    N_FRAME,
    Estimate,
    Linearisation,
    base_poses,
    linearise,
    update_frames,
)
from calib.estimation.registration import (
    FRAME_PARAMETER_NAMES,
    Registration,
    closed_form_frames,
)
from calib.mechanism.design import Design, Model, chain_size, parameter_names
from calib.mechanism.fk import forward_kinematics
from calib.mechanism.frames import Frames
from calib.mechanism.ik import residuals
from calib.observations.noise import PoseNoise, estimated_noise
from calib.observations.plausibility import check_consistent, check_quaternion_order
from calib.observations.poses import Measurements
from calib.statistics.leg_trends import leg_trend_messages
from calib.statistics.whiten import inverse_from_whitened

Array = NDArray[np.float64]
_HINT = (
    "the data do not fit the nominal design (swapped or mislabelled encoder columns, wrong "
    "units, wrong nominal?) or the noise figures weight them far from their real accuracy "
    "(a guessed orientation sigma? try --noise estimate)"
)


class PoseCampaign:
    """What every observation model of pose data shares (PoseObservations, and
    calib.estimation.chain_model.ChainObservations): frozen dataclasses of a campaign
    `measurements` weighted by a PoseNoise `noise`."""

    __dataclass_fields__: ClassVar[dict[str, Any]]
    measurements: Measurements
    noise: PoseNoise

    def __len__(self) -> int:
        return len(self.measurements)

    def weighting_note(self) -> str:
        return f"weighted by {self.noise.describe()}"

    def subset(self, rows: NDArray[np.intp]) -> Self:
        return dataclasses.replace(self, measurements=self.measurements.subset(rows))

    def with_noise(self, noise: PoseNoise) -> Self:
        return dataclasses.replace(self, noise=noise)

    def noise_from_sigmas(self, sigma: Array) -> PoseNoise:
        return estimated_noise(sigma)

    def trend_test(self) -> bool:
        return len(self) >= 3


@dataclass(frozen=True, eq=False)
class PoseObservations(PoseCampaign):
    """Full poses of the platform (base frame) or of a target (tracker frame, `tracker`).

    `what` names the data in identifiability errors, `source` in the covariance's.
    """

    reference: Design
    measurements: Measurements
    model: Model
    noise: PoseNoise
    tracker: bool = False
    source: str = "measurements"
    what: str = "measurements (joint GLS)"

    @property
    def names(self) -> tuple[str, ...]:
        return parameter_names(self.model) + (FRAME_PARAMETER_NAMES if self.tracker else ())

    @property
    def instrument_unknowns(self) -> int:
        return N_FRAME if self.tracker else 0

    def frame_columns(self) -> slice | None:
        return slice(self.model, self.model + N_FRAME) if self.tracker else None

    def linearise(self, estimate: Estimate, previous: Linearised | None = None) -> Linearisation:
        return linearise(
            estimate.design, self.measurements, self.model, self.noise, estimate.frames
        )

    def update(self, estimate: Estimate, step: Array) -> Estimate:
        model = self.model
        design = estimate.design.with_theta(estimate.design.to_theta(model) + step[:model])
        frames = estimate.frames
        return Estimate(design, None if frames is None else update_frames(frames, step[model:]))

    @cached_property
    def _basis(self) -> Array | None:
        return allowed_directions(self.reference, self.model, N_FRAME) if self.tracker else None

    def gauge_basis(self) -> Array | None:
        return self._basis

    def regauge(
        self, estimate: Estimate, previous: Linearised | None = None
    ) -> tuple[Estimate, Linearisation]:
        if estimate.frames is not None:
            G, H = gauge_transforms(estimate.design, self.reference)
            estimate = Estimate(
                design_in_gauge(estimate.design, G, H), frames_in_gauge(estimate.frames, G, H)
            )
        return estimate, self.linearise(estimate)

    def start(self) -> Estimate:
        if not self.tracker:
            return Estimate(self.reference)
        return Estimate(
            self.reference, register_frames(self.reference, self.measurements, self.noise).frames
        )

    def result_fields(self, estimate: Estimate, covariance: Array) -> dict[str, Any]:
        frames, m = estimate.frames, self.model
        return {
            "design": estimate.design,
            "frames": frames,
            "frame_covariance": None if frames is None else covariance[m:, m:],
            "noise": self.noise,
        }

    def divergence_hint(self) -> str:
        return _HINT

    def check_poses(self) -> None:
        check_distinct_poses(self.measurements, chain_size(self.model))

    def cofactors(self, lin: Linearised) -> Array:
        if not isinstance(lin, Linearisation):
            raise CalibError("pose cofactors: not a pose linearisation")
        return lin.cofactors()

    def trends(self, estimate: Estimate, alpha: float) -> tuple[str, ...]:
        if not self.trend_test():
            return ()
        lin = self.linearise(estimate)
        variance = np.diagonal(lin.cholesky @ np.swapaxes(lin.cholesky, -1, -2), axis1=1, axis2=2)
        return leg_trend_messages(
            lin.residuals, self.measurements.encoders, variance, self.model, alpha
        )

    def held_out_start(self) -> Estimate:
        """The reference and, in the tracker frame, the frames in closed form
        (calib.estimation.registration); the quaternion order checked first."""
        design, m = self.reference, self.measurements
        check_quaternion_order(design, m, self.source)
        frames = closed_form_frames(design, m, self.source) if self.tracker else None
        return Estimate(design, frames)

    def check_held_out(self, estimate: Estimate, lin: Linearised) -> None:
        """Poses in another unit or frame than the geometry's (InputError)."""
        check_consistent(estimate.design, self.measurements, self.source, estimate.frames)

    def held_out(
        self, estimate: Estimate, lin: Linearised, iterations: int, share: GeometryShare
    ) -> Holdout:
        """The leg residuals and, the pose model's own figure, the pose errors: forward
        kinematics of the measured legs against the measured pose (WorkspaceError naming
        the line of the first pose where it fails)."""
        design, m, frames = estimate.design, self.measurements, estimate.frames
        p, R = base_poses(m, frames)
        r = residuals(design, p, R, m.encoders)
        fk = forward_kinematics(design, m.encoders, p, R)
        return pose_holdout(r, fk, p, R, frames, lin.whitened, share, self.source)


def register_frames(
    design: Design,
    measurements: Measurements,
    noise: PoseNoise,
    options: SolverOptions | None = None,
    start: Frames | None = None,
    source: str = "measurements",
) -> Registration:
    """The frames of a campaign with `design` fixed: the closed-form start
    (calib.estimation.registration), then the core's Gauss-Newton on the frame columns
    only, each step halved while it raises the cost (residuals whitened by the current
    covariance), so a poor start cannot run away into degenerate poses."""
    opts = options or SolverOptions()
    frames = closed_form_frames(design, measurements, source) if start is None else start
    obs = PoseObservations(
        design, measurements, 36, noise, tracker=True, source=source,
        what=f"{source} (registration)",
    )  # fmt: skip
    found = register(obs, Estimate(design, frames), opts)
    lin = found.lin
    frames_found = found.estimate.frames
    if frames_found is None:
        raise CalibError(f"{source}: registration lost its frames")
    A = lin.whitened_jacobian[..., 36:].reshape(-1, N_FRAME)
    return Registration(
        frames_found,
        found.status,
        len(found.trace),
        float(np.sqrt(np.mean(lin.residuals**2))),
        inverse_from_whitened(A),
        lin.whitened,
    )
