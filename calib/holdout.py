"""Held-out validation of a geometry on a measurement campaign (`python -m calib validate`).

For each geometry (the nominal before calibration, the result after) and the same
measurements, none of which the identification saw:

- in the tracker's frame the campaign's frames are registered to that geometry first
  (calib.registration; the tracker may have moved since the calibration campaign);
- leg residuals `L0 + s q - |l|` at the measured poses [m], per leg;
- pose errors: forward kinematics of the measured legs against the measured pose, along
  and about X, Y, Z of the base frame [m, rad].

And whether the held-out data fit (fit_warnings): the "after" geometry worse than the
"before" (the geometry does not describe this machine), the whitened residuals' chi-square
against the stated noise (6n - 12 dof with the frames registered, 6n in the base frame;
the geometry's own uncertainty allowed for by geometry_allowance), and the line of the
largest residual when one pose stands out from the others (the rule of calib.robust).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.special import chdtri

from calib.adequacy import Adequacy, adequacy_from_chi2
from calib.errors import ConvergenceError, WorkspaceError
from calib.fk import forward_kinematics
from calib.frames import Frames
from calib.geometry import N_LEGS, Design
from calib.guards import check_quaternion_order
from calib.kinematics import residuals
from calib.measurements import Measurements
from calib.noise import PoseNoise
from calib.problem import N_FRAME, base_poses, linearise
from calib.procedure import check_consistent
from calib.registration import register_frames
from calib.result import Status
from calib.rotations import pose_error
from calib.textfile import csv_line

Array = NDArray[np.float64]
AXES: tuple[str, ...] = ("x", "y", "z", "rx", "ry", "rz")


@dataclass(frozen=True, eq=False)
class Holdout:
    """One geometry on one campaign.

    Attributes:
        leg_residuals: (n, 6) [m]. pose_errors: (n, 6) [m, rad].
        frames: the campaign's frames registered to this geometry (tracker frame), or None.
    """

    leg_residuals: Array
    pose_errors: Array
    frames: Frames | None
    whitened: Array | None = None

    @property
    def leg_rms(self) -> Array:
        """(6,) RMS leg residual per leg [m]."""
        out: Array = np.sqrt(np.mean(self.leg_residuals**2, axis=0))
        return out

    @property
    def leg_rms_all(self) -> float:
        """RMS over all legs and poses [m]."""
        return float(np.sqrt(np.mean(self.leg_residuals**2)))

    def to_dict(self) -> dict[str, Any]:
        e = self.pose_errors
        out: dict[str, Any] = {
            "leg_rms_m": self.leg_rms.tolist(),
            "leg_rms_all_m": self.leg_rms_all,
            "leg_max_abs_m": np.max(np.abs(self.leg_residuals), axis=0).tolist(),
            "pose_rms": dict(zip(AXES, np.sqrt(np.mean(e**2, axis=0)).tolist(), strict=True)),
            "pose_max_abs": dict(zip(AXES, np.max(np.abs(e), axis=0).tolist(), strict=True)),
        }
        if self.frames is not None:
            out.update(self.frames.to_dict())
        return out


def evaluate(
    design: Design, measurements: Measurements, frame: str, noise: PoseNoise, source: str
) -> Holdout:
    """Leg residuals and pose errors of `design` on the campaign (module docstring)."""
    frames = None
    check_quaternion_order(design, measurements, source)
    whitened = None
    if frame == "tracker":
        reg = register_frames(design, measurements, noise, source=source)
        if reg.status != Status.CONVERGED:
            raise ConvergenceError(
                f"{source}: registering the frames to the geometry did not converge in "
                f"{reg.iterations} steps; no validation"
            )
        frames, whitened = reg.frames, reg.whitened
    check_consistent(design, measurements, source, frames)
    p, R = base_poses(measurements, frames)
    r = residuals(design, p, R, measurements.encoders)
    fk = forward_kinematics(design, measurements.encoders, p, R)
    bad = np.flatnonzero(~fk.ok)
    if bad.size:
        raise WorkspaceError(
            f"{source}: forward kinematics fails at line {csv_line(int(bad[0]))} "
            f"({bad.size} of {len(measurements)} poses): legs outside the workspace?"
        )
    if whitened is None:
        whitened = linearise(design, measurements, 36, noise, None).whitened
    return Holdout(r, pose_error(fk.positions, fk.rotations, p, R), frames, whitened)


# "after" worse than "before" by more than this factor (leg residual RMS) is not noise.
WORSE_FACTOR = 1.1
_FALSE_ALARM = 0.01  # per data set, as calib.robust
_MAX_STANDING_OUT = 0.25
_LARGE_EVERYWHERE = 4.0  # robust variance scale: as calib.robust.RobustOptions
_FAR_OUT = 10.0  # then only a pose 10x the median pose's Mahalanobis residual is named


def geometry_allowance(data: object) -> float:
    """The factor by which an identified geometry's own uncertainty raises the expected
    chi-square of a later campaign's residuals, from the result's stored adequacy.

    With the later poses spread like the calibration's, the geometry error adds about
    p / m_c of the noise variance (p = model - 12 directions the frames do not absorb,
    m_c = the calibration's residual count ~ its dof + model). 1 when the geometry is
    not a result with an adequacy entry (a nominal: taken as exact); a re-registered
    result carries its geometry's figure in "registration".
    """
    if not isinstance(data, dict):
        return 1.0
    carried = data.get("registration")
    if "adequacy" not in data and isinstance(carried, dict):
        # A re-registered result (calib register): the calibration's figure, carried over.
        value = carried.get("geometry_allowance")
        if isinstance(value, float) and np.isfinite(value) and value >= 1.0:
            return value
        return 1.0
    fit, model = data.get("adequacy"), data.get("model")
    if not isinstance(fit, dict) or not isinstance(model, int) or isinstance(model, bool):
        return 1.0
    dof = fit.get("dof")
    if not isinstance(dof, int) or dof <= 0:
        return 1.0
    return 1.0 + max(model - 12, 0) / (dof + model)


def holdout_adequacy(whitened: Array, frame_unknowns: int, allowance: float) -> Adequacy | None:
    """The chi-square of the whitened residuals (n, d) over `allowance`, on nd - unknowns."""
    dof = int(whitened.size) - frame_unknowns
    if dof <= 0 or not np.all(np.isfinite(whitened)):
        return None
    return adequacy_from_chi2(float(np.sum(whitened**2)) / allowance, dof)


def standing_out_line(
    whitened: Array,
    residuals: Array,
    frame_unknowns: int,
    label: Callable[[int], str],
    what: str = "held-out residual",
) -> str | None:
    """The line of the pose whose Mahalanobis residual stands out from the others' (robust
    median scale, chi-square(d) quantile at 1 % / n), naming the largest residual's
    column by `label`; None when none, or too many, stand out, or the residuals are large
    on the median pose (a model error, not a blunder)."""
    n, d = whitened.shape
    if n < 3:
        return None
    d2 = np.sum(whitened**2, axis=1)
    expected = float(chdtri(d, 0.5)) * max(d - frame_unknowns / n, 1.0) / d
    scale = max(1.0, float(np.median(d2)) / expected)
    flagged = np.flatnonzero(d2 > scale * float(chdtri(d, _FALSE_ALARM / n)))
    if flagged.size == 0 or flagged.size > _MAX_STANDING_OUT * n:
        return None
    if scale > _LARGE_EVERYWHERE and d2[flagged].max() < _FAR_OUT**2 * np.median(d2):
        # Large everywhere: a model error, unless one pose is far beyond even that (a
        # blunder the registered frames spread over every pose: registration is not robust).
        return None
    worst = int(flagged[np.argmax(d2[flagged])])
    col = int(np.argmax(np.abs(residuals[worst])))
    return (
        f"the largest {what} is at line {csv_line(worst)} ({label(col)}: "
        f"{residuals[worst, col] * 1e3:.4g} mm; {math.sqrt(d2[worst] / (scale * d)):.3g}x "
        f"the median pose's, {flagged.size} pose(s) stand out): a blunder in that row?"
    )


def fit_warnings(
    before_rms: float | None,
    after_rms: float,
    fit: Adequacy | None,
    standing_out: str | None,
    what: str = "leg",
) -> list[str]:
    """The validation's warnings (module docstring); `fit` None: the noise is not known."""
    out = []
    # Worse but within the noise (a nominal already exact, the result's own std): silent.
    within_noise = fit is not None and fit.passed
    if before_rms is not None and after_rms > WORSE_FACTOR * before_rms and not within_noise:
        out.append(
            f"the result fits these held-out poses worse than the nominal ({what} residual "
            f"RMS {after_rms * 1e3:.4g} mm after, {before_rms * 1e3:.4g} mm before): the "
            "geometry does not describe this machine (a wrong file, another machine's "
            "result, or a changed leg order?)"
        )
    if fit is not None and not fit.passed:
        p_text = f"{fit.p_value:.2g}" if fit.p_value > 0 else "< 1e-300"
        out.append(
            f"the held-out {what} residuals are {fit.residual_factor:.3g}x the noise model "
            f"after calibration (chi-square {fit.chi2:.4g} on {fit.dof} dof, p = {p_text}): "
            "the result does not predict these poses (an error outside the model, the "
            "machine changed, a blunder, or noise figures too small)"
        )
    if standing_out is not None:
        out.append(standing_out)
    return out


