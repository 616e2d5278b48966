"""Later campaigns of a point tracker: re-register the tracker, validate on held-out poses.

Registration: the geometry and the targets fixed (a calibration result), only
`base_in_tracker` is found: a Kabsch fit of the points predicted by forward kinematics
to the measured ones, then the one core's Gauss-Newton (calib.estimation.core) on the
point observation model with a basis of the six frame columns only, as pose data's
registration (calib.estimation.pose_model.register_frames). Validation: the RMS of the
point residuals (measured minus predicted) after that registration, per target.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.errors import ConvergenceError
from calib.estimation.core import register
from calib.estimation.gauge import kabsch
from calib.estimation.geometry_share import EXACT, GeometryShare
from calib.estimation.paper import SolverOptions
from calib.estimation.point_forward import N_TRACKER, point_linearise
from calib.estimation.point_problem import PointEstimate, PointObservations
from calib.estimation.result import Status
from calib.estimation.validation import campaign_share
from calib.files.textfile import csv_line
from calib.mechanism.design import Design, Model
from calib.mechanism.fk import forward_kinematics
from calib.mechanism.frames import Transform
from calib.observations.plausibility import check_point_misfit
from calib.observations.points import PointMeasurements, PointNoise

Array = NDArray[np.float64]


def point_label(column: int) -> str:
    """A point residual column named: "target 2 y"."""
    return f"target {column // 3 + 1} {'xyz'[column % 3]}"


@dataclass(frozen=True, eq=False)
class PointRegistration:
    """base_in_tracker of a campaign, its point residuals (n, 3m) [m] and whitened ones."""

    base_in_tracker: Transform
    iterations: int
    residuals: Array
    whitened: Array
    share: GeometryShare | None = None

    what = "point"

    @property
    def rms(self) -> float:
        return float(np.sqrt(np.mean(self.residuals**2)))

    def label(self, column: int) -> str:
        """A point residual column named: "target 2 y"."""
        return point_label(column)

    def frame_unknowns(self, frame: str) -> int:
        """The frame parameters the registration fitted to these residuals."""
        return N_TRACKER if frame == "tracker" else 0

    def to_dict(self) -> dict[str, Any]:
        k = self.residuals.shape[1] // 3
        per = np.sqrt(np.mean(self.residuals.reshape(-1, k, 3) ** 2, axis=(0, 2)))
        return {
            "point_rms_m": self.rms,
            "point_rms_per_target_m": per.tolist(),
            "point_max_abs_m": float(np.abs(self.residuals).max()),
            "base_in_tracker": self.base_in_tracker.to_dict(),
        }


def register_points(
    design: Design,
    targets: Array,
    m: PointMeasurements,
    noise: PointNoise,
    source: str = "point measurements",
) -> PointRegistration:
    """base_in_tracker with the geometry and targets fixed (module docstring)."""
    fk = forward_kinematics(design, m.encoders)
    if not np.all(fk.ok):
        row = int(np.flatnonzero(~fk.ok)[0])
        raise ConvergenceError(
            f"{source}: line {csv_line(row)}: forward kinematics of the encoder readings fails"
        )
    world = np.einsum("nab,kb->nka", fk.rotations, targets) + fk.positions[:, None, :]
    start = PointEstimate(design, kabsch(world.reshape(-1, 3), m.points.reshape(-1, 3)), targets)
    model: Model = 36  # theta's columns are not used: only the frame moves
    obs = PointObservations(design, m, model, noise, targets, True, source)
    at_start = obs.linearise(start).residuals
    check_point_misfit(design, at_start, "tracker", source, "the nominal design", " at the start")
    found = register(obs, start, SolverOptions())
    tb = found.estimate.base_in_tracker
    if found.status != Status.CONVERGED or tb is None:
        raise ConvergenceError(f"{source}: registering the tracker did not converge")
    return PointRegistration(tb, len(found.trace), found.lin.residuals, found.lin.whitened)


def evaluate_points(
    design: Design,
    targets: Array,
    m: PointMeasurements,
    frame: str,
    noise: PointNoise,
    source: str,
) -> PointRegistration:
    """Point residuals of `design` and `targets` on the campaign, re-registered in the
    tracker frame (in the base frame: as measured)."""
    if frame == "tracker":
        return register_points(design, targets, m, noise, source)  # checks its start's fit
    lin = point_linearise(design, targets, None, m, 36, noise)
    check_point_misfit(design, lin.residuals, frame, source, "the geometry")
    return PointRegistration(Transform.identity(), 0, lin.residuals, lin.whitened)


def point_share(
    design: Design,
    targets: Array,
    m: PointMeasurements,
    reg: PointRegistration,
    frame: str,
    noise: PointNoise,
    variances: tuple[Model, Array, Array | None] | None,
) -> GeometryShare:
    """The GeometryShare of a point campaign (calib.estimation.validation.campaign_share)."""
    if variances is None:
        return EXACT
    tracker = frame == "tracker"
    obs = PointObservations(design, m, variances[0], noise, targets, tracker)
    estimate = PointEstimate(design, reg.base_in_tracker if tracker else None, targets)
    return campaign_share(obs, estimate, variances)


def with_share(
    design: Design,
    targets: Array,
    m: PointMeasurements,
    reg: PointRegistration,
    frame: str,
    noise: PointNoise,
    variances: tuple[Model, Array, Array | None] | None,
) -> PointRegistration:
    """`reg` with its GeometryShare (point_share)."""
    share = point_share(design, targets, m, reg, frame, noise, variances)
    return PointRegistration(
        reg.base_in_tracker, reg.iterations, reg.residuals, reg.whitened, share
    )


def format_point_holdout(
    before: PointRegistration | None, after: PointRegistration, title: str
) -> str:
    """Before/after point residual RMS per target [mm]."""
    k = after.residuals.shape[1] // 3
    lines = [
        title,
        f"{'':28}" + "".join(f"{'target ' + str(t + 1):>11}" for t in range(k)) + f"{'all':>11}",
    ]
    for name, r in (("before", before), ("after", after)):
        if r is None:
            continue
        per = np.sqrt(np.mean(r.residuals.reshape(-1, k, 3) ** 2, axis=(0, 2)))
        lines.append(
            f"{'point residual RMS [mm] ' + name:<28}"
            + "".join(f"{v * 1e3:11.4f}" for v in per)
            + f"{r.rms * 1e3:11.4f}"
        )
    return "\n".join(lines)
