"""What an instrument's registration gives `calib register` (calib.api_later.register):
the frames of a later campaign with the result's geometry fixed, for pose data (UPS and
PUS / RSS results alike, through the held-out observation model) and for point data."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.api_types import Result
from calib.errors import CalibError
from calib.estimation.core import register
from calib.estimation.geometry_share import EXACT, GeometryShare
from calib.estimation.held_out import HeldOut, PointRegistration, point_label
from calib.estimation.paper import SolverOptions
from calib.estimation.point_forward import N_TRACKER
from calib.estimation.problem import N_FRAME
from calib.estimation.result import Status
from calib.estimation.validation import HeldOutModel, campaign_share, evaluate
from calib.mechanism import design as geometry

TARGETS_NEEDED = "point measurements need the target positions"
# The result's model and geometry variances (calib.estimation.validation.geometry_variances).
Variances = tuple[int, NDArray[np.float64], NDArray[np.float64] | None] | None


@dataclass(frozen=True, eq=False)
class Registered:
    """What an instrument's registration gives the one register flow.

    Attributes:
        frames: the result JSON's frame fields. whitened, residuals: (n, d) [m] at the
        registered frame. unknowns: the frame's. label: a residual column's name.
        what: "leg", "chain" (PUS, RSS) or "point". share: the geometry's own
        uncertainty. figures: the "registration" entry's fit figures. head: the summary's
        first line.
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
    result: Result, obs: HeldOutModel[Any, HeldOut], variances: Variances
) -> Registered:
    """The frames of a pose campaign, UPS or chain data alike: the observation model's
    closed-form start (HeldOutModel.held_out_start, its guards passed), the one core's
    registration on the frame columns, the guards at the registered frames (poses in
    another unit or frame make the registration fail: the cause is named first), the
    geometry's share from the result's std."""
    source = obs.source
    found = register(obs, obs.held_out_start(), SolverOptions())
    obs.check_held_out(found.estimate, found.lin)
    iterations, lin = len(found.trace), found.lin
    if found.status != Status.CONVERGED:
        raise CalibError(f"{source}: registration did not converge in {iterations} steps")
    share = EXACT if variances is None else campaign_share(obs, found.estimate, variances)
    frames = found.estimate.frames
    if frames is None:
        raise CalibError(f"{source}: registration lost its frames")
    rms = float(np.sqrt(np.mean(lin.residuals**2)))
    what = "leg" if isinstance(result.design.geometry, geometry.Design) else "chain"
    head = (
        f"registered the frames of {len(obs)} poses with the geometry of "
        f"{result.design.source} fixed: {iterations} iterations, {what} residual RMS "
        f"{rms * 1e6:.4g} um"
    )
    figures = {"iterations": iterations, "residual_rms": rms}
    return Registered(
        frames.to_dict(), lin.whitened, lin.residuals, N_FRAME,
        lambda c: f"{what} {c + 1}", what, share, figures, head,
    )  # fmt: skip


def point_registration(
    result: Result, obs: HeldOutModel[Any, Any], variances: Variances
) -> Registered:
    """base_in_tracker of a point campaign, UPS or chain data alike, with the geometry and
    the targets fixed: the one held-out flow (calib.estimation.validation.evaluate) on the
    point observation model in the tracker frame (a Kabsch fit of the points predicted by
    forward kinematics, then the core's Gauss-Newton on the six frame columns only)."""
    reg = evaluate(obs, variances)
    if not isinstance(reg, PointRegistration):
        raise CalibError(f"{obs.source}: not a point campaign")
    return points_registered(result, len(obs), reg)


def points_registered(result: Result, poses: int, reg: PointRegistration) -> Registered:
    """What a point registration of `poses` poses gives the one register flow."""
    figures = reg.to_dict()
    frames = {"base_in_tracker": figures.pop("base_in_tracker")}
    head = (
        f"registered the tracker of {poses} poses with the geometry and targets of "
        f"{result.design.source} fixed: point residual RMS {reg.rms * 1e6:.4g} um"
    )
    return Registered(
        frames, reg.whitened, reg.residuals, N_TRACKER, point_label, "point",
        reg.share or EXACT, figures, head,
    )  # fmt: skip
