"""Later campaigns on the command line: `calib register` and `calib validate`.

A later campaign (the tracker moved, or held-out poses) is measured against a calibrated
geometry: `register` finds its frames with the geometry fixed, `validate` prints the
held-out residuals before (nominal) and after (result), the frames re-registered to
each geometry in the tracker frame. Pose CSVs and point CSVs alike.

Both say when the data do not fit: the chi-square of the whitened residuals against the
noise model (calib.adequacy; stored as "adequacy"), the line of a pose that stands out,
and for `validate` an "after" worse than the "before". Warnings are `warning: ...` lines
on `err` and a "warnings" list in the JSON; the exit code stays 0.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import Any, TextIO

import numpy as np

from calib.adequacy import Adequacy, too_small_warnings
from calib.atomic import atomic_write_text
from calib.cli_outputs import check_outputs
from calib.errors import CalibError, InputError
from calib.geometry import Design
from calib.geometry_io import read_design, read_targets
from calib.guards import check_not_a_plan, check_quaternion_order
from calib.holdout import (
    EXACT,
    evaluate,
    format_holdout,
    geometry_variances,
    holdout_adequacy,
    pose_share,
    standing_out_line,
    validate_warnings,
)
from calib.kinematics import residuals
from calib.measurements import Measurements, metadata_path, read_csv
from calib.methods import ASSUMED_NOISE
from calib.noise_source import ORIGIN_KEY, C, campaign_noise
from calib.point_measurements import is_point_file, read_point_csv
from calib.point_problem import N_TRACKER
from calib.point_procedure import ASSUMED_POINT_NOISE, resolve_point_noise
from calib.point_register import (
    evaluate_points,
    format_point_holdout,
    point_label,
    point_validate_warnings,
    register_points,
    with_share,
)
from calib.problem import N_FRAME, base_poses
from calib.procedure import resolve_noise
from calib.registration import Registration, register_frames
from calib.result import Status
from calib.textfile import read_json

CAMPAIGN_FIELDS = frozenset(
    {"residual_rms", "adequacy", "notes", "warnings", "trace", "outlier_rows", "iterations",
     "status", "noise", "registration", "base_in_tracker", "marker_in_platform",
     "noise_origin", "point_noise"}
)  # fmt: skip


def _warn(err: TextIO | None, warnings: list[str]) -> None:
    stream = sys.stderr if err is None else err
    for w in warnings:
        stream.write("warning: " + " ".join(w.split()) + "\n")


def _register_warnings(
    fit: Adequacy | None, line: str | None, what: str, stated: bool
) -> list[str]:
    """`fit` None: the noise is only assumed, nothing is tested (as validate)."""
    out = []
    if fit is not None and not fit.passed:
        p_text = f"{fit.p_value:.2g}" if fit.p_value > 0 else "< 1e-300"
        out.append(
            f"the {what} residuals are {fit.residual_factor:.3g}x the noise model after "
            f"registration (chi-square {fit.chi2:.4g} on {fit.dof} dof, p = {p_text}): the "
            "geometry does not describe this campaign's machine (a nominal or another "
            "machine's result, the machine changed, a blunder) or the noise figures are too "
            "small; the frames are written but rest on a geometry that does not fit"
        )
    if line is not None:
        out.append(line)
    return out + list(too_small_warnings(fit, stated))


def _noise(
    args: argparse.Namespace,
    resolve: Callable[..., C],
    campaign: Any,
    result: object,
    err: TextIO | None,
) -> tuple[C, str]:
    """The noise the `campaign` (pose or point measurements, read) is weighed by and its
    "noise_origin" (calib.noise_source.campaign_noise; `result` the geometry JSON, read);
    one line on `err` when it is the result's."""
    options = (args.noise_pos, args.noise_rot, args.noise_enc)
    resolved = resolve(campaign, str(metadata_path(str(args.measurements))), *options)
    choice, kind = campaign_noise(resolved, options, campaign.metadata, result, str(args.geometry))
    if kind.startswith("result"):
        (sys.stderr if err is None else err).write(f"note: {choice.origin}\n")
    return choice, kind


def _describe(fit: Adequacy | None, origin: str) -> str:
    return f"model adequacy not tested: {origin}" if fit is None else fit.describe()


