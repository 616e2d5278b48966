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
from calib.estimation.chain_model import ChainEstimate, ChainObservations, register_chain_frames
from calib.estimation.geometry_share import EXACT, GeometryShare
from calib.estimation.held_out import point_label
from calib.estimation.point_forward import N_TRACKER
from calib.estimation.point_register import register_points
from calib.estimation.pose_model import PoseObservations, register_frames
from calib.estimation.problem import N_FRAME, Estimate, base_poses
from calib.estimation.result import Status
from calib.estimation.validation import campaign_share, geometry_variances
from calib.mechanism import design as geometry
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.design import as_model
from calib.mechanism.ik import residuals
from calib.observations.noise import PoseNoise
from calib.observations.plausibility import check_consistent, check_quaternion_order
from calib.observations.points import PointMeasurements, PointNoise
from calib.observations.poses import Measurements

TARGETS_NEEDED = "point measurements need the target positions"
# The result's model and geometry variances (calib.estimation.validation.geometry_variances).
Variances = tuple[int, NDArray[np.float64], NDArray[np.float64] | None] | None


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
        obs = PoseObservations(design, m, as_model(variances[0]), noise, True, source)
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
    """The frames of a pose campaign on a PUS or RSS result: the chains' FK, the closed
    form and the one core's registration (calib.estimation.chain_model), the geometry's
    share from the result's std."""
    design = result.design.geometry
    if isinstance(design, geometry.Design):
        raise CalibError(f"{source}: a UPS result is registered by its legs, not its chains")
    model = result.content.get("model")
    chains = chains_of(design, None if model is None else int(model))
    obs = ChainObservations(chains, m, noise, True, source, what=f"{source} (registration)")
    reg = register_chain_frames(obs)
    at = ChainEstimate(chains, reg.frames)
    variances = geometry_variances(result.content, result.design.source)
    share = EXACT if variances is None else campaign_share(obs, at, variances)
    if reg.status != Status.CONVERGED:
        raise CalibError(f"{source}: registration did not converge in {reg.iterations} steps")
    head = (
        f"registered the frames of {len(m)} poses with the geometry of "
        f"{result.design.source} fixed: {reg.iterations} iterations, chain residual RMS "
        f"{reg.residual_rms * 1e6:.4g} um"
    )
    figures = {"iterations": reg.iterations, "residual_rms": reg.residual_rms}
    return Registered(
        reg.frames.to_dict(), reg.whitened, obs.linearise(at).residuals, N_FRAME,
        lambda c: f"leg {c + 1}", "leg",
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
