"""The hidden truth in the frames an identification reports in, and registration errors.

Measured in the tracker's own frame, the base and platform frames are not observable
(DESIGN.md "Measuring frames (registration) and gauge"): the identification reports the
geometry in the gauge frames, where the identified b_i best fit the nominal b_i and the
a_i the nominal a_i. The truth is compared in the same frames: the true design moved by
the rigid changes (G of the base frame, H of the platform frame) that put *it* in the
gauge, the true measuring frames and the true poses with it. In the base frame nothing
moves (G = H = identity), except for a point tracker: its reflectors are platform points
like the a_i, so the platform frame is a gauge there too (G = identity, H the platform fit),
and the true targets move with it (H c_k).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.estimation.gauge import (
    design_in_gauge,
    frames_in_gauge,
    gauge_transforms,
    poses_in_gauge,
)
from calib.mechanism.design import Design
from calib.mechanism.frames import Frames, Transform
from calib.mechanism.rotations import matrix_to_rotvec

Array = NDArray[np.float64]
# Report units of the registration errors: mm and urad.
POSITION_UNIT, ROTATION_UNIT = "mm", "urad"
_TO_MM, _TO_URAD = 1e3, 1e6


@dataclass(frozen=True, eq=False)
class TruthInGauge:
    """The truth as the identification sees it.

    Attributes:
        design: the true design in the gauge frames (the true design in the base frame).
        frames: the true measuring frames in the gauge, None in the base frame.
        G: base-frame change, x_gauge = G x_true. H: platform-frame change.
        targets: (m, 3) the true reflectors in the gauge platform frame [m] (point
            trackers), None otherwise.
    """

    design: Design
    frames: Frames | None
    G: Transform
    H: Transform
    targets: Array | None = None

    @classmethod
    def of(
        cls,
        true: Design,
        nominal: Design,
        frames: Frames | None,
        targets: ArrayLike | None = None,
    ) -> TruthInGauge:
        """The truth in the gauge of `nominal` when `frames` or `targets` (m, 3) [m], the
        true reflectors of a point tracker, are identified; else as is."""
        if frames is None and targets is None:
            return cls(true, None, Transform.identity(), Transform.identity())
        G, H = gauge_transforms(true, nominal)
        if frames is None:
            G = Transform.identity()  # points in the base frame fix the base frame
        moved = None if frames is None else frames_in_gauge(frames, G, H)
        c = None if targets is None else H.apply(targets)
        return cls(design_in_gauge(true, G, H), moved, G, H, c)

    @property
    def moved(self) -> bool:
        """True when the gauge frames differ from the true ones."""
        return self.frames is not None or self.targets is not None

    def poses(self, p: ArrayLike, R: ArrayLike) -> tuple[Array, Array]:
        """True platform poses (n, 3) [m], (n, 3, 3) in the gauge frames (as is in base)."""
        p_arr, R_arr = np.asarray(p, dtype=float), np.asarray(R, dtype=float)
        if not self.moved:
            return p_arr, R_arr
        return poses_in_gauge(p_arr, R_arr, self.G, self.H)

    def design_in_true_frames(self, design: Design) -> Design:
        """A design of the gauge frames (an identified one) moved back into the true frames."""
        if not self.moved:
            return design
        Gi, Hi = self.G.inverse(), self.H.inverse()
        return Design(
            Gi.apply(design.base_joints),
            Hi.apply(design.platform_joints),
            design.leg_offsets,
            design.stroke,
            design.leg_scales,
        )


def transform_error(estimate: Transform, truth: Transform) -> tuple[float, float]:
    """(position error [m], rotation angle of R_est R_true^T [rad]) of one transform."""
    dp = float(np.linalg.norm(estimate.position - truth.position))
    angle = float(np.linalg.norm(matrix_to_rotvec(estimate.rotation @ truth.rotation.T)))
    return dp, angle


@dataclass(frozen=True)
class RegistrationErrors:
    """Identified measuring frames against the truth in the gauge.

    Attributes:
        base_in_tracker: (position [m], rotation [rad]) error of T_tb.
        marker_in_platform: (position [m], rotation [rad]) error of T_pm; None for a point
            tracker, which measures no target frame (its targets: TargetErrors).
    """

    base_in_tracker: tuple[float, float]
    marker_in_platform: tuple[float, float] | None

    @classmethod
    def of(cls, identified: Frames, truth: Frames, points: bool = False) -> RegistrationErrors:
        """The errors of both frames, or of base_in_tracker alone with `points`."""
        marker = None
        if not points:
            marker = transform_error(identified.marker_in_platform, truth.marker_in_platform)
        return cls(transform_error(identified.base_in_tracker, truth.base_in_tracker), marker)

    def rows(self) -> tuple[tuple[str, float, float], ...]:
        """(name, position [m], rotation [rad]) per frame, in table order."""
        out: tuple[tuple[str, float, float], ...] = (("base_in_tracker", *self.base_in_tracker),)
        if self.marker_in_platform is not None:
            out += (("marker_in_platform", *self.marker_in_platform),)
        return out

    def figures(self) -> dict[str, Any]:
        """Report units (mm, urad), keyed by frame."""
        out: dict[str, Any] = {"position_unit": POSITION_UNIT, "rotation_unit": ROTATION_UNIT}
        for name, dp, angle in self.rows():
            out[name] = {"position": dp * _TO_MM, "rotation": angle * _TO_URAD}
        return out

    def table(self) -> str:
        """The registration block of the run's table (`%.3e`, like the rest of it)."""
        lines = [
            "Registration error vs hidden truth (in the gauge)",
            f"{'':<20}{'pos [' + POSITION_UNIT + ']':>12}{'rot [' + ROTATION_UNIT + ']':>12}",
        ]
        for name, dp, angle in self.rows():
            lines.append(f"{name:<20}{dp * _TO_MM:>12.3e}{angle * _TO_URAD:>12.3e}")
        return "\n".join(lines) + "\n"


