"""Geometry JSON (DESIGN.md): read and write a `Design`.

{"base_joints":     [[x, y, z], ...6],   # b_i, base frame, m
 "platform_joints": [[x, y, z], ...6],   # a_i, platform frame, m
 "leg_offsets":     [L0_1, ..., L0_6],   # m
 "leg_scales":      [s_1, ..., s_6],     # optional, default 1
 "stroke":          [q_min, q_max]}      # m, optional
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from calib.errors import DesignError, InputError
from calib.files.atomic import atomic_write_text
from calib.files.result_check import check_result
from calib.files.textfile import read_json
from calib.mechanism.design import N_LEGS, Design
from calib.mechanism.frames import Frames, transform_from_dict
from calib.observations.points import MAX_TARGETS

GEOMETRY_FIELDS = frozenset(
    {"base_joints", "platform_joints", "leg_offsets", "leg_scales", "stroke", "targets"}
)
# An identification result is a geometry JSON too (it can be the next run's nominal):
# its own fields are accepted and ignored when a design is read.
RESULT_FIELDS = frozenset(
    {
        "model",
        "method",
        "status",
        "iterations",
        "residual_rms",
        "parameter_std",
        "condition_number",
        "outlier_rows",
        "outlier_lines",
        "notes",
        "warnings",
        "trace",
        "frame",
        "base_in_tracker",
        "marker_in_platform",
        "adequacy",
        "noise",
        "noise_origin",
        "point_noise",
        "registration",
        "target_std",
        "terms",
        "leg_thermal",
        "leg_backlash",
        "leg_compliance",
    }
)
# The non-geometric terms' settings of a nominal (calib.mechanism.terms), kept in results.
TERM_SETTING_FIELDS = frozenset({"temperature_ref", "load"})


def design_to_dict(design: Design, scales: bool = False) -> dict[str, Any]:
    """The JSON object of `design` (plain lists of floats).

    `leg_scales` is written when `scales` is set or when a scale differs from 1.
    """
    out: dict[str, Any] = {
        "base_joints": design.base_joints.tolist(),
        "platform_joints": design.platform_joints.tolist(),
        "leg_offsets": design.leg_offsets.tolist(),
    }
    if scales or np.any(design.leg_scales != 1.0):
        out["leg_scales"] = design.leg_scales.tolist()
    if design.stroke is not None:
        out["stroke"] = list(design.stroke)
    return out


def _numbers(source: str, field: str, value: Any, shape: tuple[int, ...]) -> Any:
    """Check that `value` is a nested list of finite numbers of `shape`; name the offender."""
    if len(shape) == 0:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InputError(f"{source}: field {field}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise InputError(f"{source}: field {field}: non-finite value {value!r}")
        return float(value)
    if not isinstance(value, list):
        raise InputError(f"{source}: field {field}: expected a list, got {type(value).__name__}")
    if len(value) != shape[0]:
        what = "joints" if field.endswith("joints") else "entries"
        raise InputError(f"{source}: field {field}: expected {shape[0]} {what}, got {len(value)}")
    return [_numbers(source, f"{field}[{k}]", v, shape[1:]) for k, v in enumerate(value)]


def checked_numbers(source: str, field: str, value: Any, shape: tuple[int, ...]) -> Any:
    """`value` checked as a nested list of finite numbers of `shape`; InputError naming
    `source` and the field (and the offending index)."""
    return _numbers(source, field, value, shape)


def design_from_dict(data: Any, source: str = "design") -> Design:
    """Validate a JSON object and build the `Design`; errors name `source` and the field."""
    if not isinstance(data, dict):
        raise InputError(f"{source}: expected a JSON object with the geometry fields")
    architecture = data.get("architecture", "UPS")
    if architecture != "UPS":
        raise InputError(
            f"{source}: field architecture: {architecture!r} geometry is not handled here, "
            "only UPS (6-PUS and 6-RSS are read by calib.files.chain_json)"
        )
    for key in ("base_joints", "platform_joints", "leg_offsets"):
        if key not in data:
            raise InputError(f"{source}: missing field {key}")
    unknown = sorted(
        set(data) - GEOMETRY_FIELDS - RESULT_FIELDS - TERM_SETTING_FIELDS - {"architecture"}
    )
    if unknown:
        raise InputError(
            f"{source}: unknown field(s) {', '.join(unknown)} (a typo? geometry fields are "
            f"{', '.join(sorted(GEOMETRY_FIELDS))})"
        )
    check_result(data, source)
    b = _numbers(source, "base_joints", data["base_joints"], (N_LEGS, 3))
    a = _numbers(source, "platform_joints", data["platform_joints"], (N_LEGS, 3))
    L0 = _numbers(source, "leg_offsets", data["leg_offsets"], (N_LEGS,))
    scales = data.get("leg_scales", [1.0] * N_LEGS)
    scales = _numbers(source, "leg_scales", scales, (N_LEGS,))
    stroke = data.get("stroke")
    if stroke is not None:
        stroke = tuple(_numbers(source, "stroke", stroke, (2,)))
    if "targets" in data:
        _targets(source, data["targets"])
    try:
        return Design(b, a, L0, stroke, np.array(scales))
    except DesignError as exc:
        raise InputError(f"{source}: {exc}") from None


def read_design(path: str | Path) -> Design:
    """Read a geometry JSON file."""
    return design_from_dict(read_json(path), str(path))


def read_targets(path: str | Path) -> list[list[float]] | None:
    """The nominal (or identified) `targets` of a geometry JSON, (m, 3) [m], or None."""
    return targets_from_dict(read_json(path), str(path))


def targets_from_dict(data: Any, source: str) -> list[list[float]] | None:
    """The `targets` of a geometry JSON object, (m, 3) [m], or None; errors name `source`."""
    if not isinstance(data, dict) or "targets" not in data:
        return None
    return _targets(source, data["targets"])


def _targets(source: str, value: Any) -> list[list[float]]:
    """The `targets` field: a non-empty list of at most MAX_TARGETS [x, y, z] [m]."""
    if not isinstance(value, list) or not value:
        raise InputError(f"{source}: field targets: expected a non-empty list of [x, y, z]")
    if len(value) > MAX_TARGETS:
        raise InputError(
            f"{source}: field targets: {len(value)} targets, more than the {MAX_TARGETS} allowed"
        )
    out: list[list[float]] = _numbers(source, "targets", value, (len(value), 3))
    return out


def read_frames(path: str | Path) -> Frames | None:
    """The measuring frames of a result JSON, or None when it has none (base frame)."""
    data = read_json(path)
    if not isinstance(data, dict) or "base_in_tracker" not in data:
        return None
    return Frames(
        transform_from_dict(data["base_in_tracker"], str(path), "base_in_tracker"),
        transform_from_dict(
            data.get("marker_in_platform", {"position": [0, 0, 0], "quaternion": [1, 0, 0, 0]}),
            str(path),
            "marker_in_platform",
        ),
    )


def write_design(design: Design, path: str | Path) -> None:
    """Write a geometry JSON file atomically."""
    atomic_write_text(path, json.dumps(design_to_dict(design), indent=2) + "\n")