def register_campaign(args: argparse.Namespace, out: TextIO, err: TextIO | None = None) -> None:
    check_outputs(args.out, [args.geometry, args.measurements])
    design = read_design(args.geometry)
    data = read_json(args.geometry)
    source = str(args.measurements)
    if is_point_file(source):
        _register_points(args, out, design, data, err)
        return
    measurements = read_csv(args.measurements)
    check_not_a_plan(measurements.metadata, source)
    noise, kind = _noise(args, resolve_noise, measurements, data, err)
    check_quaternion_order(design, measurements, source)
    reg = register_frames(design, measurements, noise.noise, source=source)
    if reg.status != Status.CONVERGED:
        raise CalibError(f"{source}: registration did not converge in {reg.iterations} steps")
    # The geometry and its uncertainty carry over; the calibration campaign's own fit
    # figures do not describe this campaign and are left out.
    result = {
        k: v
        for k, v in (data.items() if isinstance(data, dict) else ())
        if k not in CAMPAIGN_FIELDS
    }
    result.update(reg.frames.to_dict())
    result["frame"] = "tracker"
    # With assumed noise nothing is tested (the rule of validate and identify).
    stated = not (noise.assumed or noise.estimate or noise.noise is ASSUMED_NOISE)
    share = pose_share(design, measurements, reg.frames, noise.noise, geometry_variances(data))
    fit = holdout_adequacy(reg.whitened, N_FRAME, share) if stated else None
    line = standing_out_line(reg.whitened, reg_residuals(design, measurements, reg), N_FRAME,
                             lambda c: f"leg {c + 1}", "residual", share)  # fmt: skip
    warnings = _register_warnings(fit, line, "leg", stated)
    entry: dict[str, Any] = {
        "measurements": source,
        "iterations": reg.iterations,
        "residual_rms": reg.residual_rms,
        "noise": noise.origin,
        ORIGIN_KEY: kind,
    }
    if fit is not None:
        entry["adequacy"] = fit.to_dict()
    entry["geometry_allowance"] = share.allowance
    entry["warnings"] = warnings
    result["registration"] = entry
    atomic_write_text(args.out, json.dumps(result, indent=2, allow_nan=False) + "\n")
    out.write(
        f"registered the frames of {len(measurements)} poses with the geometry of "
        f"{args.geometry} fixed: {reg.iterations} iterations, leg residual RMS "
        f"{reg.residual_rms * 1e6:.4g} um\n{_describe(fit, noise.origin)}\nwrote {args.out}\n"
    )
    _warn(err, warnings)


def reg_residuals(design: Design, measurements: Measurements, reg: Registration) -> Any:
    """The leg residuals (n, 6) [m] at the registered frames."""
    p, R = base_poses(measurements, reg.frames)
    return residuals(design, p, R, measurements.encoders)


def _targets_of(path: str) -> Any:
    targets = read_targets(path)
    if targets is None:
        raise InputError(
            f"{path}: no field targets: point measurements need the target positions "
            "(platform frame, m), one [x, y, z] per measured target"
        )
    return np.array(targets)


def _register_points(
    args: argparse.Namespace, out: TextIO, design: Design, data: object, err: TextIO | None
) -> None:
    source = str(args.measurements)
    points = read_point_csv(source)
    check_not_a_plan(points.metadata, source)
    noise, kind = _noise(args, resolve_point_noise, points, data, err)
    targets = _targets_of(args.geometry)
    reg = register_points(design, targets, points, noise.noise, source)
    reg = with_share(design, targets, points, reg, "tracker", noise.noise, geometry_variances(data))
    result = {
        k: v
        for k, v in (data.items() if isinstance(data, dict) else ())
        if k not in CAMPAIGN_FIELDS
    }
    result["base_in_tracker"] = reg.base_in_tracker.to_dict()
    result["frame"] = "tracker"
    assert reg.whitened is not None and reg.share is not None
    stated = not (noise.assumed or noise.estimate or noise.noise is ASSUMED_POINT_NOISE)
    allowance = reg.share.allowance
    fit = holdout_adequacy(reg.whitened, N_TRACKER, reg.share) if stated else None
    line = standing_out_line(
        reg.whitened, reg.residuals, N_TRACKER, point_label, "residual", reg.share
    )
    warnings = _register_warnings(fit, line, "point", stated)
    result["registration"] = {"measurements": source, **reg.to_dict(), "noise": noise.origin,
                              ORIGIN_KEY: kind}  # fmt: skip
    del result["registration"]["base_in_tracker"]
    if fit is not None:
        result["registration"]["adequacy"] = fit.to_dict()
    result["registration"]["geometry_allowance"] = allowance
    result["registration"]["warnings"] = warnings
    atomic_write_text(args.out, json.dumps(result, indent=2, allow_nan=False) + "\n")
    describe = f"\n{_describe(fit, noise.origin)}"
    out.write(
        f"registered the tracker of {len(points)} poses with the geometry and targets of "
        f"{args.geometry} fixed: point residual RMS {reg.rms * 1e6:.4g} um{describe}\n"
        f"wrote {args.out}\n"
    )
    _warn(err, warnings)


