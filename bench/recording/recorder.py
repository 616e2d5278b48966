"""The `.rrd` of one bench experiment (`python -m bench run`): `Recorder`.

Written atomically (bench.recording.stream); what the tracker sees is logged by the
methods of bench.recording.tracker, the charts and the accuracy map by those of
bench.recording.analysis, the rest (geometry, poses, identification, validation) here.
On close the default blueprint is built from what was logged (bench.recording.blueprint);
a subclass that adds views overrides `blueprint`. No viewer is spawned.

Labels are drawn only where they help: leg numbers at the nominal base joints; every
other label (legs, joints, arrows) shows on hover, and the arrows' magnification is in
the 3D view's title.
"""

from __future__ import annotations

import os

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import ArrayLike, NDArray

from bench.recording.blueprint import RunLayout, run_blueprint
from bench.recording.columns import (
    leg_columns,
    platform_tops,
    pose_indexes,
    reading_columns,
    transform_columns,
)
from bench.recording.common import (
    DESIGN_COLORS,
    ITERATION_TIMELINE,
    LEG_COLORS,
    POSE_TIMELINE,
    closed,
    magnification,
    tidy_numbers,
    xyzw,
)
from bench.recording.tracker import TARGETS, TRACKER_FRAME, TrackerContent
from calib.mechanism.design import N_LEGS, Design

__all__ = ["TARGETS", "TRACKER_FRAME", "Recorder", "default_blueprint"]

Array = NDArray[np.float64]
JOINT_ARROW_LENGTH = 0.2  # [m] the largest joint-error arrow, beside a 1 m bench
_PAYLOAD_COLOR = (200, 150, 60)
_XYZ_COLORS = [(215, 40, 40), (40, 160, 70), (40, 80, 220)]
# Joint centres millimetres apart: nested dots, the nominal largest, so all three show.
_JOINT_SIZES = {"nominal": 5.5, "true": 4.0, "identified": 2.5}


def default_blueprint(layout: RunLayout | None = None) -> rrb.Blueprint:
    """The run's layout (bench.recording.blueprint) for what `layout` says was logged;
    without one, that of a typical run (no figures in the titles)."""
    return run_blueprint(RunLayout.generic() if layout is None else layout)


