"""Per-pose content as columns: one `send_columns` call per entity for a whole batch of poses.

Logging pose by pose (`rr.log` in a loop) costs about a millisecond per pose in Python;
the same rows sent as columns cost microseconds. Each function here returns, for n poses,
the component columns of exactly the rows the per-pose loop would log (the same
components, the same number of instances per row, the same values), partitioned into one
row per pose; `pose_indexes` gives the matching time columns. bench.recording.rows keeps
the per-pose loop as the reference they are tested and benchmarked against.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pyarrow as pa  # type: ignore[import-untyped]  # (no stubs; rerun uses it)
import rerun as rr
from numpy.typing import NDArray
from rerun.components import LineStrip3DBatch
from rerun.encodings import Vec3DBatch

from bench.recording.common import POSE_TIMELINE, SIM_TIMELINE

Array = NDArray[np.float64]
Color = tuple[int, int, int]
# What the per-pose readings are drawn with (bench.recording.recorder, .tracker).
LEG_RADIUS = 0.004  # [m]
READING_COLOR: Color = (250, 250, 0)
READING_RADIUS = 0.008  # [m]
READING_AXIS_LENGTH = 0.08  # [m]
POINT_RADIUS = 0.008  # [m]


def duration_ns(seconds: Array) -> NDArray[Any]:
    """Seconds (n,) as timedelta64[ns], rounded as `set_time(duration=...)` rounds one value
    (TimeColumn would truncate a float array, and the rows would differ by a nanosecond)."""
    out: NDArray[Any] = np.round(1e9 * np.asarray(seconds, dtype=float)).astype(np.int64)
    return out.astype("m8[ns]")


def platform_tops(p: Array, R: Array, platform_joints: Array) -> Array:
    """The legs' top ends p + R a_i (n, 6, 3) [m] of poses p (n, 3), R (n, 3, 3) and the
    platform joints a_i (6, 3): a matrix product (einsum took 2 us a pose)."""
    out: Array = p[:, None, :] + np.matmul(R, platform_joints.T).transpose(0, 2, 1)
    return out


def pose_indexes(first_index: int, n: int, sim_times: Array | None) -> list[rr.TimeColumn]:
    """The time columns of poses first_index .. first_index + n - 1: the pose number and,
    if given, the simulated time (n,) [s] at which each settled."""
    indexes = [rr.TimeColumn(POSE_TIMELINE, sequence=np.arange(first_index, first_index + n))]
    if sim_times is not None:
        indexes.append(rr.TimeColumn(SIM_TIMELINE, duration=duration_ns(sim_times)))
    return indexes


def strip_array(strips: Array) -> Any:
    """Line strips (N, k, 3) [m] as the Arrow array of LineStrip3D components, built from
    the flat points and offsets: rerun's own conversion loops over the strips in Python
    (about 6 us a strip, 36 us a pose for the legs)."""
    count, k = strips.shape[0], strips.shape[1]
    offsets = pa.array(np.arange(0, k * count + 1, k, dtype=np.int32))
    inner = Vec3DBatch(strips.reshape(count * k, 3)).as_arrow_array()
    return pa.ListArray.from_arrays(offsets, inner, type=LineStrip3DBatch._ARROW_DATATYPE)


def repeated_labels(labels: Sequence[str], n: int) -> Any:
    """`labels` n times over as an Arrow string array, from its buffers: rerun, or
    pyarrow from a numpy array, converts the strings one by one (0.4 us each)."""
    encoded = [label.encode() for label in labels]
    lengths = np.tile([len(e) for e in encoded], n)
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32)
    data = b"".join(encoded) * n
    return pa.StringArray.from_buffers(len(encoded) * n, pa.py_buffer(offsets), pa.py_buffer(data))


def _per_row(k: int, n: int, columns: Any) -> list[Any]:
    """Columns of k instances per row for n rows."""
    return list(columns.partition(np.full(n, k)))


def transform_columns(p: Array, quats_xyzw: Array) -> list[Any]:
    """One Transform3D per pose: translation p (n, 3) [m], quaternion (n, 4) xyzw."""
    return list(rr.Transform3D.columns(translation=p, quaternion=quats_xyzw))


def leg_columns(strips: Array, colors: Sequence[Color], labels: Sequence[str]) -> list[Any]:
    """One LineStrips3D of the six legs per pose: strips (n, 6, 2, 3) [m] (b_i -> top),
    a colour and a label per leg (6,), a radius and show_labels=False per pose."""
    n, k = strips.shape[0], strips.shape[1]
    per_leg = rr.LineStrips3D.columns(
        strips=strip_array(strips.reshape(n * k, 2, 3)),
        colors=np.tile(np.asarray(colors, dtype=np.uint8), (n, 1)),
        labels=repeated_labels(labels, n),
    )
    per_pose = rr.LineStrips3D.columns(radii=np.full(n, LEG_RADIUS), show_labels=[False] * n)
    return [*_per_row(k, n, per_leg), *per_pose]


def reading_columns(p: Array, quats_xyzw: Array) -> list[Any]:
    """One tracker reading per pose: a point at the origin of its frame, the frame's
    transform (p (n, 3) [m], quaternion (n, 4) xyzw) and its axes."""
    n = p.shape[0]
    return [
        *rr.Points3D.columns(
            positions=np.zeros((n, 3)),
            colors=np.tile(np.asarray(READING_COLOR, dtype=np.uint8), (n, 1)),
            radii=np.full(n, READING_RADIUS),
        ),
        *transform_columns(p, quats_xyzw),
        *rr.TransformAxes3D.columns(axis_length=np.full(n, READING_AXIS_LENGTH)),
    ]


def point_columns(points: Array, colors: Sequence[Color], labels: Sequence[str]) -> list[Any]:
    """One Points3D of the m measured points per pose: points (n, m, 3) [m], a colour and
    a label per point (m,), a radius and show_labels=False per pose."""
    n, m = points.shape[0], points.shape[1]
    per_point = rr.Points3D.columns(
        positions=points.reshape(n * m, 3),
        colors=np.tile(np.asarray(colors, dtype=np.uint8), (n, 1)),
        labels=repeated_labels(labels, n),
    )
    per_pose = rr.Points3D.columns(radii=np.full(n, POINT_RADIUS), show_labels=[False] * n)
    return [*_per_row(m, n, per_point), *per_pose]
