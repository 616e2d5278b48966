"""Validation of an identified geometry, and the paper's before/after table.

Two validations, both reporting the pose error per axis before calibration (nominal
model) and after (identified model):

(a) the paper's way (Sect. 4): the true leg displacements of given true poses, computed by
    the true inverse kinematics, are turned back into poses by forward kinematics through
    the nominal and through the identified model; pure calib mathematics.
(b) on the bench: targets commanded through the nominal and through the identified inverse
    kinematics, the platform settles, and the error of the pose it reaches is taken
    (`bench_validation` compares the reached poses with the targets).

Errors are `calib.rotations.pose_error(pose, reference)`: along X, Y, Z [m] and the
rotation vector about X, Y, Z [rad], base axes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.fk import forward_kinematics
from calib.geometry import Design, Model, check_model
from calib.kinematics import inverse_kinematics
from calib.rotations import pose_error

Array = NDArray[np.float64]
AXES: tuple[str, ...] = ("x", "y", "z", "rx", "ry", "rz")
# Report units: positions in mm, rotations in rad (the paper's table).
AXIS_UNITS: tuple[str, ...] = ("mm", "mm", "mm", "rad", "rad", "rad")
_TO_REPORT = np.array([1e3, 1e3, 1e3, 1.0, 1.0, 1.0])
PARAMETER_UNIT = "mm"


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
    """Parameter errors against the hidden truth, (model,) [m], in theta order."""

    model: int
    before: Array
    after: Array

    def stats(self) -> dict[str, tuple[float, float]]:
        """{"before": (max |e|, RMS), "after": (max |e|, RMS)} [m]."""
        return {
            when: (float(np.max(np.abs(e))), float(np.sqrt(np.mean(e**2))))
            for when, e in (("before", self.before), ("after", self.after))
        }


def fk_validation(
    true: Design, nominal: Design, identified: Design, p: ArrayLike, R: ArrayLike
) -> Validation:
    """Validation (a): FK of the true leg displacements of poses p (n, 3) [m], R (n, 3, 3).

    Raises ConvergenceError / WorkspaceError (naming the pose) when a model's FK fails.
    """
    p_arr = np.asarray(p, dtype=float)
    R_arr = np.asarray(R, dtype=float)
    q_true = inverse_kinematics(true, p_arr, R_arr)
    errors = []
    for design in (nominal, identified):
        fk = forward_kinematics(design, q_true).raise_on_failure()
        errors.append(pose_error(fk.positions, fk.rotations, p_arr, R_arr))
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
    """Nominal and identified parameters minus the true ones, (model,) [m]."""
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
    return out


def _row(label: str, values: Array) -> str:
    return f"{label:<12}" + "".join(f"{v:>12.3e}" for v in values)


def format_table(validations: tuple[Validation, ...], params: ParameterErrors) -> str:
    """The paper's table as text: per-axis max |e| and RMS before/after, then parameters.

    Every figure is printed as `%.3e`, so the printed table and the summary JSON agree to
    the print precision.
    """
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
    lines.append(f"Parameter error vs hidden truth ({params.model} parameters) [mm]")
    lines.append(f"{'':<12}{'max':>12}{'rms':>12}")
    for when, stats in params.stats().items():
        lines.append(_row(when, np.array(stats) * 1e3))
    return "\n".join(lines) + "\n"