def validate_warnings(
    before: Holdout | None, after: Holdout, frame: str, stated: bool, allowance: float
) -> tuple[Adequacy | None, list[str]]:
    """The adequacy of `after` (None without stated noise) and the warnings."""
    assert after.whitened is not None
    unknowns = N_FRAME if frame == "tracker" else 0
    fit = holdout_adequacy(after.whitened, unknowns, allowance) if stated else None
    line = standing_out_line(
        after.whitened, after.leg_residuals, unknowns, lambda c: f"leg {c + 1}"
    )
    before_rms = None if before is None else before.leg_rms_all
    return fit, fit_warnings(before_rms, after.leg_rms_all, fit, line)


def format_holdout(before: Holdout | None, after: Holdout, title: str) -> str:
    """The before/after table (mm, mrad), like `bench run`'s."""
    lines = [title]
    header = f"{'':24}" + "".join(f"{'leg ' + str(i + 1):>10}" for i in range(N_LEGS))
    lines.append(header + f"{'all':>10}")
    rows = [("after", after)] if before is None else [("before", before), ("after", after)]
    for name, h in rows:
        vals = "".join(f"{v * 1e3:10.4f}" for v in h.leg_rms)
        lines.append(
            f"{'leg residual RMS [mm] ' + name:<24}" + vals + f"{h.leg_rms_all * 1e3:10.4f}"
        )
    lines.append(f"{'':24}" + "".join(f"{a:>10}" for a in AXES))
    for name, h in rows:
        rms = np.sqrt(np.mean(h.pose_errors**2, axis=0)) * np.array([1e3] * 3 + [1e3] * 3)
        lines.append(f"{'pose RMS [mm|mrad] ' + name:<24}" + "".join(f"{v:10.4f}" for v in rms))
    return "\n".join(lines)
