"""The field checks of an identification result JSON read back as an input.

A result file is an input like any other (`calib validate` and `calib register` read its
`parameter_std` for the geometry's allowance, its frames, its noise; any command may take
it as the next nominal): every result field present is checked for its type, its length
against the model and its range, the errors naming the file and the field. The geometry
fields are calib.files.design_json's (design_from_dict calls check_result, so every reader of a
geometry file runs it). A field absent is not an error: a nominal has none of them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from calib.errors import InputError
from calib.estimation.status import Status
from calib.files.textfile import FIRST_DATA_LINE
from calib.mechanism.design import MODELS
from calib.mechanism.frames import FRAME_KINDS, transform_from_dict
from calib.mechanism.terms import RESULT_KEYS, TERMS, parse_terms
from calib.observations.noise import KINDS, METADATA_KEY, ORIGIN_KEY, noise_from_metadata
from calib.observations.points import NOISE_KEY as POINT_NOISE_KEY
from calib.observations.points import point_noise_from_metadata

# No joint coordinate, leg offset or leg scale of a hexapod is known to worse than a
# kilometre: a larger standard deviation is a unit or typing error (and squared, as the
# geometry's allowance needs it, it would overflow), as calib.observations.poses refuses values.
MAX_STD = 1e3  # [m, or 1 for leg scales]


def _number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _nonnegative(source: str, field: str, value: object) -> float:
    if not _number(value) or value < 0:  # type: ignore[operator]
        raise InputError(f"{source}: field {field}: expected a finite number >= 0, got {value!r}")
    return float(value)  # type: ignore[arg-type]


def _count(source: str, field: str, value: object, minimum: int = 0) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise InputError(
            f"{source}: field {field}: expected a whole number >= {minimum}, got {value!r}"
        )
    return value


def _std(source: str, field: str, value: object) -> None:
    """A standard deviation: null (unknown: no residual degrees of freedom) or 0..MAX_STD."""
    if value is None:
        return
    if not _number(value):
        raise InputError(f"{source}: field {field}: expected a number or null, got {value!r}")
    if value < 0:  # type: ignore[operator]
        raise InputError(f"{source}: field {field}: {value!r} is negative; a std is >= 0")
    if value > MAX_STD:  # type: ignore[operator]
        raise InputError(
            f"{source}: field {field}: {value!r} is not a plausible standard deviation (more "
            f"than {MAX_STD:g}; units?)"
        )


def _list(source: str, field: str, value: object, size: int | None = None) -> list[Any]:
    if not isinstance(value, list):
        raise InputError(f"{source}: field {field}: expected a list, got {type(value).__name__}")
    if size is not None and len(value) != size:
        raise InputError(f"{source}: field {field}: expected {size} entries, got {len(value)}")
    return value


def _texts(source: str, field: str, value: object) -> None:
    for k, item in enumerate(_list(source, field, value)):
        if not isinstance(item, str):
            raise InputError(f"{source}: field {field}[{k}]: expected text, got {item!r}")


def _adequacy(source: str, field: str, value: object) -> None:
    """The chi-square test's entry (calib.statistics.adequacy.Adequacy.to_dict)."""
    if not isinstance(value, Mapping):
        raise InputError(f"{source}: field {field}: expected an object, got {value!r}")
    for key in ("chi2", "variance_factor", "residual_factor"):
        if key in value:
            _nonnegative(source, f"{field}.{key}", value[key])
    if "dof" in value:
        _count(source, f"{field}.dof", value["dof"])
    for key in ("p_value", "alpha"):
        if key in value and not (_number(value[key]) and 0 <= value[key] <= 1):
            raise InputError(
                f"{source}: field {field}.{key}: expected a probability in [0, 1], "
                f"got {value[key]!r}"
            )
    tested = value.get("tested", True)
    if not isinstance(tested, bool):
        raise InputError(f"{source}: field {field}.tested: expected true or false")
    # A test not performed (the noise was estimated from these residuals) has no verdict.
    if "passed" in value and not (
        isinstance(value["passed"], bool) or (value["passed"] is None and not tested)
    ):
        expected = "true or false" if tested else "null, true or false"
        raise InputError(f"{source}: field {field}.passed: expected {expected}")


