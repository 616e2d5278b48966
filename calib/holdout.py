"""Held-out validation of a geometry on a measurement campaign (`python -m calib validate`).

For each geometry (the nominal before calibration, the result after) and the same
measurements, none of which the identification saw:

- in the tracker's frame the campaign's frames are registered to that geometry first
  (calib.registration; the tracker may have moved since the calibration campaign);
- leg residuals `L0 + s q - |l|` at the measured poses [m], per leg;
- pose errors: forward kinematics of the measured legs against the measured pose, along
  and about X, Y, Z of the base frame [m, rad].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.errors import ConvergenceError, WorkspaceError
from calib.fk import forward_kinematics
from calib.frames import Frames
from calib.geometry import N_LEGS, Design
from calib.guards import check_quaternion_order
from calib.kinematics import residuals
from calib.measurements import Measurements
from calib.noise import PoseNoise
from calib.problem import base_poses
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
    if frame == "tracker":
        reg = register_frames(design, measurements, noise, source=source)
        if reg.status != Status.CONVERGED:
            raise ConvergenceError(
                f"{source}: registering the frames to the geometry did not converge in "
                f"{reg.iterations} steps; no validation"
            )
        frames = reg.frames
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
    return Holdout(r, pose_error(fk.positions, fk.rotations, p, R), frames)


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
