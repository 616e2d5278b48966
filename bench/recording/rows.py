"""The per-pose logging loop, kept as the reference of the column logging.

Before the Recorder sent its per-pose content as columns (bench.recording.columns), it
logged pose by pose with `rr.log`, about a millisecond per pose. These functions do
exactly that, into a Recorder: the recording tests check that the columns hold the same
rows (values and timelines), and benchmarks/bench_logging.py times them as the baseline.
Not used by the bench itself.
"""

from __future__ import annotations

import numpy as np
import rerun as rr
from numpy.typing import ArrayLike, NDArray

from bench.recording.columns import (
    LEG_RADIUS,
    POINT_RADIUS,
    READING_AXIS_LENGTH,
    READING_COLOR,
    READING_RADIUS,
    platform_tops,
)
from bench.recording.common import LEG_COLORS, xyzw
from bench.recording.recorder import Recorder
from bench.recording.tracker import target_colors
from calib.mechanism.design import N_LEGS, Design

Array = NDArray[np.float64]


def log_poses_by_row(
    rec: Recorder,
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
    """What Recorder.log_poses logs (same arguments), one `rr.log` per pose and entity."""
    p_arr = np.asarray(p, dtype=float)
    R_arr = np.asarray(R, dtype=float)
    times = None if sim_times is None else np.asarray(sim_times, dtype=float)
    quats = xyzw(R_arr)
    tops = platform_tops(p_arr, R_arr, design.platform_joints)
    m_quats = None if measured_R is None else xyzw(np.asarray(measured_R, dtype=float))
    m_p = None if measured_p is None else np.asarray(measured_p, dtype=float)
    for k in range(p_arr.shape[0]):
        rec._at_pose(first_index + k, None if times is None else float(times[k]))
        rec._log(
            "world/platform",
            rr.Transform3D(translation=p_arr[k], quaternion=rr.Quaternion(xyzw=quats[k])),
        )
        rec._log(
            "world/legs",
            rr.LineStrips3D(
                np.stack([design.base_joints, tops[k]], axis=1),
                colors=LEG_COLORS,
                radii=LEG_RADIUS,
                labels=[f"{label}leg {i + 1}" for i in range(N_LEGS)],
                show_labels=False,
            ),
        )
        if m_p is not None and m_quats is not None:
            rec._log(
                measured_entity,
                rr.Points3D([[0.0, 0.0, 0.0]], colors=[READING_COLOR], radii=READING_RADIUS),
                rr.Transform3D(translation=m_p[k], quaternion=rr.Quaternion(xyzw=m_quats[k])),
                rr.TransformAxes3D(axis_length=READING_AXIS_LENGTH),
            )
    rec._rec.reset_time()


def log_point_readings_by_row(
    rec: Recorder, first_index: int, points: ArrayLike, sim_times: ArrayLike | None, entity: str
) -> None:
    """The per-pose part of Recorder.log_point_readings (the points of each pose), one
    `rr.log` per pose; the static cloud is not repeated here."""
    y = np.asarray(points, dtype=float)
    m = y.shape[1]
    colors = target_colors(m)
    labels = [f"target {k + 1}" for k in range(m)]
    times = None if sim_times is None else np.asarray(sim_times, dtype=float)
    for k in range(y.shape[0]):
        rec._at_pose(first_index + k, None if times is None else float(times[k]))
        rec._log(
            entity,
            rr.Points3D(y[k], colors=colors, radii=POINT_RADIUS, labels=labels, show_labels=False),
        )
    rec._rec.reset_time()