@dataclass(frozen=True, eq=False)
class TargetErrors:
    """A point tracker's reflectors against the truth in the gauge (platform frame).

    Attributes:
        before: (m, 3) nominal minus true targets [m]. after: (m, 3) identified minus
            true [m]. std: (m, 3) the identification's std of the targets [m].
    """

    before: Array
    after: Array
    std: Array

    @classmethod
    def of(
        cls, nominal: ArrayLike, identified: ArrayLike, truth: ArrayLike, std: ArrayLike
    ) -> TargetErrors:
        """Errors of nominal and identified targets (m, 3) [m] against `truth` (m, 3)."""
        t = np.asarray(truth, dtype=float)
        return cls(
            np.asarray(nominal, dtype=float) - t,
            np.asarray(identified, dtype=float) - t,
            np.asarray(std, dtype=float),
        )

    def rows(self) -> list[tuple[str, float, float, float]]:
        """(name, |before| [m], |after| [m], predicted |after| [m]) per target: the last is
        sqrt of the summed variances, the RMS length the std predict for the error."""
        b = np.linalg.norm(self.before, axis=1)
        a = np.linalg.norm(self.after, axis=1)
        s = np.sqrt(np.sum(self.std**2, axis=1))
        return [(f"target {k + 1}", float(b[k]), float(a[k]), float(s[k])) for k in range(b.size)]

    def figures(self) -> dict[str, Any]:
        """Report unit mm: per target the error lengths, the identified error by axis and
        its std (platform axes of the gauge)."""
        targets = []
        for (_, b, a, s), e, sd in zip(self.rows(), self.after, self.std, strict=True):
            targets.append(
                {
                    "before": b * _TO_MM,
                    "after": a * _TO_MM,
                    "predicted_after": s * _TO_MM,
                    "after_xyz": (e * _TO_MM).tolist(),
                    "std_xyz": (sd * _TO_MM).tolist(),
                }
            )
        return {"unit": POSITION_UNIT, "targets": targets}

    def table(self) -> str:
        """The target block of the run's table (`%.3e`)."""
        lines = [
            f"Target error vs hidden truth (in the gauge) [{POSITION_UNIT}]",
            f"{'':<12}{'before':>12}{'after':>12}{'predicted':>12}",
        ]
        for name, b, a, s in self.rows():
            lines.append(f"{name:<12}{b * _TO_MM:>12.3e}{a * _TO_MM:>12.3e}{s * _TO_MM:>12.3e}")
        return "\n".join(lines) + "\n"