# The parameter models of each architecture (DESIGN.md "Other architectures").
ARCHITECTURE_MODELS: dict[str, tuple[int, ...]] = {"UPS": MODELS, "PUS": (54, 60), "RSS": (66,)}


def _model(source: str, data: Mapping[str, Any]) -> int | None:
    kind = data.get("architecture", "UPS")
    models = ARCHITECTURE_MODELS.get(kind, MODELS)
    choices = ", ".join(map(str, models))
    if "model" not in data:
        if "parameter_std" in data:
            raise InputError(
                f"{source}: field parameter_std: needs field model ({choices}), which "
                "says how many parameters it holds"
            )
        return None
    model = data["model"]
    if isinstance(model, bool) or model not in models:
        where = "" if kind == "UPS" else f" (architecture {kind})"
        raise InputError(f"{source}: field model: expected {choices}{where}, got {model!r}")
    if model == 60 and "scales" not in data:
        raise InputError(
            f"{source}: field model: 60 identifies the drive scales, but there is no field "
            "scales (a result of model 54?)"
        )
    if model == 48 and "leg_scales" not in data:
        raise InputError(
            f"{source}: field model: 48 identifies the leg scales, but there is no field "
            "leg_scales (a result of model 36 or 42?)"
        )
    return int(model)


def _trace(source: str, value: object) -> None:
    for k, row in enumerate(_list(source, "trace", value)):
        if not isinstance(row, Mapping):
            raise InputError(f"{source}: field trace[{k}]: expected an object, got {row!r}")
        if "iteration" in row:
            _count(source, f"trace[{k}].iteration", row["iteration"])
        for key in ("residual_rms", "step_norm", "cost"):
            if key in row:
                _nonnegative(source, f"trace[{k}].{key}", row[key])


def _frames(source: str, data: Mapping[str, Any]) -> None:
    frame = data.get("frame")
    if "frame" in data and frame not in FRAME_KINDS:
        raise InputError(
            f"{source}: field frame: expected {' or '.join(FRAME_KINDS)}, got {frame!r}"
        )
    if frame == "tracker" and "base_in_tracker" not in data:
        raise InputError(f"{source}: field frame: tracker, but there is no field base_in_tracker")
    if "marker_in_platform" in data and "base_in_tracker" not in data:
        raise InputError(f"{source}: field marker_in_platform: given without field base_in_tracker")
    for key in ("base_in_tracker", "marker_in_platform"):
        if key in data:
            transform_from_dict(data[key], source, key)


def _target_std(source: str, data: Mapping[str, Any]) -> None:
    targets = data.get("targets")
    if not isinstance(targets, list):
        raise InputError(f"{source}: field target_std: given without field targets")
    rows = _list(source, "target_std", data["target_std"], len(targets))
    for k, row in enumerate(rows):
        for c, value in enumerate(_list(source, f"target_std[{k}]", row, 3)):
            _std(source, f"target_std[{k}][{c}]", value)


def _origin(source: str, field: str, value: object, later: bool) -> None:
    """Where the noise came from: a word of KINDS (a later campaign: or "result: <word>")."""
    words = set(KINDS) | ({f"result: {k}" for k in KINDS} if later else set())
    if value not in words:
        raise InputError(
            f"{source}: field {field}: expected one of {', '.join(sorted(words))}, got {value!r}"
        )


def _registration(source: str, value: object) -> None:
    """The entry `calib register` adds (its own fit, on the later campaign)."""
    if not isinstance(value, Mapping):
        raise InputError(f"{source}: field registration: expected an object, got {value!r}")
    if "iterations" in value:
        _count(source, "registration.iterations", value["iterations"])
    if "residual_rms" in value:
        _nonnegative(source, "registration.residual_rms", value["residual_rms"])
    if "geometry_allowance" in value:
        allowance = value["geometry_allowance"]
        if not (_number(allowance) and allowance >= 1):
            raise InputError(
                f"{source}: field registration.geometry_allowance: expected a number >= 1, "
                f"got {allowance!r}"
            )
    if "adequacy" in value:
        _adequacy(source, "registration.adequacy", value["adequacy"])
    if "warnings" in value:
        _texts(source, "registration.warnings", value["warnings"])
    if ORIGIN_KEY in value:
        _origin(source, f"registration.{ORIGIN_KEY}", value[ORIGIN_KEY], later=True)