class Recorder(TrackerContent):
    """Log one experiment into `path` (`.rrd`), written atomically on `close`.

    Use as a context manager: on an exception the temporary file is removed and nothing
    appears under `path`.
    """

    def __init__(self, path: str | os.PathLike[str], recording_id: str | None = None) -> None:
        super().__init__(path, None, recording_id)

    def blueprint(self) -> rrb.Blueprint:
        """The default layout of what was logged (called on close, after the charts)."""
        return default_blueprint(self.layout)

    def _finish(self) -> rrb.Blueprint | None:
        self._finish_charts()
        return self.blueprint()

    # --- content ---------------------------------------------------------------------

    def log_text(self, name: str, text: str) -> None:
        """A static text block under /log/<name> (configuration, result table): a TextLog,
        and in the same row a TextDocument (monospaced) that the layout shows as text."""
        text = tidy_numbers(text)  # a configuration's 9.999999999999999e-06 reads as 1e-05
        document = rr.TextDocument(f"```\n{text}\n```", media_type=rr.MediaType.MARKDOWN)
        self._log(f"log/{name}", rr.TextLog(text), document, static=True)
        if name not in self.layout.texts:
            self.layout.texts.append(name)

    def log_designs(self, designs: dict[str, Design], magnify: float | None = None) -> float:
        """Static base and platform outlines and the joint centres of each named design.

        `designs` maps "nominal", "true", "identified" to a Design. Base joints go to
        /world/base/joints/<name>, platform joints (platform frame) under /world/platform.
        Arrows nominal -> true joint centre under .../joint_errors, magnified by `magnify`
        (else a 1-2-5 factor that draws the largest at most JOINT_ARROW_LENGTH long), and
        true -> identified under .../joint_errors_remaining, magnified by their own
        factor; both factors are in their labels and in the 3D view's title. Returns the
        first.
        """
        true = designs["true"]
        self._outlines(true)
        self._joint_points(designs)
        nominal = designs.get("nominal")
        if nominal is None:
            return 1.0
        factor = self._joint_arrows(nominal, true, "joint_errors", "nominal->true", magnify,
                                    (220, 30, 30))  # fmt: skip
        self.layout.hidden_factor = factor
        identified = designs.get("identified")
        if identified is not None:
            self.layout.remaining_factor = self._joint_arrows(
                true, identified, "joint_errors_remaining", "true->identified", None,
                DESIGN_COLORS["identified"],
            )  # fmt: skip
        return factor

    def log_payload(self, com: ArrayLike, radius: float, label: str) -> None:
        """Static: the payload as a sphere of `radius` [m] at its centre of mass `com` (3,)
        [m] in the platform frame (under /world/platform, so it rides with the platform)."""
        self._log(
            "world/platform/payload",
            rr.Ellipsoids3D(
                centers=[np.asarray(com, dtype=float)],
                half_sizes=[[radius] * 3],
                colors=[_PAYLOAD_COLOR],
                fill_mode=rr.components.FillMode.Solid,
                labels=[label],
                show_labels=False,
            ),
            static=True,
        )

    def _outlines(self, design: Design) -> None:
        """The scene's axes and the base and platform outlines through `design`'s joints."""
        self.layout.scene = True
        self._log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for frame, joints, color in (
            ("base", design.base_joints, (90, 90, 90)),
            ("platform", design.platform_joints, (40, 90, 200)),
        ):
            self._log(
                f"world/{frame}/outline",
                rr.LineStrips3D([closed(joints)], colors=[color], radii=0.003),
                static=True,
            )

    def _joint_points(self, designs: dict[str, Design]) -> None:
        """Each named design's joint centres (nested dots), leg numbers at the nominal."""
        for name, design in designs.items():
            color = DESIGN_COLORS.get(name, (255, 255, 255))
            # Leg numbers once, at the nominal base joints; the rest on hover.
            numbers = name == "nominal"
            labels = [f"{i + 1}" if numbers else f"leg {i + 1} ({name})" for i in range(N_LEGS)]
            for frame, joints in (
                ("base", design.base_joints),
                ("platform", design.platform_joints),
            ):
                self._log(
                    f"world/{frame}/joints/{name}",
                    rr.Points3D(
                        joints,
                        colors=[color],
                        radii=rr.Radius.ui_points(_JOINT_SIZES.get(name, 3.0)),
                        labels=labels,
                        show_labels=numbers and frame == "base",
                    ),
                    static=True,
                )

    def _joint_arrows(
        self,
        start: Design,
        end: Design,
        entity: str,
        what: str,
        magnify: float | None,
        color: tuple[int, int, int],
    ) -> float:
        """Arrows start -> end joint centre in both frames, magnified; returns the factor."""
        db = end.base_joints - start.base_joints
        da = end.platform_joints - start.platform_joints
        factor = magnify or magnification(
            np.concatenate([db, da]), JOINT_ARROW_LENGTH, (1.0, 2.0, 5.0)
        )
        label = f"joint error {what} x{factor:g}"
        for frame, origin, delta in (
            ("base", start.base_joints, db),
            ("platform", start.platform_joints, da),
        ):
            self._log(
                f"world/{frame}/{entity}",
                rr.Arrows3D(
                    origins=origin,
                    vectors=factor * delta,
                    colors=[color],
                    radii=0.0025,
                    labels=[label] + [""] * (N_LEGS - 1),
                    show_labels=False,
                ),
                static=True,
            )
        return factor

    def log_poses(
        self,
        first_index: int,
        design: Design,
        p: ArrayLike,
        R: ArrayLike,
        sim_times: ArrayLike | None = None,
        measured_p: ArrayLike | None = None,
        measured_R: ArrayLike | None = None,
        label: str = "",
        measured_entity: str = "world/tracker",
    ) -> None:
        """Per pose: the platform transform, the six legs and (if given) the tracker reading.

        p (n, 3) [m], R (n, 3, 3): the platform poses (the truth); legs run from b_i to
        p + R a_i of `design`. measured_p (n, 3), measured_R (n, 3, 3): the tracker, in
        the frame of `measured_entity`'s parent (TRACKER_FRAME when it measures in its own).
        sim_times (n,) [s]. Pose k is logged at pose index first_index + k.
        """
        p_arr = np.asarray(p, dtype=float)
        R_arr = np.asarray(R, dtype=float)
        n = p_arr.shape[0]
        times = None if sim_times is None else np.asarray(sim_times, dtype=float)
        if n == 0:
            return
        tops = platform_tops(p_arr, R_arr, design.platform_joints)
        self._keep_poses(first_index, design, p_arr, R_arr)
        if self.layout.look_at is None:
            self.layout.look_at = p_arr.mean(axis=0)
        # The whole batch in one call per entity (bench.recording.columns): the rows of a
        # per-pose `rr.log` loop (bench.recording.rows) at a few microseconds a pose.
        indexes = pose_indexes(first_index, n, times)
        self._columns("world/platform", indexes, transform_columns(p_arr, xyzw(R_arr)), n)
        strips = np.stack([np.broadcast_to(design.base_joints, tops.shape), tops], axis=2)
        legs = [f"{label}leg {i + 1}" for i in range(N_LEGS)]
        self._columns("world/legs", indexes, leg_columns(strips, LEG_COLORS, legs), n)
        if measured_p is not None and measured_R is not None:
            m_p = np.asarray(measured_p, dtype=float)
            m_quats = xyzw(np.asarray(measured_R, dtype=float))
            self._columns(measured_entity, indexes, reading_columns(m_p, m_quats), n)

    def log_iterations(self, residual_rms: ArrayLike, step_norm: ArrayLike) -> None:
        """Per identification iteration 1..k: residual RMS and step norm (k,) [m], in um."""
        rms = np.asarray(residual_rms, dtype=float) * 1e6
        step = np.asarray(step_norm, dtype=float) * 1e6
        self._trace = (rms, step)
        it = np.arange(1, rms.size + 1)
        for entity, values in (
            ("identify/residual_rms_um", rms),
            ("identify/step_norm_um", step),
        ):
            self._columns(
                entity,
                [rr.TimeColumn(ITERATION_TIMELINE, sequence=it)],
                rr.Scalars.columns(scalars=values),
                values.size,
            )

    def log_parameter_errors(self, before: ArrayLike, after: ArrayLike, iterations: int) -> None:
        """Parameter errors vs the truth (model,) [m]: bar charts and max/RMS series in um.

        The series hold the nominal at iteration 0 and the identified at `iterations`.
        """
        b = np.asarray(before, dtype=float) * 1e6
        a = np.asarray(after, dtype=float) * 1e6
        self._log("parameters/error_before_um", rr.BarChart(b, color=(215, 40, 40)), static=True)
        self._log("parameters/error_after_um", rr.BarChart(a, color=(30, 100, 220)), static=True)
        self.layout.bars = True
        it = np.array([0, iterations])
        stats = {
            "max": [float(np.max(np.abs(e))) for e in (b, a)],
            "rms": [float(np.sqrt(np.mean(e**2))) for e in (b, a)],
        }
        self._parameter_rms = (stats["rms"][0], stats["rms"][1], iterations)
        for name, values in stats.items():
            self._columns(
                f"identify/parameter_error_{name}_um",
                [rr.TimeColumn(ITERATION_TIMELINE, sequence=it)],
                rr.Scalars.columns(scalars=np.array(values)),
                2,
            )

    def log_residuals(self, first_index: int, residuals: ArrayLike, points: bool = False) -> None:
        """Final residuals in um on the pose timeline: inverse-kinematic (n, 6) [m] per
        leg (per chain on PUS and RSS: layout.residual_part) under /residuals/legs_um, or
        with `points` a point tracker's (n, 3m) [m] per target coordinate under
        /residuals/points_um."""
        r = np.asarray(residuals, dtype=float) * 1e6
        idx = first_index + np.arange(r.shape[0])
        if not points:
            part = self.layout.residual_part
            entity, names = "residuals/legs_um", [f"{part} {i + 1}" for i in range(N_LEGS)]
            colors = list(LEG_COLORS)
        else:
            entity = "residuals/points_um"
            names = [f"target {k // 3 + 1} {'xyz'[k % 3]}" for k in range(r.shape[1])]
            colors = [LEG_COLORS[(k // 3) % len(LEG_COLORS)] for k in range(r.shape[1])]
        self._log(entity, rr.SeriesLines(names=names, colors=colors), static=True)
        self._columns(
            entity,
            [rr.TimeColumn(POSE_TIMELINE, sequence=idx)],
            rr.Scalars.columns(scalars=r),
            r.shape[0],
        )
        self.layout.residuals = entity
        if not points:
            self._leg_residuals = (first_index, np.asarray(residuals, dtype=float))

    def log_validation(
        self,
        name: str,
        first_index: int,
        targets_p: ArrayLike,
        before: ArrayLike,
        after: ArrayLike,
    ) -> tuple[float, float]:
        """Pose errors (n, 6) [m, rad] before/after at the targets (n, 3) [m].

        Series in mm and rad under /validation/<name>/{before,after}/{position_mm,
        rotation_rad}; position error arrows under /world/validation_<name>/..., each
        magnified by its own factor, stated in its label. Returns (before, after) factors.
        """
        t = np.asarray(targets_p, dtype=float)
        e_before = np.asarray(before, dtype=float)
        e_after = np.asarray(after, dtype=float)
        idx = first_index + np.arange(t.shape[0])
        self._validation_errors[name] = (e_before, e_after)
        factors = []
        for when, errors, color in (
            ("before", e_before, (230, 30, 30)),
            ("after", e_after, (30, 200, 230)),
        ):
            for part, values, names in (
                ("position_mm", errors[:, :3] * 1e3, ["X", "Y", "Z"]),
                ("rotation_rad", errors[:, 3:], ["about X", "about Y", "about Z"]),
            ):
                entity = f"validation/{name}/{when}/{part}"
                self._log(
                    entity,
                    rr.SeriesLines(names=[f"{a} {when}" for a in names], colors=_XYZ_COLORS),
                    static=True,
                )
                self._columns(
                    entity,
                    [rr.TimeColumn(POSE_TIMELINE, sequence=idx)],
                    rr.Scalars.columns(scalars=values),
                    values.shape[0],
                )
            factor = magnification(errors[:, :3])
            factors.append(factor)
            self._log(
                f"world/validation_{name}/{when}",
                rr.Arrows3D(
                    origins=t,
                    vectors=factor * errors[:, :3],
                    colors=[color],
                    labels=[f"{name} {when} x{factor:g}"] + [""] * (t.shape[0] - 1),
                    show_labels=False,  # the factor is in the 3D view's title
                ),
                static=True,
            )
        self.layout.validations[name] = (factors[0], factors[1])
        return factors[0], factors[1]
