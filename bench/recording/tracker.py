"""What the tracker sees, in the run's 3D scene: `TrackerContent`, a part of the Recorder.

Labels that would pile up over the platform (the target triads, the reflectors, each
pose's points) are kept for hovering but not drawn.

The tracker's frame and its target frame (true and identified triads), the registration
errors, and a point tracker's readings and reflectors: each pose's measured points and
the cloud of all of them, children of the entity of the frame they were measured in (the
true tracker frame, so they are drawn where they were taken, or the world), and the
reflectors nominal / true / identified on the platform, which carries them from pose to
pose.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import rerun as rr
from numpy.typing import ArrayLike, NDArray

from bench.recording.analysis import AnalysisContent
from bench.recording.columns import point_columns, pose_indexes
from bench.recording.common import (
    DESIGN_COLORS,
    ITERATION_TIMELINE,
    LEG_COLORS,
    magnification,
    xyzw,
)

Array = NDArray[np.float64]
# The tracker's frame in the 3D scene (its readings are children of TRACKER_FRAME/true).
TRACKER_FRAME = "world/tracker_frame"
TARGETS = "world/platform/targets"


def target_colors(m: int) -> list[tuple[int, int, int]]:
    return [LEG_COLORS[k % len(LEG_COLORS)] for k in range(m)]


class TrackerContent(AnalysisContent):
    """Tracker frames, registration, point readings and reflectors (module docstring)."""

    def log_measured_cloud(self, measured_p: ArrayLike, entity: str = "world/tracker_all") -> None:
        """All tracker positions (n, 3) [m] at once, static, for the workspace overview;
        in a tracker's own frame also its line of sight (`_line_of_sight`)."""
        cloud = np.asarray(measured_p, dtype=float)
        self._log(entity, rr.Points3D(cloud, colors=[(250, 250, 0)], radii=0.003), static=True)
        self._line_of_sight(entity, cloud)

    def _line_of_sight(self, cloud_entity: str, cloud: Array) -> None:
        """A thin static line from the tracker to the middle of what it measured, under
        <parent>/line_of_sight, when the cloud was measured in the tracker's own frame:
        it says at first sight that the instrument in the corner measures the platform.
        Static, not per pose: validation poses have no reading, so a per-pose line would
        point away from the platform at the default cursor."""
        parent = cloud_entity.rsplit("/", 1)[0]
        if not parent.startswith(TRACKER_FRAME) or cloud.size == 0:
            return
        middle = cloud.reshape(-1, 3).mean(axis=0)
        self._log(
            f"{parent}/line_of_sight",
            rr.LineStrips3D(
                [[[0.0, 0.0, 0.0], middle]],
                colors=[(200, 170, 0)],
                radii=rr.Radius.ui_points(1.0),
                labels=["line of sight"],
                show_labels=False,
            ),
            static=True,
        )

    def log_tracker_frames(
        self,
        stands: Mapping[str, tuple[ArrayLike, ArrayLike]],
        markers: Mapping[str, tuple[ArrayLike, ArrayLike]],
    ) -> None:
        """Static axes triads of the tracker in the room and of its target on the platform.

        stands: name ("true", "identified") -> the tracker's pose in the base frame
        (position (3,) [m], rotation (3, 3)), under TRACKER_FRAME/<name>; its readings are
        logged under TRACKER_FRAME/true. markers: name -> the target's pose in the
        platform frame, under /world/platform/marker/<name> (it rides on the platform).
        """
        for root, what, poses, length in (
            (TRACKER_FRAME, "tracker", stands, 0.3),
            ("world/platform/marker", "target", markers, 0.08),
        ):
            for k, (name, (position, rotation)) in enumerate(poses.items()):
                color = DESIGN_COLORS.get(name, (255, 255, 255))
                self.layout.tracker_frame = True
                self._log(
                    f"{root}/{name}",
                    rr.Transform3D(
                        translation=np.asarray(position, dtype=float),
                        quaternion=rr.Quaternion(xyzw=xyzw(rotation)),
                    ),
                    rr.TransformAxes3D(axis_length=length),
                    rr.Points3D(
                        [[0.0, 0.0, 0.0]],
                        colors=[color],
                        radii=0.012,
                        labels=[f"{what} ({name})"],
                        # The tracker's label says where it stands in the room, once (the
                        # first triad's): the identified triad sits on the true one (the
                        # labels would overlap) and the target's would cover the platform.
                        show_labels=root == TRACKER_FRAME and k == 0,
                    ),
                    static=True,
                )

    def log_registration(self, rows: list[tuple[str, float, float]], iteration: int) -> None:
        """Registration errors (frame name, position [m], rotation [rad]) at the final
        iteration, as Scalars in um and urad under /identify/registration."""
        self._rec.reset_time()
        self._rec.set_time(ITERATION_TIMELINE, sequence=iteration)
        for name, dp, angle in rows:
            self._log(f"identify/registration/{name}_position_um", rr.Scalars(dp * 1e6))
            self._log(f"identify/registration/{name}_rotation_urad", rr.Scalars(angle * 1e6))
        self._rec.reset_time()

    def log_point_readings(
        self, first_index: int, points: ArrayLike, sim_times: ArrayLike | None, entity: str
    ) -> None:
        """Per pose the m measured points (n, m, 3) [m] at `entity` (pose first_index + k),
        in the frame of its parent, coloured by reflector; and the static cloud of all
        of them at `<entity>_all`. sim_times (n,) [s]."""
        y = np.asarray(points, dtype=float)
        n, m = y.shape[0], y.shape[1]
        colors = target_colors(m)
        labels = [f"target {k + 1}" for k in range(m)]
        times = None if sim_times is None else np.asarray(sim_times, dtype=float)
        if n:
            # One call for all poses (bench.recording.columns), not one `rr.log` per pose.
            indexes = pose_indexes(first_index, n, times)
            self._columns(entity, indexes, point_columns(y, colors, labels), n)
        self._log(
            f"{entity}_all",
            rr.Points3D(
                y.reshape(-1, 3), colors=np.tile(np.asarray(colors, np.uint8), (n, 1)), radii=0.003
            ),
            static=True,
        )
        self._line_of_sight(f"{entity}_all", y)

    def log_targets(self, targets: Mapping[str, ArrayLike]) -> float:
        """Static reflectors (m, 3) [m] of the platform frame per name ("nominal", "true",
        "identified") under TARGETS/<name>, and arrows true -> identified magnified (the
        factor in the label) under TARGETS/errors; returns the factor (1 without both)."""
        for name, c in targets.items():
            points = np.asarray(c, dtype=float)
            self._log(
                f"{TARGETS}/{name}",
                rr.Points3D(
                    points,
                    colors=[DESIGN_COLORS.get(name, (255, 255, 255))],
                    radii=0.008,
                    labels=[f"target {k + 1} ({name})" for k in range(points.shape[0])],
                    show_labels=False,
                ),
                static=True,
            )
        if "true" not in targets or "identified" not in targets:
            return 1.0
        true = np.asarray(targets["true"], dtype=float)
        delta = np.asarray(targets["identified"], dtype=float) - true
        factor = magnification(delta)
        self._log(
            f"{TARGETS}/errors",
            rr.Arrows3D(
                origins=true,
                vectors=factor * delta,
                colors=[(220, 30, 30)],
                labels=[f"target error true->identified x{factor:g}"] + [""] * (true.shape[0] - 1),
                show_labels=False,  # the factor is in the 3D view's title
            ),
            static=True,
        )
        self.layout.target_factor = factor
        return factor

    def log_target_errors(
        self, rows: list[tuple[str, float, float, float]], iteration: int
    ) -> None:
        """Target errors (name, |before|, |after|, predicted |after|) [m] as Scalars in um
        under /identify/targets: before at iteration 0, after and predicted at `iteration`."""
        for name, before, after, predicted in rows:
            key = name.replace(" ", "_")
            for it, part, value in ((0, "error", before), (iteration, "error", after),
                                    (iteration, "predicted", predicted)):  # fmt: skip
                self._rec.reset_time()
                self._rec.set_time(ITERATION_TIMELINE, sequence=it)
                self._log(f"identify/targets/{key}_{part}_um", rr.Scalars(value * 1e6))
        self._rec.reset_time()
