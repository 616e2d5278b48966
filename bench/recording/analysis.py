"""The run's analysis views, the first part of the Recorder: `AnalysisContent`.

Charts (bench.recording.chart) built when the recording closes from what the Recorder
was given: the identification's convergence, the per-leg residuals against the leg
displacement (where a leg-scale error shows as a slope and a leg-offset error as an
offset), the validation errors before and after; and the workspace accuracy map, whose
per-pose predicted std the caller passes (`log_accuracy_map`, bench.recording.accuracy
computes them). What was logged is gathered in `self.layout` for the blueprint.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import ArrayLike, NDArray

from bench.recording.blueprint import (
    ACCURACY,
    CHARTS,
    CONVERGENCE,
    LEG_RESIDUALS,
    VALIDATION,
    RunLayout,
)
from bench.recording.chart import Axis, Chart, Series, colour_scale
from bench.recording.common import LEG_COLORS
from bench.recording.stream import RecordingFile
from calib.mechanism.design import N_LEGS, Design
from calib.mechanism.ik import inverse_kinematics

Array = NDArray[np.float64]
_VALIDATION_STYLE = {
    ("fk", "before"): ("(a) FK before", (215, 40, 40), True),
    ("bench", "before"): ("(b) bench before", (245, 150, 50), False),
    ("fk", "after"): ("(a) FK after", (30, 100, 220), True),
    ("bench", "after"): ("(b) bench after", (40, 190, 220), False),
    ("held_out", "before"): ("held-out before (nominal)", (215, 40, 40), True),
    ("held_out", "after"): ("held-out after", (30, 100, 220), True),
}


def _fit_line(q: Array, r: Array) -> Array:
    """Least-squares r = c + k q: the two end points (2, 2) over the range of q."""
    A = np.stack([np.ones_like(q), q], axis=1)
    (c, k), *_ = np.linalg.lstsq(A, r, rcond=None)
    ends = np.array([q.min(), q.max()])
    out: Array = np.stack([ends, c + k * ends], axis=1)
    return out


OUTLIER_COLOR = (20, 20, 20)


def _readable(values: ArrayLike, si: str) -> tuple[Array, str]:
    """SI values in micro-units, or milli-units when the largest reaches 1000 of those
    (a legend of '4.02e+03 µm' reads worse than '4.02 mm')."""
    v = np.asarray(values, dtype=float) * 1e6
    if v.size and float(v.max()) >= 1e3:
        return v * 1e-3, f"m{si}"
    return v, f"µ{si}"


def leg_residual_chart(
    q_m: Array,
    r_m: Array,
    marks: Sequence[int] = (),
    marks_name: str = "",
    against: tuple[str, float, str] | None = None,
    part: str = "leg",
) -> Chart:
    """Leg residuals r (n, 6) [m] against the leg displacements q (n, 6) [m], one colour a
    leg, with each leg's fitted line (a scale error shows as a slope, an offset error as
    an offset); the poses `marks` (row indices) ringed in black, named `marks_name`.
    `against`: (x title, scale to display units, caption) for another per-leg quantity
    in place of q (a term's covariate, bench.recording.terms); `part` names a column
    ("chain" on PUS and RSS)."""
    title, scale, caption = against or (
        "leg displacement q [mm]",
        1e3,
        "lines: fit per leg; slope = scale error, offset = offset error",
    )
    q = q_m * scale
    r_um = r_m * 1e6
    series = []
    for i in range(N_LEGS):
        color = LEG_COLORS[i % len(LEG_COLORS)]
        series.append(Series(f"{part} {i + 1}", q[:, i], r_um[:, i], color, line=False,
                             marker=2.2))  # fmt: skip
    for i in range(N_LEGS):
        color = LEG_COLORS[i % len(LEG_COLORS)]
        ends = _fit_line(q[:, i], r_um[:, i])
        series.append(Series("", ends[:, 0], ends[:, 1], color, marker=0.0, width=1.0,
                             draw_order=12.0))  # fmt: skip
    rows = np.asarray(marks, dtype=np.intp)
    if rows.size:
        series.append(Series(marks_name, q[rows].ravel(), r_um[rows].ravel(), OUTLIER_COLOR,
                             line=False, marker=3.6, draw_order=9.0))  # fmt: skip
    return Chart(
        Axis.fit(title, q),
        Axis.fit("µm", r_um, zero=True),
        series,
        references=[("", 0.0, (120, 120, 120))],
        caption=caption,
    )


class AnalysisContent(RecordingFile):
    """Charts and the accuracy map of the run (module docstring)."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        blueprint: rrb.Blueprint | None,
        recording_id: str | None = None,
    ) -> None:
        super().__init__(path, blueprint, recording_id)
        self.layout = RunLayout()
        # Blocks of poses drawn by log_poses (first pose index, design, p (n, 3), R (n, 3, 3)),
        # whose leg displacements are solved only if a chart needs them, and of leg
        # displacements given by the caller (first pose index, q (n, 6) [m]).
        self._drawn: list[tuple[int, Design, Array, Array]] = []
        self._given_q: list[tuple[int, Array]] = []
        self._trace: tuple[Array, Array] | None = None
        self._parameter_rms: tuple[float, float, int] | None = None
        self._leg_residuals: tuple[int, Array] | None = None
        self._validation_errors: dict[str, tuple[Array, Array]] = {}

    # --- public ----------------------------------------------------------------------

    def log_chart(self, name: str, title: str, chart: Chart) -> None:
        """A static chart under /charts/<name>, shown in the default layout as `title`."""
        self._log_chart(f"{CHARTS}/{name}", chart)
        self.layout.charts[name] = (title, chart)

    def log_leg_displacements(self, first_index: int, q: ArrayLike) -> None:
        """Leg displacements q (n, 6) [m] of poses first_index.. (the encoder readings).

        Optional: log_poses keeps the poses it draws, whose true displacements (their IK)
        the residual chart uses unless this gives the readings themselves.
        """
        self._given_q.append((first_index, np.asarray(q, dtype=float)))

    def log_accuracy_map(
        self, positions: ArrayLike, position_std: ArrayLike, orientation_std: ArrayLike
    ) -> None:
        """The workspace accuracy map: poses at positions (n, 3) [m] coloured by the
        predicted position std (n,) [m] and orientation std (n,) [rad] of the identified
        model, under /accuracy/position and /accuracy/orientation, each with a colour
        legend in um or urad (bench.recording.accuracy.workspace_accuracy gives them)."""
        p = np.asarray(positions, dtype=float)
        centre = 0.5 * (p.min(axis=0) + p.max(axis=0))
        rel = p - centre
        half = np.maximum(np.max(np.abs(rel), axis=0), 1e-3)  # (3,) [m]
        extent = float(half.max())
        n = p.shape[0]
        titles = []
        for part, values, unit, name in (
            ("position", *_readable(position_std, "m"), "position std"),
            ("orientation", *_readable(orientation_std, "rad"), "orientation std"),
        ):
            lo, hi = float(values.min()), float(values.max())
            self._log(
                f"{ACCURACY}/{part}/poses",
                rr.Points3D(
                    rel,
                    colors=colour_scale(values, lo, hi),
                    radii=rr.Radius.ui_points(3.5),
                    labels=[f"{v:.3g} {unit}" for v in values],
                    show_labels=False,
                ),
                static=True,
            )
            self._legend(f"{ACCURACY}/{part}", lo, hi, unit, half)
            titles.append(f"predicted {name} [{unit}] over {n} poses")
        self.layout.accuracy = (titles[0], titles[1])
        self.layout.accuracy_extent = extent

    # --- gathered by the Recorder's methods ---------------------------------------------

    def _keep_poses(self, first_index: int, design: Design, p: Array, R: Array) -> None:
        self._drawn.append((first_index, design, p, R))

    def _displacements(self, first_index: int, n: int) -> Array | None:
        """q (n, 6) [m] of poses first_index..: the readings given where given (the last
        given wins), else the inverse kinematics of the first drawn; None when a pose
        has neither."""
        out = np.zeros((n, N_LEGS))
        known = np.zeros(n, dtype=bool)

        def overlap(first: int, count: int) -> tuple[int, int]:
            """The block's rows lo:hi (its own numbering) that fall in the range."""
            return max(first_index - first, 0), min(first_index + n - first, count)

        # Blocks as arrays, not a dict per pose: a large run has 1e5 poses. Drawn poses
        # are solved here, for the overlap only (the validation poses never are).
        for first, design, p, R in reversed(self._drawn):
            lo, hi = overlap(first, p.shape[0])
            if lo < hi:
                out[first + lo - first_index : first + hi - first_index] = inverse_kinematics(
                    design, p[lo:hi], R[lo:hi]
                )
                known[first + lo - first_index : first + hi - first_index] = True
        for first, q in self._given_q:
            lo, hi = overlap(first, q.shape[0])
            if lo < hi:
                out[first + lo - first_index : first + hi - first_index] = q[lo:hi]
                known[first + lo - first_index : first + hi - first_index] = True
        return out if known.all() else None

    def _finish_charts(self) -> None:
        """Log the charts whose data came in several calls (at close)."""
        if self._trace is not None:
            self._convergence_chart(*self._trace)
        if self._leg_residuals is not None:
            self._leg_residual_chart(*self._leg_residuals)
        if self._validation_errors:
            self._validation_chart()

    # --- charts ------------------------------------------------------------------------

    def _legend(self, entity: str, lo: float, hi: float, unit: str, half: Array) -> None:
        """A colour bar of 5 labelled swatches beside the grid (lowest at the bottom), the
        grid's box, and what the grid is, written above it."""
        values = np.linspace(lo, hi, 5)
        extent = float(half.max())
        z = np.linspace(-1.3 * extent, 1.3 * extent, 5)
        swatches = np.stack([np.full(5, 1.7 * extent), np.zeros(5), z], axis=1)
        box = np.array([-half, half])
        sizes = (
            " x ".join(f"±{h * 1e3:.0f}" for h in half)
            if np.ptp(half) > 1e-6
            else (f"±{extent * 1e3:.0f}")
        )
        self._log(
            f"{entity}/legend",
            rr.Points3D(
                # What the grid is: just above its box (a flat grid's too), left of the
                # colour bar's column so that neither covers the other.
                np.concatenate([swatches, [[-1.5 * extent, 0.0, half[2] + 0.35 * extent]]]),
                colors=np.concatenate([colour_scale(values, lo, hi), [[90, 90, 90]]]),
                radii=rr.Radius.ui_points(np.array([7.0] * 5 + [0.01])),
                labels=[f"{v:.3g} {unit}" for v in values] + [f"grid {sizes} mm, home orientation"],
                show_labels=True,
            ),
            static=True,
        )
        self._log(
            f"{entity}/grid_box",
            rr.Boxes3D(mins=box[0], sizes=box[1] - box[0], colors=[(150, 150, 150)],
                       radii=rr.Radius.ui_points(0.5)),
            static=True,
        )  # fmt: skip

    def _convergence_chart(self, rms: Array, step: Array) -> None:
        it = np.arange(1, rms.size + 1, dtype=float)
        series = [
            Series("residual RMS", it, rms, (240, 140, 20), marker=3.0),
            Series("step", it, step, (60, 120, 220), marker=3.0),
        ]
        if self._parameter_rms is not None:
            before, after, iterations = self._parameter_rms
            series.append(Series(
                "parameter error RMS", [0.0, float(iterations)], [before, after],
                (40, 160, 70), marker=3.5,
            ))  # fmt: skip
        xs = np.concatenate([np.asarray(s.x, float) for s in series])
        ys = np.concatenate([np.asarray(s.y, float) for s in series])
        x_axis = Axis("iteration (0: nominal)", -0.3, float(xs.max()) + 0.3)
        chart = Chart(
            x_axis, Axis.fit("µm", ys, log=True), series,
            caption="parameter error: against the hidden truth",
        )  # fmt: skip
        self.log_chart(CONVERGENCE, "identification per iteration [µm, log]", chart)

    def _leg_residual_chart(self, first: int, r: Array) -> None:
        q_m = self._displacements(first, r.shape[0])
        if q_m is None:
            return
        chart = leg_residual_chart(q_m, r)
        self.log_chart(LEG_RESIDUALS, "leg residual [µm] vs displacement [mm]", chart)

    def _validation_chart(self) -> None:
        series = []
        for (name, when), (label, color, line) in _VALIDATION_STYLE.items():
            if name not in self._validation_errors:
                continue
            errors = self._validation_errors[name][0 if when == "before" else 1]
            norm = np.linalg.norm(errors[:, :3], axis=1) * 1e6
            x = np.arange(1, norm.size + 1, dtype=float)
            series.append(Series(label, x, norm, color, line=line, marker=2.8 if line else 3.5))
        xs = np.concatenate([np.asarray(s.x, float) for s in series])
        ys = np.concatenate([np.asarray(s.y, float) for s in series])
        # In the tracker's frame the errors are absolute in the base frame the identified
        # joints define, which is itself known only to their std: larger than in a base-
        # frame run at the same noise, and a new user should not take them for a failure.
        caption = "in the identified base frame (known to the joints' std)"
        if "held_out" in self._validation_errors:
            # Measured poses against the legs' forward kinematics, each campaign's frames
            # registered to the geometry: relative to those frames, not absolute.
            caption = "legs' FK against the measured pose, frames re-registered"
        chart = Chart(
            Axis("validation pose", 0.5, float(xs.max()) + 0.5),
            Axis.fit("µm", ys, log=True),
            series,
            caption=caption
            if self.layout.tracker_frame or "held_out" in self._validation_errors
            else "",
        )
        self.log_chart(VALIDATION, "validation position error [µm, log]", chart)