def _validate_points(args: argparse.Namespace, out: TextIO, err: TextIO | None) -> None:
    source = str(args.measurements)
    points = read_point_csv(source)
    check_not_a_plan(points.metadata, source)
    choice, kind = _noise(args, resolve_point_noise, points, read_json(args.geometry), err)
    noise = choice.noise
    design = read_design(args.geometry)
    targets = _targets_of(args.geometry)
    after = evaluate_points(design, targets, points, args.frame, noise, source)
    variances = geometry_variances(read_json(args.geometry))
    after = with_share(design, targets, points, after, args.frame, noise, variances)
    before = None
    if args.nominal:
        before = evaluate_points(
            read_design(args.nominal), _targets_of(args.nominal), points, args.frame, noise, source
        )
    regist = ", tracker re-registered to each geometry" if args.frame == "tracker" else ""
    title = f"held-out validation on {len(points)} poses of {source}{regist}"
    stated = not choice.assumed and choice.noise is not ASSUMED_POINT_NOISE
    fit, warnings = point_validate_warnings(before, after, args.frame, stated)
    out.write(format_point_holdout(before, after, title) + "\n")
    out.write(_fit_text(fit, choice.origin))
    if args.out is not None:
        report = {"measurements": source, "frame": args.frame, "after": after.to_dict()}
        if before is not None:
            report["before"] = before.to_dict()
        _report_fit(report, fit, warnings, (after.share or EXACT).allowance)
        report.update(noise.to_metadata(), noise_origin=kind)
        atomic_write_text(args.out, json.dumps(report, indent=2, allow_nan=False) + "\n")
        out.write(f"wrote {args.out}\n")
    _warn(err, warnings)


def _fit_text(fit: Adequacy | None, origin: str) -> str:
    if fit is None:
        return f"held-out model adequacy not tested: {origin}\n"
    return f"held-out {fit.describe()}\n"


def _report_fit(
    report: dict[str, Any], fit: Adequacy | None, warnings: list[str], allowance: float
) -> None:
    if fit is not None:
        report["adequacy"] = fit.to_dict()
    report["geometry_allowance"] = allowance
    report["warnings"] = warnings


def validate_campaign(args: argparse.Namespace, out: TextIO, err: TextIO | None = None) -> None:
    inputs = [args.geometry, args.measurements] + ([args.nominal] if args.nominal else [])
    if args.out is not None:
        check_outputs(args.out, inputs)
    if is_point_file(str(args.measurements)):
        _validate_points(args, out, err)
        return
    design = read_design(args.geometry)
    measurements = read_csv(args.measurements)
    source = str(args.measurements)
    check_not_a_plan(measurements.metadata, source)
    data = read_json(args.geometry)
    choice, kind = _noise(args, resolve_noise, measurements, data, err)
    noise = choice.noise
    variances = geometry_variances(data)
    after = evaluate(design, measurements, args.frame, noise, source, variances)
    before = None
    if args.nominal:
        before = evaluate(read_design(args.nominal), measurements, args.frame, noise, source)
    regist = ", frames re-registered to each geometry" if args.frame == "tracker" else ""
    title = f"held-out validation on {len(measurements)} poses of {source}{regist}"
    stated = not choice.assumed and choice.noise is not ASSUMED_NOISE
    fit, warnings = validate_warnings(before, after, args.frame, stated)
    out.write(format_holdout(before, after, title) + "\n")
    out.write(_fit_text(fit, choice.origin))
    if args.out is not None:
        report = {"measurements": source, "frame": args.frame, "after": after.to_dict()}
        if before is not None:
            report["before"] = before.to_dict()
        _report_fit(report, fit, warnings, (after.share or EXACT).allowance)
        report.update(noise.to_metadata(), noise_origin=kind)
        atomic_write_text(args.out, json.dumps(report, indent=2, allow_nan=False) + "\n")
        out.write(f"wrote {args.out}\n")
    _warn(err, warnings)
