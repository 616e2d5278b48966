"""The report's recording: what `python -m bench report` logs (bench.recording.report).

Calibration poses are poses 0..n-1 of the `pose` timeline, the held-out campaigns'
follow in the order given. The scene is drawn in the identified base frame (the result's
gauge): the platform at each pose where the result and the registered frames put it,
the tracker's readings where it measured them. Only bench.recording imports rerun; it is
imported here when the recording is written.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from bench.report.covariance import point_covariance, pose_covariance, std_mismatch
from bench.report.data import Campaign, ReportData
from bench.report.text import outlier_lines, parameters_text, summary_text
from calib.estimation.held_out import Holdout
from calib.observations.points import PointMeasurements
from calib.observations.poses import Measurements

Array = NDArray[np.float64]
MAP_PER_AXIS = 7


def _covariance(data: ReportData) -> tuple[Array | None, str]:
    """The parameters' covariance (bench.report.covariance) and a line saying how it
    compares with the result's std."""
    c = data.calibration
    kept = np.setdiff1d(np.arange(len(c.measurements)), data.rejected)
    if isinstance(c.measurements, Measurements):
        cov = pose_covariance(data.nominal, data.identified, data.frames, c.measurements,
                              data.model, data.result, kept)  # fmt: skip
    else:
        cov = point_covariance(data.nominal, data.identified, data.targets["identified"],
                               data.base_in_tracker, c.measurements, data.model, data.result,
                               kept)  # fmt: skip
    if cov is None or not np.all(np.isfinite(cov)):
        return None, "accuracy map: none (the calibration poses do not determine the parameters)"
    mismatch = std_mismatch(cov, data.result)
    note = "accuracy map: from the covariance of the calibration poses at the result" + (
        "" if mismatch is None else f" (its std within {mismatch:.1%} of the result's)"
    )
    if data.frame == "tracker":
        note += (
            "; the pose std there are in the identified base frame, which the joints' std "
            "leave uncertain too: held-out errors, relative to re-registered frames, are smaller"
        )
    return cov, note


def _held_out_rows(data: ReportData) -> tuple[Array, Array, Array, Array, Array]:
    """Held-out positions (N, 3), rotations (N, 3, 3), pose errors before and after
    (N, 6) [m, rad] (empty for point data) and residuals after (N, k) [m], stacked."""
    campaigns = data.held_out
    p = np.concatenate([c.positions for c in campaigns])
    R = np.concatenate([c.rotations for c in campaigns])
    before = [c.before.pose_errors for c in campaigns if isinstance(c.before, Holdout)]
    after = [c.after.pose_errors for c in campaigns if isinstance(c.after, Holdout)]
    empty = np.zeros((0, 6))
    return (p, R, np.concatenate(before) if before else empty,
            np.concatenate(after) if after else empty,
            np.concatenate([c.residuals_after for c in campaigns]))  # fmt: skip


def _rms(campaigns: tuple[Campaign, ...], when: str, points: bool) -> Array:
    r = np.concatenate([getattr(c, f"residuals_{when}") for c in campaigns])
    if points:  # per reflector, over its three coordinates
        out: Array = np.sqrt(np.mean(r.reshape(r.shape[0], -1, 3) ** 2, axis=(0, 2)))
        return out
    rms: Array = np.sqrt(np.mean(r**2, axis=0))
    return rms


def record_report(path: Path, data: ReportData) -> dict[str, int]:
    """Log the report into the `.rrd` at `path`; rows logged per entity."""
    from bench.recording.accuracy import workspace_accuracy
    from bench.recording.recorder import TRACKER_FRAME
    from bench.recording.report import ReportRecorder

    cal, model = data.calibration, data.model
    n = len(cal.measurements)
    covariance, note = _covariance(data)
    tracker = data.frame == "tracker"
    seen_in = f"{TRACKER_FRAME}/identified" if tracker else "world"
    with ReportRecorder(path) as rec:
        rec.log_text("report", summary_text(data, note))
        rec.log_text("parameters", parameters_text(data))
        rec.log_geometry(data.nominal, data.identified)
        if data.frames is not None:
            stand = data.frames.base_in_tracker.inverse()
            marker = data.frames.marker_in_platform
            rec.log_tracker_frames({"identified": (stand.position, stand.rotation)},
                                   {"identified": (marker.position, marker.rotation)})  # fmt: skip
        if data.base_in_tracker is not None:
            stand = data.base_in_tracker.inverse()
            rec.log_tracker_frames({"identified": (stand.position, stand.rotation)}, {})
        m = cal.measurements
        if isinstance(m, Measurements):
            measured = f"{seen_in}/measured" if tracker else "world/tracker"
            rec.log_poses(0, data.identified, cal.positions, cal.rotations, None,
                          m.positions, m.rotations, measured_entity=measured)  # fmt: skip
            rec.log_measured_cloud(m.positions, entity=f"{measured}_all")
        elif isinstance(m, PointMeasurements):
            rec.log_poses(0, data.identified, cal.positions, cal.rotations)
            rec.log_point_readings(0, m.points, None, f"{seen_in}/points")
            rec.log_targets(data.targets)
        trace = data.result.get("trace") or []
        if trace:
            rec.log_iterations([t["residual_rms"] for t in trace], [t["step_norm"] for t in trace])
        rec.log_residual_series(0, cal.residuals_before, cal.residuals_after, data.points)
        if not data.points:
            marked = outlier_lines(data)
            name = f"outliers: {marked}" if marked else ""
            rec.log_leg_charts(m.encoders, cal.residuals_before, cal.residuals_after,
                               data.outliers.tolist(), name)  # fmt: skip
        if data.held_out:
            p, R, e_before, e_after, _ = _held_out_rows(data)
            rec.log_poses(n, data.identified, p, R, label="held-out ")
            first = n
            for c in data.held_out:
                rec.log_residual_series(first, c.residuals_before, c.residuals_after, data.points)
                first += len(c.measurements)
            if e_after.size:
                rec.log_validation("held_out", n, p, e_before, e_after)
            width = cal.residuals_after.shape[1] // (3 if data.points else 1)
            rec.log_held_out_rms([f"{k + 1}" for k in range(width)],
                                 _rms(data.held_out, "before", data.points),
                                 _rms(data.held_out, "after", data.points),
                                 "reflector" if data.points else "leg")  # fmt: skip
        std = np.array([v if isinstance(v, (int, float)) else np.nan
                        for v in data.result.get("parameter_std", [])], float)  # fmt: skip
        lengths = min(model, 42)
        change = (data.identified.to_theta(model) - data.nominal.to_theta(model))[:lengths]
        rec.log_parameter_bars(change, np.nan_to_num(std[:lengths]))
        if covariance is not None:
            # The grid spans the calibration poses' positions (95 % of them along each axis)
            # about their mean.
            spread = cal.positions - cal.positions.mean(axis=0)
            half = np.maximum(np.percentile(np.abs(spread), 95, axis=0), 1e-3)
            grid = workspace_accuracy(data.identified, covariance, model, half, MAP_PER_AXIS,
                                      cal.positions.mean(axis=0))  # fmt: skip
            if grid[0].shape[0]:
                rec.log_accuracy_map(*grid)
        info = rec.close()
    return info.rows
