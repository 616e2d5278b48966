"""Geometry JSON of every architecture (DESIGN.md "Other architectures"): read and write.

`"architecture": "UPS" | "PUS" | "RSS"`; absent means UPS, read and written by
calib.files.design_json exactly as before (a UPS file carries no architecture key).

    PUS: rail_origins, rail_directions, rod_lengths, platform_joints [m],
         optional scales, stroke [m], targets
    RSS: motor_centres, motor_axes, crank_references, crank_lengths [m],
         crank_offsets [rad], rod_lengths, platform_joints [m], optional stroke [rad],
         targets

A result of `calib identify` on such a machine is the same object plus the result fields
(model 54/60/66, method, iterations, residual_rms, parameter_std in theta order, ...),
checked field by field on reading (calib.files.result_check).

Every bad field is one InputError naming the file and the field.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from calib.errors import DesignError, InputError
from calib.files.atomic import atomic_write_text
from calib.files.design_json import (
    RESULT_FIELDS,
    checked_numbers,
    design_from_dict,
    design_to_dict,
    targets_from_dict,
)
from calib.files.result_check import check_result
from calib.files.textfile import read_json
from calib.mechanism.chains.pus_design import PusDesign
from calib.mechanism.chains.rss_design import RssDesign
from calib.mechanism.design import N_LEGS, Design

ARCHITECTURES = ("UPS", "PUS", "RSS")
AnyDesign = Design | PusDesign | RssDesign

_VECTORS, _SCALARS = (N_LEGS, 3), (N_LEGS,)
PUS_FIELDS: dict[str, tuple[int, ...]] = {
    "rail_origins": _VECTORS,
    "rail_directions": _VECTORS,
    "rod_lengths": _SCALARS,
    "platform_joints": _VECTORS,
}
RSS_FIELDS: dict[str, tuple[int, ...]] = {
    "motor_centres": _VECTORS,
    "motor_axes": _VECTORS,
    "crank_references": _VECTORS,
    "crank_lengths": _SCALARS,
    "crank_offsets": _SCALARS,
    "rod_lengths": _SCALARS,
    "platform_joints": _VECTORS,
}
_OPTIONAL = {"PUS": ("scales", "stroke", "targets"), "RSS": ("stroke", "targets")}
# An identification result is a geometry JSON too: its fields (checked by
# calib.files.result_check) are accepted, the thermal and backlash terms (additive actuator
# offsets) and their reference temperature with them; compliance needs a UPS machine's statics.
CHAIN_RESULT_FIELDS = (RESULT_FIELDS - {"leg_compliance"}) | {"temperature_ref"}


def architecture_of(data: Any, source: str) -> str:
    """The `architecture` field of a geometry JSON object (absent: 'UPS'), checked."""
    if not isinstance(data, dict):
        raise InputError(f"{source}: expected a JSON object with the geometry fields")
    value = data.get("architecture", "UPS")
    if value not in ARCHITECTURES:
        raise InputError(
            f"{source}: field architecture: expected one of {', '.join(ARCHITECTURES)}, "
            f"got {value!r}"
        )
    return str(value)


def _fields(data: dict[str, Any], source: str, kind: str) -> dict[str, Any]:
    """The required fields of `kind` checked, unknown fields refused; values as lists."""
    required = PUS_FIELDS if kind == "PUS" else RSS_FIELDS
    allowed = {"architecture", *required, *_OPTIONAL[kind], *CHAIN_RESULT_FIELDS}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise InputError(
            f"{source}: unknown field(s) {', '.join(unknown)} (a typo? {kind} geometry "
            f"fields are {', '.join(sorted(allowed))})"
        )
    out = {}
    for key, shape in required.items():
        if key not in data:
            raise InputError(f"{source}: missing field {key} (architecture {kind})")
        out[key] = checked_numbers(source, key, data[key], shape)
    if "stroke" in data:
        out["stroke"] = tuple(checked_numbers(source, "stroke", data["stroke"], (2,)))
    targets_from_dict(data, source)
    check_result(data, source)
    return out


def chain_design_from_dict(data: Any, source: str = "design") -> AnyDesign:
    """The design of a geometry JSON object of any architecture; errors name `source`."""
    kind = architecture_of(data, source)
    if kind == "UPS":
        return design_from_dict(data, source)
    f = _fields(data, source, kind)
    try:
        if kind == "PUS":
            scales = checked_numbers(source, "scales", data.get("scales", [1.0] * N_LEGS), _SCALARS)
            return PusDesign(
                f["rail_origins"], f["rail_directions"], f["rod_lengths"], f["platform_joints"],
                np.array(scales), f.get("stroke"),
            )  # fmt: skip
        return RssDesign(
            f["motor_centres"], f["motor_axes"], f["crank_references"], f["crank_lengths"],
            f["crank_offsets"], f["rod_lengths"], f["platform_joints"], f.get("stroke"),
        )  # fmt: skip
    except DesignError as exc:
        raise InputError(f"{source}: {exc}") from None


def chain_design_to_dict(design: AnyDesign, scales: bool = False) -> dict[str, Any]:
    """The JSON object of `design`; UPS exactly as calib.files.design_json writes it.

    PUS `scales` are written when `scales` is set or when one differs from 1.
    """
    if isinstance(design, Design):
        return design_to_dict(design, scales)
    out: dict[str, Any]
    if isinstance(design, PusDesign):
        out = {"architecture": "PUS"}
        out.update({key: getattr(design, key).tolist() for key in PUS_FIELDS})
        if scales or np.any(design.scales != 1.0):
            out["scales"] = design.scales.tolist()
    else:
        out = {"architecture": "RSS"}
        out.update({key: getattr(design, key).tolist() for key in RSS_FIELDS})
    if design.stroke is not None:
        out["stroke"] = list(design.stroke)
    return out


def read_chain_design(path: str | Path) -> AnyDesign:
    """Read a geometry JSON file of any architecture."""
    return chain_design_from_dict(read_json(path), str(path))


def write_chain_design(design: AnyDesign, path: str | Path) -> None:
    """Write a geometry JSON file atomically (UPS: the bytes of design_json.write_design)."""
    atomic_write_text(path, json.dumps(chain_design_to_dict(design), indent=2) + "\n")
