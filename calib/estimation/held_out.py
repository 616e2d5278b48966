"""One geometry's residuals on a held-out campaign: the record each instrument gives.

The one held-out flow (calib.estimation.validation.evaluate) asks the observation model for
its record: HeldOut is what the flow's tests read (whitened residuals, the residuals and
their columns' names, the geometry's share), and every record writes its JSON entry and
the before/after table. Pose data add the forward-kinematics pose errors (Holdout), point
data the per-target RMS (PointRegistration).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, Self

import numpy as np
from numpy.typing import NDArray

from calib.errors import WorkspaceError
from calib.estimation.geometry_share import GeometryShare
from calib.estimation.point_forward import N_TRACKER
from calib.estimation.problem import N_FRAME
from calib.files.textfile import csv_line
from calib.mechanism.design import N_LEGS
from calib.mechanism.fk import FKResult
from calib.mechanism.frames import Frames, Transform
from calib.mechanism.rotations import pose_error

Array = NDArray[np.float64]
AXES: tuple[str, ...] = ("x", "y", "z", "rx", "ry", "rz")


class HeldOut(Protocol):
    """One geometry's residuals on a held-out campaign of any instrument."""

    @property
    def whitened(self) -> Array: ...
    @property
    def residuals(self) -> Array: ...
    @property
    def rms(self) -> float: ...
    @property
    def share(self) -> GeometryShare | None: ...
    @property
    def what(self) -> str: ...
    @property
    def registered(self) -> str: ...
    def label(self, column: int) -> str: ...
    def frame_unknowns(self, frame: str) -> int: ...
    def to_dict(self) -> dict[str, Any]: ...
    def table(self, before: Self | None, title: str) -> str: ...


@dataclass(frozen=True, eq=False)
class Holdout:
    """One geometry on one pose campaign.

    Attributes:
        leg_residuals: (n, 6) [m]. pose_errors: (n, 6) [m, rad].
        frames: the campaign's frames registered to this geometry (tracker frame), or None.
        whitened: (n, 6). share: the geometry's own uncertainty on these poses.
        what: what a residual column is ("leg"; "chain" on PUS and RSS machines).
    """

    leg_residuals: Array
    pose_errors: Array
    frames: Frames | None
    whitened: Array
    share: GeometryShare | None = None
    what: str = "leg"

    registered = "frames"  # what the tracker frame re-registers

    @property
    def residuals(self) -> Array:
        """(n, 6) the leg residuals [m] (HeldOut)."""
        return self.leg_residuals

    @property
    def rms(self) -> float:
        """RMS over all legs and poses [m] (HeldOut)."""
        return self.leg_rms_all

    def label(self, column: int) -> str:
        """A residual column named by `what`: "leg 3" (a chain machine's "chain 3")."""
        return f"{self.what} {column + 1}"

    def frame_unknowns(self, frame: str) -> int:
        """The frame parameters the registration fitted to these residuals."""
        return N_FRAME if frame == "tracker" else 0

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

    def table(self, before: Holdout | None, title: str) -> str:
        """The before/after table (mm, mrad), like `bench run`'s; its residual columns
        named by `what` ("leg 3", "chain 3"), the labels in a column that holds them."""
        lines = [title]
        rows = [("after", self)] if before is None else [("before", before), ("after", self)]
        width = len(f"{self.what} residual RMS [mm] before ")
        header = "".join(f"{self.label(i):>10}" for i in range(N_LEGS))
        lines.append(f"{'':{width}}" + header + f"{'all':>10}")
        for name, h in rows:
            vals = "".join(f"{v * 1e3:10.4f}" for v in h.leg_rms)
            label = f"{self.what} residual RMS [mm] {name}"
            lines.append(f"{label:<{width}}" + vals + f"{h.leg_rms_all * 1e3:10.4f}")
        lines.append(f"{'':{width}}" + "".join(f"{a:>10}" for a in AXES))
        for name, h in rows:
            rms = np.sqrt(np.mean(h.pose_errors**2, axis=0)) * np.array([1e3] * 3 + [1e3] * 3)
            label = f"pose RMS [mm|mrad] {name}"
            lines.append(f"{label:<{width}}" + "".join(f"{v:10.4f}" for v in rms))
        return "\n".join(lines)


def point_label(column: int) -> str:
    """A point residual column named: "target 2 y"."""
    return f"target {column // 3 + 1} {'xyz'[column % 3]}"


def pose_holdout(
    residuals: Array,
    fk: FKResult,
    p: Array,
    R: Array,
    frames: Frames | None,
    whitened: Array,
    share: GeometryShare,
    source: str,
    joints: str = "legs",
    what: str = "leg",
) -> Holdout:
    """A pose campaign's record: its residuals (n, 6) [m] (each a `what`'s) and the pose
    errors of the forward kinematics `fk` of its readings against the measured poses
    (p, R) in the base frame; WorkspaceError naming the line of the first pose where the
    FK fails (`joints`: what is then outside the workspace)."""
    bad = np.flatnonzero(~fk.ok)
    if bad.size:
        raise WorkspaceError(
            f"{source}: forward kinematics fails at line {csv_line(int(bad[0]))} "
            f"({bad.size} of {len(p)} poses): {joints} outside the workspace?"
        )
    errors = pose_error(fk.positions, fk.rotations, p, R)
    return Holdout(residuals, errors, frames, whitened, share, what)


@dataclass(frozen=True, eq=False)
class PointRegistration:
    """base_in_tracker of a point campaign (identity in the base frame), its point
    residuals (n, 3m) [m] and whitened ones, the geometry's share."""

    base_in_tracker: Transform
    iterations: int
    residuals: Array
    whitened: Array
    share: GeometryShare | None = None

    what = "point"
    registered = "tracker"

    @property
    def rms(self) -> float:
        return float(np.sqrt(np.mean(self.residuals**2)))

    def label(self, column: int) -> str:
        """A point residual column named: "target 2 y"."""
        return point_label(column)

    def frame_unknowns(self, frame: str) -> int:
        """The frame parameters the registration fitted to these residuals."""
        return N_TRACKER if frame == "tracker" else 0

    def to_dict(self) -> dict[str, Any]:
        k = self.residuals.shape[1] // 3
        per = np.sqrt(np.mean(self.residuals.reshape(-1, k, 3) ** 2, axis=(0, 2)))
        return {
            "point_rms_m": self.rms,
            "point_rms_per_target_m": per.tolist(),
            "point_max_abs_m": float(np.abs(self.residuals).max()),
            "base_in_tracker": self.base_in_tracker.to_dict(),
        }

    def table(self, before: PointRegistration | None, title: str) -> str:
        """Before/after point residual RMS per target [mm]."""
        k = self.residuals.shape[1] // 3
        lines = [
            title,
            f"{'':28}"
            + "".join(f"{'target ' + str(t + 1):>11}" for t in range(k))
            + f"{'all':>11}",
        ]
        for name, r in (("before", before), ("after", self)):
            if r is None:
                continue
            per = np.sqrt(np.mean(r.residuals.reshape(-1, k, 3) ** 2, axis=(0, 2)))
            lines.append(
                f"{'point residual RMS [mm] ' + name:<28}"
                + "".join(f"{v * 1e3:11.4f}" for v in per)
                + f"{r.rms * 1e3:11.4f}"
            )
        return "\n".join(lines)
