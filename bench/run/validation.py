"""Validation of an identified geometry, and the paper's before/after table.

Two validations, both reporting the pose error per axis before calibration (nominal
model) and after (identified model):

(a) the paper's way (Sect. 4): the true leg displacements of given true poses, computed by
    the true inverse kinematics, are turned back into poses by forward kinematics through
    the nominal and through the identified model; pure calib mathematics.
(b) on the bench: targets commanded through the nominal and through the identified inverse
    kinematics, the platform settles, and the error of the pose it reaches is taken
    (`bench_validation` compares the reached poses with the targets).

With planned calibration poses, `plan_table` sets the planner's predicted figures
(calib.planning.figures: std of the parameters, and of the pose error over validation poses
of the box) beside the achieved ones: the parameter error RMS against the truth, and per
validation the RMS and largest length of the position and orientation error vectors
(the same lengths whose expected squares the predicted std are).

Errors are `calib.mechanism.rotations.pose_error(pose, reference)`: along X, Y, Z [m] and the
rotation vector about X, Y, Z [rad], base axes. When the identification reports in the
gauge frames (tracker mode), the reference poses are the true poses in those frames
(bench.sim.gauge_truth), for the nominal and the identified model alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.mechanism.design import Design, Model, check_model
from calib.mechanism.fk import forward_kinematics
from calib.mechanism.rotations import pose_error
from calib.planning.figures import PlanFigures, RandomComparison
from mjcf.physical import true_displacements

Array = NDArray[np.float64]
AXES: tuple[str, ...] = ("x", "y", "z", "rx", "ry", "rz")
# Report units: positions in mm, rotations in rad (the paper's table).
AXIS_UNITS: tuple[str, ...] = ("mm", "mm", "mm", "rad", "rad", "rad")
_TO_REPORT = np.array([1e3, 1e3, 1e3, 1.0, 1.0, 1.0])
PARAMETER_UNIT = "mm"
# Leg scales are dimensionless: their errors are reported in parts per million.
SCALE_UNIT = "ppm"
_N_LENGTHS = 42  # theta entries in metres: joints and leg offsets; the scales follow


@dataclass(frozen=True, eq=False)
class PoseErrors:
    """Pose errors of n poses, (n, 6): [m] along X, Y, Z and [rad] about X, Y, Z."""

    errors: Array

    def __post_init__(self) -> None:
        e = np.array(self.errors, dtype=float)
        if e.ndim != 2 or e.shape[1] != 6 or e.shape[0] == 0:
            raise ValueError(f"pose errors: expected shape (n>0, 6), got {e.shape}")
        e.setflags(write=False)
        object.__setattr__(self, "errors", e)

    @property
    def max_abs(self) -> Array:
        """(6,) largest |error| per axis [m, rad]."""
        out: Array = np.max(np.abs(self.errors), axis=0)
        return out

    @property
    def rms(self) -> Array:
        """(6,) root mean square per axis [m, rad]."""
        out: Array = np.sqrt(np.mean(self.errors**2, axis=0))
        return out


@dataclass(frozen=True, eq=False)
class Validation:
    """Before/after pose errors of one validation (same poses, same order)."""

    name: str
    title: str
    before: PoseErrors
    after: PoseErrors

    def __post_init__(self) -> None:
        if self.before.errors.shape != self.after.errors.shape:
            raise ValueError(
                f"validation {self.name}: before {self.before.errors.shape} and after "
                f"{self.after.errors.shape} errors differ in shape"
            )

    def pairs(self) -> tuple[tuple[str, PoseErrors], tuple[str, PoseErrors]]:
        """(('before', errors), ('after', errors)), in table order."""
        return (("before", self.before), ("after", self.after))


@dataclass(frozen=True, eq=False)
class ParameterErrors:
    """Parameter errors against the hidden truth, (model,) [SI], in theta order.

    Joints and leg offsets are in m, leg scales (model 48) dimensionless.
    """

    model: int
    before: Array
    after: Array

    @staticmethod
    def _stats(before: Array, after: Array) -> dict[str, tuple[float, float]]:
        return {
            when: (float(np.max(np.abs(e))), float(np.sqrt(np.mean(e**2))))
            for when, e in (("before", before), ("after", after))
        }

    def stats(self) -> dict[str, tuple[float, float]]:
        """{"before": (max |e|, RMS), "after": (max |e|, RMS)} [m] of the length parameters."""
        return self._stats(self.before[:_N_LENGTHS], self.after[:_N_LENGTHS])

    def scale_stats(self) -> dict[str, tuple[float, float]] | None:
        """The same [-] of the leg scales (model 48), else None."""
        if self.model != 48:
            return None
        return self._stats(self.before[_N_LENGTHS:], self.after[_N_LENGTHS:])


def fk_validation(
    true: Design,
    nominal: Design,
    identified: Design,
    p: ArrayLike,
    R: ArrayLike,
    reference: tuple[ArrayLike, ArrayLike] | None = None,
) -> Validation:
    """Validation (a): FK of the true leg displacements of poses p (n, 3) [m], R (n, 3, 3).

    The true displacements are those of the true design (leg scales included); the FK
    poses are compared with `reference` (the same poses in the frames the models are in,
    (n, 3), (n, 3, 3)), by default (p, R). Raises ConvergenceError / WorkspaceError
    (naming the pose) when a model's FK fails.
    """
    p_arr = np.asarray(p, dtype=float)
    R_arr = np.asarray(R, dtype=float)
    q_true = true_displacements(true, p_arr, R_arr)
    ref_p, ref_R = (p_arr, R_arr) if reference is None else reference
    errors = []
    for design in (nominal, identified):
        fk = forward_kinematics(design, q_true).raise_on_failure()
        errors.append(pose_error(fk.positions, fk.rotations, ref_p, ref_R))
    return Validation(
        "fk",
        "(a) FK of the true leg lengths through the model",
        PoseErrors(errors[0]),
        PoseErrors(errors[1]),
    )


def bench_validation(
    targets_p: ArrayLike,
    targets_R: ArrayLike,
    reached_before: tuple[ArrayLike, ArrayLike],
    reached_after: tuple[ArrayLike, ArrayLike],
) -> Validation:
    """Validation (b): poses (p (n, 3), R (n, 3, 3)) reached on the bench vs the targets."""
    before = pose_error(reached_before[0], reached_before[1], targets_p, targets_R)
    after = pose_error(reached_after[0], reached_after[1], targets_p, targets_R)
    return Validation(
        "bench",
        "(b) bench: targets commanded through the model's IK, pose reached",
        PoseErrors(before),
        PoseErrors(after),
    )


def parameter_errors(
    true: Design, nominal: Design, identified: Design, model: Model
) -> ParameterErrors:
    """Nominal and identified parameters minus the true ones, (model,) [SI].

    `true` must be in the frames `identified` is reported in (bench.sim.gauge_truth).
    """
    check_model(model)
    ref = true.to_theta(model)
    return ParameterErrors(model, nominal.to_theta(model) - ref, identified.to_theta(model) - ref)


def _axis_dict(values: Array) -> dict[str, float]:
    scaled = values * _TO_REPORT
    return {f"{a}_{u}": float(v) for a, u, v in zip(AXES, AXIS_UNITS, scaled, strict=True)}


def validation_figures(v: Validation) -> dict[str, Any]:
    """The table figures of one validation (report units, keys like 'x_mm', 'rz_rad')."""
    out: dict[str, Any] = {"title": v.title, "poses": int(v.before.errors.shape[0])}
    for when, e in v.pairs():
        out[when] = {"max": _axis_dict(e.max_abs), "rms": _axis_dict(e.rms)}
    return out


def parameter_figures(e: ParameterErrors) -> dict[str, Any]:
    """Parameter error figures (report unit mm) before and after."""
    out: dict[str, Any] = {"model": e.model, "unit": PARAMETER_UNIT}
    for when, (mx, rms) in e.stats().items():
        out[when] = {"max": mx * 1e3, "rms": rms * 1e3}
    scales = e.scale_stats()
    if scales is not None:
        out["scales"] = {"unit": SCALE_UNIT}
        for when, (mx, rms) in scales.items():
            out["scales"][when] = {"max": mx * 1e6, "rms": rms * 1e6}
    return out


def _row(label: str, values: Array) -> str:
    return f"{label:<12}" + "".join(f"{v:>12.3e}" for v in values)


def format_validations(validations: tuple[Validation, ...]) -> str:
    """The pose-error blocks of the paper's table: per-axis max |e| and RMS before/after,
    each block followed by an empty line."""
    header = f"{'':<12}" + "".join(
        f"{a.upper() + ' [' + u + ']':>12}" for a, u in zip(AXES, AXIS_UNITS, strict=True)
    )
    lines: list[str] = []
    for v in validations:
        lines.append(f"Pose error, {v.title} ({v.before.errors.shape[0]} poses)")
        lines.append(header)
        for when, e in v.pairs():
            lines.append(_row(f"{when} max", e.max_abs * _TO_REPORT))
            lines.append(_row(f"{when} rms", e.rms * _TO_REPORT))
        lines.append("")
    return "\n".join(lines) + "\n"


def format_table(
    validations: tuple[Validation, ...], params: ParameterErrors, extra: str = ""
) -> str:
    """The paper's table as text: per-axis max |e| and RMS before/after, then parameters.

    Leg scales (model 48) get their own block in ppm; `extra` (e.g. the registration
    errors) is appended after a blank line. Every figure is printed as `%.3e`, so the
    printed table and the summary JSON agree to the print precision.
    """
    lines = format_validations(validations).splitlines()
    counted = f"{params.model} parameters" if params.model < 48 else "joints and offsets"
    lines.append(f"Parameter error vs hidden truth ({counted}) [mm]")
    lines.append(f"{'':<12}{'max':>12}{'rms':>12}")
    for when, stats in params.stats().items():
        lines.append(_row(when, np.array(stats) * 1e3))
    scales = params.scale_stats()
    if scales is not None:
        lines.append("")
        lines.append(f"Leg-scale error vs hidden truth (6 parameters) [{SCALE_UNIT}]")
        lines.append(f"{'':<12}{'max':>12}{'rms':>12}")
        for when, stats in scales.items():
            lines.append(_row(when, np.array(stats) * 1e6))
    text = "\n".join(lines) + "\n"
    return text + ("\n" + extra if extra else "")


# Rows of the predicted/achieved table: (key, label, unit factor, PlanFigures field, the
# achieved statistic: "parameters", "scales", or (part, "rms" | "max") of a validation).
_PLAN_ROWS: tuple[tuple[str, str, float, str, Any], ...] = (
    ("parameter_rms_mm", "param rms", 1e3, "rms_parameter_std", "parameters"),
    ("scale_rms_ppm", "scale rms", 1e6, "rms_scale_std", "scales"),
    ("position_rms_mm", "pos rms", 1e3, "rms_position_std", ("position", "rms")),
    ("position_worst_mm", "pos worst", 1e3, "worst_position_std", ("position", "max")),
    ("rotation_rms_rad", "rot rms", 1.0, "rms_orientation_std", ("rotation", "rms")),
    ("rotation_worst_rad", "rot worst", 1.0, "worst_orientation_std", ("rotation", "max")),
)
_PLAN_COLUMNS: tuple[str, ...] = ("predicted", "random_median", "achieved", "bench")


def _error_lengths(v: Validation, part: str) -> Array:
    """(n,) lengths of the position [m] or rotation [rad] error vectors after calibration."""
    e = v.after.errors[:, :3] if part == "position" else v.after.errors[:, 3:]
    out: Array = np.linalg.norm(e, axis=1)
    return out


def _achieved(stat: Any, params: ParameterErrors, v: Validation) -> float:
    if stat == "parameters":
        return params.stats()["after"][1]
    if stat == "scales":
        scales = params.scale_stats()
        return math.nan if scales is None else scales["after"][1]
    lengths = _error_lengths(v, stat[0])
    return float(np.sqrt(np.mean(lengths**2)) if stat[1] == "rms" else lengths.max())


def _plan_rows(
    predicted: PlanFigures,
    random: RandomComparison | None,
    params: ParameterErrors,
    fk: Validation,
    bench: Validation,
) -> list[tuple[str, str, list[float]]]:
    """(key, label, [predicted, random median, achieved (parameters or (a)), bench (b)])
    in report units; nan where a figure does not apply."""
    rows = []
    for key, label, factor, field, stat in _PLAN_ROWS:
        if stat == "scales" and params.model != 48:
            continue
        values = [
            getattr(predicted, field),
            math.nan if random is None else getattr(random.median, field),
            _achieved(stat, params, fk),
            math.nan if isinstance(stat, str) else _achieved(stat, params, bench),
        ]
        unit = key.rsplit("_", 1)[1]
        rows.append((key, f"{label} [{unit}]", [factor * x for x in values]))
    return rows


def plan_figures(
    predicted: PlanFigures,
    random: RandomComparison | None,
    params: ParameterErrors,
    fk: Validation,
    bench: Validation,
) -> dict[str, Any]:
    """The predicted/achieved table as {column: {row key: value or None}} (report units)."""
    out: dict[str, Any] = {c: {} for c in _PLAN_COLUMNS}
    for key, _, values in _plan_rows(predicted, random, params, fk, bench):
        for column, value in zip(_PLAN_COLUMNS, values, strict=True):
            if math.isfinite(value):
                out[column][key] = value
    return out


def plan_table(
    predicted: PlanFigures,
    random: RandomComparison | None,
    params: ParameterErrors,
    fk: Validation,
    bench: Validation,
    notes: list[str],
) -> str:
    """The predicted accuracy of the planned poses beside the achieved one, as text."""
    sets = "" if random is None else f"{random.sets} "
    head = ("predicted", "random med", "achieved", "bench (b)")
    lines = [
        "Predicted (planner) vs achieved accuracy of the planned poses",
        f"{'':<16}" + "".join(f"{h:>12}" for h in head),
    ]
    for _, label, values in _plan_rows(predicted, random, params, fk, bench):
        cells = "".join(f"{v:>12.3e}" if math.isfinite(v) else f"{'-':>12}" for v in values)
        lines.append(f"{label:<16}{cells}")
    lines += [
        "predicted: std (gauge-fixed with frames) of the parameters and, over the planner's "
        "validation poses of the workspace box, of the pose error vector (rms, worst);",
        f"random med: the median of {sets}random sets of as many poses from the box; achieved: "
        "parameter error RMS vs the truth and validation (a) FK, bench (b) on the bench "
        "(rms and largest error vector over the validation poses)",
        *notes,
    ]
    return "\n".join(lines) + "\n"