def term_names(source: str, data: Mapping[str, Any]) -> tuple[str, ...]:
    """The result's `terms` (checked, with a `leg_<term>` list of 6 numbers each), or ()."""
    if "terms" not in data:
        stray = [k for k in RESULT_KEYS.values() if k in data]
        if stray:
            raise InputError(f"{source}: field {stray[0]}: needs field terms")
        return ()
    raw = data["terms"]
    if not isinstance(raw, list) or any(t not in TERMS for t in raw):
        raise InputError(
            f"{source}: field terms: expected a list of {', '.join(TERMS)}, got {raw!r}"
        )
    terms = parse_terms(list(raw))
    for t in terms:
        key = RESULT_KEYS[t]
        if key not in data:
            raise InputError(f"{source}: field terms names {t} but there is no field {key}")
        values = _list(source, key, data[key])
        if len(values) != 6 or any(
            isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v)
            for v in values
        ):
            raise InputError(f"{source}: field {key}: expected 6 finite numbers")
    return terms


def check_result(data: Mapping[str, Any], source: str) -> None:
    """Raise InputError (naming `source` and the field) unless every identification-result
    field of the geometry JSON object `data` is well formed (module docstring): model 36,
    42 or 48 (48 with leg_scales); parameter_std one null-or-number in [0, MAX_STD] per
    parameter of the model; target_std one [x, y, z] of them per target; frames, noise,
    adequacy, registration, and the counts, numbers and texts of the fit."""
    model = _model(source, data)
    terms = term_names(source, data)
    if "parameter_std" in data:
        std = _list(source, "parameter_std", data["parameter_std"])
        size = None if model is None else model + 6 * len(terms)
        if len(std) != size:
            with_terms = f" and {6 * len(terms)} for the terms" if terms else ""
            raise InputError(
                f"{source}: field parameter_std: expected {size} entries (model {model}"
                f"{with_terms}), got {len(std)}"
            )
        for k, value in enumerate(std):
            _std(source, f"parameter_std[{k}]", value)
    if "target_std" in data:
        _target_std(source, data)
    if "method" in data and not isinstance(data["method"], str):
        raise InputError(f"{source}: field method: expected text, got {data['method']!r}")
    if "status" in data and data["status"] not in {s.value for s in Status}:
        raise InputError(
            f"{source}: field status: expected {' or '.join(s.value for s in Status)}, "
            f"got {data['status']!r}"
        )
    if "iterations" in data:
        _count(source, "iterations", data["iterations"])
    for key in ("residual_rms", "condition_number"):
        if key in data:
            _nonnegative(source, key, data[key])
    if "outlier_rows" in data:
        for k, row in enumerate(_list(source, "outlier_rows", data["outlier_rows"])):
            _count(source, f"outlier_rows[{k}]", row, 1)
    if "outlier_lines" in data:
        for k, line in enumerate(_list(source, "outlier_lines", data["outlier_lines"])):
            _count(source, f"outlier_lines[{k}]", line, FIRST_DATA_LINE)
    for key in ("notes", "warnings"):
        if key in data:
            _texts(source, key, data[key])
    if "trace" in data:
        _trace(source, data["trace"])
    _frames(source, data)
    if "adequacy" in data:
        _adequacy(source, "adequacy", data["adequacy"])
    if METADATA_KEY in data:
        noise_from_metadata({METADATA_KEY: data[METADATA_KEY]}, source)
    if POINT_NOISE_KEY in data:
        point_noise_from_metadata({POINT_NOISE_KEY: data[POINT_NOISE_KEY]}, source)
    if ORIGIN_KEY in data:
        _origin(source, ORIGIN_KEY, data[ORIGIN_KEY], later=False)
    if "registration" in data:
        _registration(source, data["registration"])
