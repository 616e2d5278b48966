"""The efficient estimator on pose data: iterated generalised least squares (calib.estimation.core).

All 36, 42 or 48 parameters (and, with a tracker in its own frame, the two measuring
frames) are solved jointly: the pose noise correlates the six legs' residuals of one pose
(see calib.estimation.problem), so each pose's residual vector is whitened by its 6x6 covariance
C_j, re-evaluated at the current estimate, and a Gauss-Newton step minimises
sum_j r_j^T C_j^-1 r_j. The parameter covariance reported is the inverse Fisher
information at the solution: it attains the Cramer-Rao bound.

With the frames free, twelve directions are not observable (calib.estimation.gauge): every step is
taken in the subspace U of steps that keep the gauge conditions, which are linear, so
the iterates stay exactly in the gauge of the nominal design; the covariance is then
`U (U^T F U)^-1 U^T`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError
from calib.estimation.core import gauss_newton_step as gauss_newton_step
from calib.estimation.core import identify
from calib.estimation.core import weighted_system as weighted_system
from calib.estimation.gls_large import CHUNK, LARGE, identify_gls_large
from calib.estimation.paper import SolverOptions, check_distinct_poses
from calib.estimation.pose_model import PoseObservations
from calib.estimation.problem import linearise
from calib.estimation.result import IdentificationResult
from calib.mechanism.design import Design, Model, chain_size, check_model
from calib.mechanism.frames import check_frame
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements

__all__ = [
    "gauss_newton_step",
    "identify_gls",
    "minimum_poses",
    "weighted_system",
    "whitened_problem",
]

Array = NDArray[np.float64]


def whitened_problem(
    design: Design, measurements: Measurements, noise: PoseNoise, model: Model
) -> tuple[Array, Array, Array]:
    """Residuals r (n, 6) [m], whitened residuals (n, 6), whitened Jacobian (n, 6, model)."""
    lin = linearise(design, measurements, model, noise)
    return lin.residuals, lin.whitened, lin.whitened_jacobian


def identify_gls(
    nominal: Design,
    measurements: Measurements,
    model: Model = 36,
    noise: PoseNoise | None = None,
    options: SolverOptions | None = None,
    frame: str = "base",
    chunk: int | None = None,
) -> IdentificationResult:
    """Identify the geometry by iterated generalised least squares (efficient estimator).

    Args:
        nominal: starting geometry (and, with frame "tracker", the gauge reference).
        measurements: n poses with encoder readings.
        model: 36 (joints), 42 (and leg offsets) or 48 (and leg scales).
        noise: the measurement noise the residuals are weighted by (required: without it
            the weighting is undefined; callers decide and report what they assume).
        options: stopping rules.
        frame: "base" (poses of the platform frame in the base frame) or "tracker" (poses
            of a target frame in the tracker's frame: both frames identified too, from a
            closed-form start, calib.estimation.registration).
        chunk: poses per chunk of accumulated normal equations (calib.estimation.gls_large); None:
            chunks from calib.estimation.gls_large.LARGE poses on, the dense QR path below; 0:
            dense.

    Raises IdentifiabilityError when the poses cannot determine some parameter direction
    and CalibError when the noise cannot weight the residuals.
    """
    check_model(model)
    check_frame(frame)
    if noise is None:
        raise CalibError(
            "noise: the GLS estimator needs the tracker and encoder noise to weight by"
        )
    noise.require_weighting()
    opts = options or SolverOptions()
    check_distinct_poses(measurements, minimum_poses(model, frame))
    obs = PoseObservations(nominal, measurements, model, noise, tracker=frame == "tracker")
    if chunk or (chunk is None and len(measurements) >= LARGE):
        start = obs.start()
        return identify_gls_large(
            nominal, (start.design, start.frames), measurements, model, noise, opts,
            chunk or CHUNK,
        )  # fmt: skip
    return identify(obs, opts)


def minimum_poses(model: Model, frame: str) -> int:
    """Distinct poses needed: each pose gives one equation per chain, so at least the
    per-chain parameter count (the frames add 12 unknowns to 6 equations per pose, less
    the 12 gauge directions, so the count is the same in the tracker frame)."""
    check_frame(frame)
    return chain_size(model)
