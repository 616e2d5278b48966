"""Later campaigns on the command line: `calib register` and `calib validate`.

A later campaign (the tracker moved, or held-out poses) is measured against a calibrated
geometry: `register` finds its frames with the geometry fixed, `validate` prints the
held-out residuals before (nominal) and after (result), the frames re-registered to
each geometry in the tracker frame. Pose CSVs and point CSVs alike.
"""

from __future__ import annotations

import argparse
import json
from typing import Any, TextIO

import numpy as np

from calib.atomic import atomic_write_text
from calib.cli_outputs import check_outputs
from calib.errors import CalibError, InputError
from calib.geometry import Design
from calib.geometry_io import read_design, read_targets
from calib.guards import check_quaternion_order
from calib.holdout import evaluate, format_holdout
from calib.measurements import metadata_path, read_csv
from calib.point_measurements import is_point_file, read_point_csv
from calib.point_procedure import resolve_point_noise
from calib.point_register import evaluate_points, format_point_holdout, register_points
from calib.procedure import resolve_noise
from calib.registration import register_frames
from calib.result import Status
from calib.textfile import read_json

CAMPAIGN_FIELDS = frozenset(
    {"residual_rms", "adequacy", "notes", "warnings", "trace", "outlier_rows", "iterations",
     "status", "noise", "registration", "base_in_tracker", "marker_in_platform"}
)  # fmt: skip


def register_campaign(args: argparse.Namespace, out: TextIO) -> None:
    check_outputs(args.out, [args.geometry, args.measurements])
    design = read_design(args.geometry)
    data = read_json(args.geometry)
    source = str(args.measurements)
    if is_point_file(source):
        _register_points(args, out, design, data)
        return
    measurements = read_csv(args.measurements)
    noise = resolve_noise(
        measurements, str(metadata_path(source)), args.noise_pos, args.noise_rot, args.noise_enc
    )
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
    result["registration"] = {
        "measurements": source,
        "iterations": reg.iterations,
        "residual_rms": reg.residual_rms,
        "noise": noise.origin,
    }
    atomic_write_text(args.out, json.dumps(result, indent=2, allow_nan=False) + "\n")
    out.write(
        f"registered the frames of {len(measurements)} poses with the geometry of "
        f"{args.geometry} fixed: {reg.iterations} iterations, leg residual RMS "
        f"{reg.residual_rms * 1e6:.4g} um\nwrote {args.out}\n"
    )


def _targets_of(path: str) -> Any:
    targets = read_targets(path)
    if targets is None:
        raise InputError(
            f"{path}: no field targets: point measurements need the target positions "
            "(platform frame, m), one [x, y, z] per measured target"
        )
    return np.array(targets)


def _register_points(args: argparse.Namespace, out: TextIO, design: Design, data: object) -> None:
    source = str(args.measurements)
    points = read_point_csv(source)
    noise = resolve_point_noise(
        points, str(metadata_path(source)), args.noise_pos, args.noise_rot, args.noise_enc
    )
    reg = register_points(design, _targets_of(args.geometry), points, noise.noise, source)
    result = {
        k: v
        for k, v in (data.items() if isinstance(data, dict) else ())
        if k not in CAMPAIGN_FIELDS
    }
    result["base_in_tracker"] = reg.base_in_tracker.to_dict()
    result["frame"] = "tracker"
    result["registration"] = {"measurements": source, **reg.to_dict(), "noise": noise.origin}
    del result["registration"]["base_in_tracker"]
    atomic_write_text(args.out, json.dumps(result, indent=2, allow_nan=False) + "\n")
    out.write(
        f"registered the tracker of {len(points)} poses with the geometry and targets of "
        f"{args.geometry} fixed: point residual RMS {reg.rms * 1e6:.4g} um\nwrote {args.out}\n"
    )


def _validate_points(args: argparse.Namespace, out: TextIO) -> None:
    source = str(args.measurements)
    points = read_point_csv(source)
    noise = resolve_point_noise(
        points, str(metadata_path(source)), args.noise_pos, args.noise_rot, args.noise_enc
    ).noise
    design = read_design(args.geometry)
    after = evaluate_points(design, _targets_of(args.geometry), points, args.frame, noise, source)
    before = None
    if args.nominal:
        before = evaluate_points(
            read_design(args.nominal), _targets_of(args.nominal), points, args.frame, noise, source
        )
    regist = ", tracker re-registered to each geometry" if args.frame == "tracker" else ""
    title = f"held-out validation on {len(points)} poses of {source}{regist}"
    out.write(format_point_holdout(before, after, title) + "\n")
    if args.out is not None:
        report = {"measurements": source, "frame": args.frame, "after": after.to_dict()}
        if before is not None:
            report["before"] = before.to_dict()
        atomic_write_text(args.out, json.dumps(report, indent=2, allow_nan=False) + "\n")
        out.write(f"wrote {args.out}\n")


def validate_campaign(args: argparse.Namespace, out: TextIO) -> None:
    inputs = [args.geometry, args.measurements] + ([args.nominal] if args.nominal else [])
    if args.out is not None:
        check_outputs(args.out, inputs)
    if is_point_file(str(args.measurements)):
        _validate_points(args, out)
        return
    design = read_design(args.geometry)
    measurements = read_csv(args.measurements)
    source = str(args.measurements)
    noise = resolve_noise(
        measurements, str(metadata_path(source)), args.noise_pos, args.noise_rot, args.noise_enc
    ).noise
    after = evaluate(design, measurements, args.frame, noise, source)
    before = None
    if args.nominal:
        before = evaluate(read_design(args.nominal), measurements, args.frame, noise, source)
    regist = ", frames re-registered to each geometry" if args.frame == "tracker" else ""
    title = f"held-out validation on {len(measurements)} poses of {source}{regist}"
    out.write(format_holdout(before, after, title) + "\n")
    if args.out is not None:
        report = {"measurements": source, "frame": args.frame, "after": after.to_dict()}
        if before is not None:
            report["before"] = before.to_dict()
        atomic_write_text(args.out, json.dumps(report, indent=2, allow_nan=False) + "\n")
        out.write(f"wrote {args.out}\n")
