"""What an instrument's registration gives `calib register` (calib.api_later.register):
the frames of a later campaign with the result's geometry fixed, for pose data on UPS and
on PUS / RSS results, and for point data."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.api_types import Result
from calib.errors import CalibError
from calib.estimation.chain_validation import chain_point_registration, chain_registration
from calib.estimation.geometry_share import EXACT, GeometryShare
from calib.estimation.held_out import PointRegistration, point_label
from calib.estimation.point_forward import N_TRACKER
from calib.estimation.point_register import register_points
from calib.estimation.pose_model import PoseObservations, register_frames
from calib.estimation.problem import N_FRAME, Estimate, base_poses
from calib.estimation.result import Status
from calib.estimation.validation import campaign_share
from calib.mechanism import design as geometry
from calib.mechanism.design import Model
from calib.mechanism.ik import residuals
from calib.observations.noise import PoseNoise
from calib.observations.plausibility import check_consistent, check_quaternion_order
from calib.observations.points import PointMeasurements, PointNoise
from calib.observations.poses import Measurements

TARGETS_NEEDED = "point measurements need the target positions"
# The result's model and geometry variances (calib.estimation.validation.geometry_variances).
Variances = tuple[Model, NDArray[np.float64], NDArray[np.float64] | None] | None


@dataclass(frozen=True, eq=False)
class Registered:
    """What an instrument's registration gives the one register flow.

    Attributes:
        frames: the result JSON's frame fields. whitened, residuals: (n, d) [m] at the
        registered frame. unknowns: the frame's. label: a residual column's name.
        what: "leg" or "point". share: the geometry's own uncertainty. figures: the
        "registration" entry's fit figures. head: the summary's first line.
    """

    frames: dict[str, Any]
    whitened: NDArray[np.float64]
    residuals: NDArray[np.float64]
    unknowns: int
    label: Callable[[int], str]
    what: str
    share: GeometryShare
    figures: dict[str, Any]
    head: str


def pose_registration(
    result: Result, m: Measurements, noise: PoseNoise, source: str, variances: Variances
) -> Registered:
    """The frames of a pose campaign (calib.estimation.pose_model.register_frames)."""
    design = result.design.ups_geometry("register")
    check_quaternion_order(design, m, source)
    reg = register_frames(design, m, noise, source=source)
    # Poses in another unit or frame make the registration fail: name the cause first.
    check_consistent(design, m, source, reg.frames)
    if reg.status != Status.CONVERGED:
        raise CalibError(f"{source}: registration did not converge in {reg.iterations} steps")
    share = EXACT
    if variances is not None:
        obs = PoseObservations(design, m, variances[0], noise, True, source)
        share = campaign_share(obs, Estimate(design, reg.frames), variances)
    p, R = base_poses(m, reg.frames)
    head = (
        f"registered the frames of {len(m)} poses with the geometry of "
        f"{result.design.source} fixed: {reg.iterations} iterations, leg residual RMS "
        f"{reg.residual_rms * 1e6:.4g} um"
    )
    figures = {"iterations": reg.iterations, "residual_rms": reg.residual_rms}
    return Registered(
        reg.frames.to_dict(), reg.whitened, residuals(design, p, R, m.encoders), N_FRAME,
        lambda c: f"leg {c + 1}", "leg", share, figures, head,
    )  # fmt: skip


def chain_registered(result: Result, m: Measurements, noise: PoseNoise, source: str) -> Registered:
    """The frames of a pose campaign on a PUS or RSS result (calib.estimation.chain_validation)."""
    design = result.design.geometry
    if isinstance(design, geometry.Design):
        raise CalibError(f"{source}: a UPS result is registered by its legs, not its chains")
    reg, leg_r, share = chain_registration(design, result.content, m, noise, source)
    if reg.status != Status.CONVERGED:
        raise CalibError(f"{source}: registration did not converge in {reg.iterations} steps")
    head = (
        f"registered the frames of {len(m)} poses with the geometry of "
        f"{result.design.source} fixed: {reg.iterations} iterations, chain residual RMS "
        f"{reg.residual_rms * 1e6:.4g} um"
    )
    figures = {"iterations": reg.iterations, "residual_rms": reg.residual_rms}
    return Registered(
        reg.frames.to_dict(), reg.whitened, leg_r, N_FRAME, lambda c: f"leg {c + 1}", "leg",
        share, figures, head,
    )  # fmt: skip


def point_registration(
    result: Result, m: PointMeasurements, noise: PointNoise, source: str, variances: Variances
) -> Registered:
    """base_in_tracker of a point campaign (the one held-out flow's registration)."""
    targets = result.design.require_targets(TARGETS_NEEDED)
    reg = register_points(
        result.design.ups_geometry("register"), targets, m, noise, source, variances
    )
    return points_registered(result, m, reg)


def chain_point_registered(
    result: Result, m: PointMeasurements, noise: PointNoise, source: str
) -> Registered:
    """base_in_tracker of a point campaign on a PUS or RSS result
    (calib.estimation.chain_validation.chain_point_registration)."""
    design = result.design.geometry
    if isinstance(design, geometry.Design):
        raise CalibError(f"{source}: a UPS result is registered by point_registration")
    targets = result.design.require_targets(TARGETS_NEEDED)
    reg = chain_point_registration(design, result.content, targets, m, noise, source)
    return points_registered(result, m, reg)


def points_registered(result: Result, m: PointMeasurements, reg: PointRegistration) -> Registered:
    """What a point registration gives the one register flow."""
    figures = reg.to_dict()
    frames = {"base_in_tracker": figures.pop("base_in_tracker")}
    head = (
        f"registered the tracker of {len(m)} poses with the geometry and targets of "
        f"{result.design.source} fixed: point residual RMS {reg.rms * 1e6:.4g} um"
    )
    return Registered(
        frames, reg.whitened, reg.residuals, N_TRACKER, point_label, "point",
        reg.share or EXACT, figures, head,
    )  # fmt: skip
