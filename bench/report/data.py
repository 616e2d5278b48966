"""What a calibration report shows, from files alone: `build_report`.

Any calibration (a bench run's files or a real machine's): the nominal JSON, the result
JSON, the calibration campaign and held-out campaigns, pose or point CSVs, base or
tracker frame, models 36/42/48. Each campaign is evaluated as `calib validate` does
(calib.estimation.validation.evaluate, the one held-out flow): before (the nominal) and
after (the result), the campaign's frames registered to each geometry in the tracker
frame. The weighting noise is the one `calib validate` would take without options
(calib.estimation.noise_source.campaign_noise: the campaign's sidecar, else the result's stated
noise, else assumed). Poses of the calibration campaign that stand out after
calibration (calib.estimation.validation.standing_out_poses) or that the identification rejected
(`outlier_rows`) are marked, by their line in the file.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.errors import InputError
from calib.estimation.geometry_share import EXACT
from calib.estimation.held_out import Holdout, PointRegistration
from calib.estimation.noise_source import NoiseComponents, campaign_noise, resolve_noise
from calib.estimation.point_forward import N_TRACKER
from calib.estimation.point_problem import PointObservations
from calib.estimation.point_procedure import POINT_NOISE
from calib.estimation.pose_model import PoseObservations
from calib.estimation.problem import N_FRAME, base_poses
from calib.estimation.procedure import POSE_NOISE
from calib.estimation.validation import (
    HeldOutModel,
    evaluate,
    geometry_variances,
    standing_out_poses,
    validate_warnings,
)
from calib.files.design_json import read_design, read_frames, read_targets
from calib.files.textfile import read_json
from calib.mechanism.design import Design, Model, as_model
from calib.mechanism.fk import forward_kinematics
from calib.mechanism.frames import Frames, Transform
from calib.observations.plausibility import check_not_a_plan
from calib.observations.points import PointMeasurements, is_point_file, read_point_csv
from calib.observations.poses import Measurements, metadata_path, read_csv
from calib.statistics.adequacy import Adequacy

Array = NDArray[np.float64]
Evaluation = Holdout | PointRegistration


@dataclass(frozen=True, eq=False)
class Campaign:
    """One campaign evaluated before and after calibration.

    Attributes:
        source: the CSV. measurements: what it holds.
        before, after: the nominal's and the result's evaluation (residuals (n, 6) legs
            or (n, 3m) points [m]; pose errors (n, 6) [m, rad] for pose data).
        positions, rotations: (n, 3) [m], (n, 3, 3): the platform in the base frame at
            the result (the registered frames; forward kinematics for point data).
        noise_kind: calib.estimation.noise_source's word for the noise it was weighed by.
        fit: the held-out adequacy test of `after` (None: noise not stated, or the
            calibration campaign, whose residuals made the result). warnings: as validate's.
    """

    source: str
    measurements: Measurements | PointMeasurements
    before: Evaluation
    after: Evaluation
    positions: Array
    rotations: Array
    noise_origin: str
    noise_kind: str
    fit: Adequacy | None
    warnings: tuple[str, ...]

    @property
    def residuals_before(self) -> Array:
        return _residuals(self.before)

    @property
    def residuals_after(self) -> Array:
        return _residuals(self.after)


def _residuals(e: Evaluation) -> Array:
    return e.leg_residuals if isinstance(e, Holdout) else e.residuals


@dataclass(frozen=True, eq=False)
class ReportData:
    """Everything the report draws (module docstring).

    Attributes:
        nominal, identified: the two geometries. model: 36, 42 or 48. frame: "base" or
            "tracker". points: point measurements (a laser tracker's reflectors).
        result: the result JSON as read. result_path, nominal_path: the files.
        frames: the result's frames (tracker frame, pose data), or None.
        base_in_tracker: the result's tracker frame (point data in the tracker frame).
        targets: name ("nominal", "identified") -> (m, 3) reflectors [m] (point data).
        calibration: the calibration campaign; held_out: the held-out ones.
        outliers: row indices (0-based) of the calibration campaign that stand out after
            calibration or were rejected by the identification; rejected: the latter.
    """

    nominal: Design
    identified: Design
    model: Model
    frame: str
    points: bool
    result: dict[str, Any]
    result_path: str
    nominal_path: str
    frames: Frames | None
    base_in_tracker: Transform | None
    targets: dict[str, Array]
    calibration: Campaign
    held_out: tuple[Campaign, ...]
    outliers: NDArray[np.intp]
    rejected: NDArray[np.intp]


def _result(path: str) -> tuple[dict[str, Any], Model, str]:
    data = read_json(path)
    if not isinstance(data, dict) or "model" not in data or "parameter_std" not in data:
        raise InputError(
            f"{path}: not an identification result (no fields model and parameter_std; "
            "give the JSON that calib identify wrote)"
        )
    model = data["model"]
    if isinstance(model, bool) or not isinstance(model, int):
        raise InputError(f"{path}: field model: expected 36, 42 or 48, got {model!r}")
    frame = data.get("frame", "base")
    if frame not in ("base", "tracker"):
        raise InputError(f"{path}: field frame: expected base or tracker, got {frame!r}")
    return data, as_model(model), str(frame)


def _targets(path: str, what: str) -> Array:
    targets = read_targets(path)
    if targets is None:
        raise InputError(
            f"{path}: no field targets: point measurements need the {what} target positions "
            "(platform frame, m)"
        )
    return np.array(targets, dtype=float)


def _campaign(
    source: str, nominal: Design, identified: Design, targets: dict[str, Array], frame: str,
    data: dict[str, Any], result_path: str, held_out: bool,
) -> Campaign:  # fmt: skip
    """One campaign through the one held-out flow; point data when `targets` are given."""
    m: Measurements | PointMeasurements = read_point_csv(source) if targets else read_csv(source)
    check_not_a_plan(m.metadata, source)
    components: NoiseComponents[Any, Any] = POINT_NOISE if targets else POSE_NOISE
    side = str(metadata_path(source))
    resolved = resolve_noise(components, m, m.metadata, side, (None, None, None))
    choice, kind = campaign_noise(resolved, (None, None, None), m.metadata, data, result_path)
    variances = geometry_variances(data) if held_out else None
    model: Model = 36 if variances is None else as_model(variances[0])
    tracker, noise = frame == "tracker", choice.noise

    def observations(design: Design, which: str, model: Model) -> HeldOutModel[Any, Evaluation]:
        if isinstance(m, PointMeasurements):
            return PointObservations(design, m, model, noise, targets[which], tracker, source)
        return PoseObservations(design, m, model, noise, tracker, source)

    after = evaluate(observations(identified, "identified", model), variances)
    before = evaluate(observations(nominal, "nominal", 36))
    fit: Adequacy | None = None
    warnings: tuple[str, ...] = ()
    if held_out:
        stated = not choice.assumed and kind != "assumed"
        found, listed = validate_warnings(before, after, frame, stated)
        fit, warnings = found, tuple(w.message for w in listed)
    if isinstance(after, Holdout) and isinstance(m, Measurements):
        p, R = base_poses(m, after.frames)  # the measured poses, in the registered frames
    else:
        fk = forward_kinematics(identified, m.encoders)  # points measure no pose
        p, R = fk.positions, fk.rotations
    return Campaign(source, m, before, after, p, R, choice.origin, kind, fit, warnings)


def build_report(
    nominal_path: str, result_path: str, measurements: str, held_out: list[str]
) -> ReportData:
    """Read and evaluate everything (module docstring); InputError names a bad file."""
    # The geometries first: a PUS or RSS file is named as such before its result fields.
    nominal = read_design(nominal_path)
    identified = read_design(result_path)
    data, model, frame = _result(result_path)
    points = is_point_file(measurements)
    for path in held_out:
        if is_point_file(path) != points:
            kinds = ("point", "pose") if points else ("pose", "point")
            raise InputError(
                f"{path}: a {kinds[1]} CSV, but the calibration campaign {measurements} is a "
                f"{kinds[0]} CSV: held-out campaigns must be measured like it"
            )
    targets: dict[str, Array] = {}
    if points:
        targets = {"nominal": _targets(nominal_path, "nominal"),
                   "identified": _targets(result_path, "identified")}  # fmt: skip
    campaigns = [
        _campaign(path, nominal, identified, targets, frame, data, result_path, k > 0)
        for k, path in enumerate([measurements, *held_out])
    ]
    calibration = campaigns[0]
    unknowns = (N_TRACKER if points else N_FRAME) if frame == "tracker" else 0
    whitened = calibration.after.whitened
    flagged = np.zeros(0, dtype=np.intp)
    if whitened is not None:
        share = calibration.after.share or EXACT
        flagged = standing_out_poses(whitened, unknowns, share)[0]
    rejected = [r - 1 for r in data.get("outlier_rows", []) if isinstance(r, int)]
    n = len(calibration.measurements)
    dropped = np.array([r for r in rejected if 0 <= r < n], dtype=np.intp)
    outliers = np.union1d(flagged, dropped).astype(np.intp)
    frames = None if points else read_frames(result_path)
    base_in_tracker = None
    if points and frame == "tracker":
        tracker = read_frames(result_path)
        base_in_tracker = None if tracker is None else tracker.base_in_tracker
    return ReportData(
        nominal, identified, model, frame, points, data, result_path, nominal_path, frames,
        base_in_tracker, targets, calibration, tuple(campaigns[1:]), outliers, dropped,
    )  # fmt: skip
