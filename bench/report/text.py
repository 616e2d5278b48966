"""The report's text panels: the summary (`summary_text`) and the parameters
(`parameters_text`), plain strings in report units (mm, um, urad, ppm)."""

from __future__ import annotations

from typing import Any

import numpy as np

from bench.report.data import Campaign, ReportData
from calib.estimation.held_out import Holdout, PointRegistration
from calib.files.textfile import csv_line
from calib.mechanism.design import N_LEGS, parameter_names
from calib.mechanism.frames import Transform
from calib.mechanism.rotations import matrix_to_rotvec


def _adequacy(result: dict[str, Any]) -> str:
    fit = result.get("adequacy")
    if not isinstance(fit, dict):
        return "model adequacy: not in the result (an exact fit leaves nothing to test)"
    if fit.get("tested") is False or result.get("noise_origin") == "estimated":
        return (
            "model adequacy: not tested (the noise was estimated from these residuals: "
            "chi-square / dof is 1 by construction); the held-out test below is one"
        )
    verdict = "passed" if fit.get("passed") else "FAILED"
    return (
        f"model adequacy: chi-square {fit.get('chi2', 0.0):.4g} on {fit.get('dof')} dof, "
        f"residuals {fit.get('residual_factor', 0.0):.3g}x the noise model ({verdict})"
    )


def _noise(result: dict[str, Any]) -> str:
    origin = result.get("noise_origin", "not stated (an older result)")
    notes = result.get("notes") or []
    if origin == "estimated" and notes and isinstance(notes[0], str):
        return f"identification noise ({origin}): {notes[0]}"
    sigmas = result.get("noise") or result.get("point_noise") or {}
    parts = [f"{k} {v * 1e6:.4g} um" if "rotation" not in k else f"{k} {v * 1e6:.4g} urad"
             for k, v in sigmas.items() if isinstance(v, (int, float))]  # fmt: skip
    return f"identification noise ({origin}): " + (", ".join(parts) or "not in the result")


def _frame(name: str, t: Transform) -> str:
    angle = matrix_to_rotvec(t.rotation)
    return (
        f"{name}: position [mm] " + " ".join(f"{v * 1e3:.3f}" for v in t.position)
        + ", rotation vector [deg] " + " ".join(f"{v:.3f}" for v in np.degrees(angle))
    )  # fmt: skip


def _campaign_table(c: Campaign, title: str) -> str:
    if isinstance(c.after, Holdout) and isinstance(c.before, Holdout):
        return c.after.table(c.before, title)
    if isinstance(c.after, PointRegistration) and isinstance(c.before, PointRegistration):
        return c.after.table(c.before, title)
    raise TypeError("a campaign's before and after are of one kind (pose or point)")


def outlier_lines(data: ReportData) -> str:
    """'line 57, line 90 (rejected)' of the calibration campaign's marked poses, or ''."""
    rejected = set(data.rejected.tolist())
    return ", ".join(
        f"line {csv_line(int(k))}" + (" (rejected)" if int(k) in rejected else "")
        for k in data.outliers
    )


def summary_text(data: ReportData, covariance_note: str) -> str:
    """What the calibration gives, before and after, on the calibration and held-out
    campaigns, with the noise, the adequacy, the outliers and every warning."""
    r = data.result
    cal = data.calibration
    lines = [
        f"nominal {data.nominal_path}; result {data.result_path}: model {data.model}, "
        f"{r.get('method', '?')}, {data.frame} frame, {r.get('iterations', '?')} iterations "
        f"({r.get('status', '?')})",
        _noise(r),
        _adequacy(r),
        "",
        _campaign_table(cal, f"calibration campaign {cal.source} ({len(cal.measurements)} poses)"),
        f"weighed by: {cal.noise_origin}",
    ]
    marked = outlier_lines(data)
    lines.append(
        f"outliers (ringed in the charts): {marked}" if marked
        else "outliers: none stands out after calibration"
    )  # fmt: skip
    for h in data.held_out:
        lines += ["", _campaign_table(h, f"held-out {h.source} ({len(h.measurements)} poses)")]
        lines.append(f"weighed by: {h.noise_origin}")
        fit = h.fit
        lines.append(
            f"held-out {fit.describe()}" if fit is not None
            else "held-out model adequacy not tested: the noise is assumed"
        )  # fmt: skip
        lines += [f"warning: {w}" for w in h.warnings]
    if data.frames is not None:
        lines += ["", _frame("base_in_tracker", data.frames.base_in_tracker),
                  _frame("marker_in_platform", data.frames.marker_in_platform)]  # fmt: skip
    if data.base_in_tracker is not None:
        lines += ["", _frame("base_in_tracker", data.base_in_tracker)]
    first, spans = len(cal.measurements), [f"poses 0..{len(cal.measurements) - 1}: {cal.source} "
                                           "(file line = pose + 2)"]  # fmt: skip
    for h in data.held_out:
        spans.append(f"{first}..{first + len(h.measurements) - 1}: {h.source} "
                     f"(line = pose - {first - 2})")  # fmt: skip
        first += len(h.measurements)
    lines += ["", "the pose timeline: " + "; ".join(spans), covariance_note]
    lines += [f"warning (identification): {w}" for w in r.get("warnings", [])]
    return "\n".join(lines)


def parameters_text(data: ReportData) -> str:
    """Every parameter: nominal, identified, change and std (mm; leg scales in ppm)."""
    model = data.model
    names = parameter_names(model)
    nominal = data.nominal.to_theta(model)
    identified = data.identified.to_theta(model)
    std = data.result.get("parameter_std") or []
    lines = [f"{'':6}{'nominal':>12}{'identified':>12}{'change':>10}{'std':>10}"]
    for k, name in enumerate(names):
        s = std[k] if k < len(std) and isinstance(std[k], (int, float)) else float("nan")
        scale = k >= 36 + N_LEGS  # the leg scales: dimensionless, in ppm of 1
        f = 1e6 if scale else 1e3
        unit = "ppm" if scale else "mm"
        nom = (nominal[k] - 1.0) * f if scale else nominal[k] * f
        ide = (identified[k] - 1.0) * f if scale else identified[k] * f
        lines.append(f"{name:6}{nom:12.4f}{ide:12.4f}{ide - nom:10.4f}{s * f:10.4f} {unit}")
    if data.points and "identified" in data.targets:
        for k, (c0, c1) in enumerate(zip(data.targets["nominal"], data.targets["identified"],
                                         strict=False)):  # fmt: skip
            lines.append(f"target {k + 1} [mm]: nominal " + " ".join(f"{v * 1e3:.3f}" for v in c0)
                         + ", identified " + " ".join(f"{v * 1e3:.3f}" for v in c1))  # fmt: skip
    return "\n".join(lines)
