"""Names of the model's elements and the layout of its sensordata.

One scheme: `<owner>_<part>`, the owner being `leg1`..`leg6`, `platform`, `tracker`,
`base` or `point1`..`pointm` (a reflector of the point tracker): `leg1_slide`,
`leg1_drive`, `leg1_encoder`, `leg1_gap`, `platform_pos`, `point2_target`, ...
Legs and points are numbered from 1 in names, as in the design files and the tables.
"""

from __future__ import annotations

from calib.mechanism.design import N_LEGS

BASE_CLASS = "base"
LEG_CLASS = "leg"
PLATFORM_CLASS = "platform"
# Slide joints and their position servos: armature, gains and ctrlrange live in this class.
DRIVE_CLASS = "leg_drive"
HOME_KEY = "home"


def leg_name(i: int, role: str) -> str:
    """Element name of leg i (0-based) for a role: 'cylinder', 'u1', 'slide', 'top', ..."""
    return f"leg{i + 1}_{role}"


def encoder_name(i: int) -> str:
    """Sensor name of leg i's encoder (0-based leg)."""
    return leg_name(i, "encoder")


def gap_sensor_name(i: int) -> str:
    """Sensor name of leg i's loop-closure gap: rod top in the frame of platform a_i."""
    return leg_name(i, "gap")


TRACKER_SITE = "tracker_target"
# Where the tracker stands (world site), present when the model is built with frames.
TRACKER_FRAME_SITE = "tracker"
TRACKER_POS = "tracker_pos"
TRACKER_QUAT = "tracker_quat"
# The platform frame itself (true pose in the base frame), whatever the tracker sees.
PLATFORM_SITE = "platform_origin"
PLATFORM_POS = "platform_pos"
PLATFORM_QUAT = "platform_quat"
PLATFORM_BODY = "platform"
POINT_TARGET_SITE = "point{k}_target"  # k = 1..m, a reflector of the point tracker
POINT_SENSOR = "point{k}_pos"
PLATFORM_JOINT = "platform_free"

# Layout of mjData.sensordata written by mjcf.builder (the session reads it by these).
ENCODER_SLICE = slice(0, N_LEGS)  # (6,) drive displacements q_i [m] (actuator lengths)
TRACKER_POS_SLICE = slice(N_LEGS, N_LEGS + 3)  # (3,) target position, tracker frame [m]
TRACKER_QUAT_SLICE = slice(N_LEGS + 3, N_LEGS + 7)  # (4,) target quaternion wxyz, tracker frame
GAP_SLICE = slice(N_LEGS + 7, 4 * N_LEGS + 7)  # (6 * 3,) rod top in a_i's frame [m]
PLATFORM_POS_SLICE = slice(4 * N_LEGS + 7, 4 * N_LEGS + 10)  # (3,) platform origin, base [m]
PLATFORM_QUAT_SLICE = slice(4 * N_LEGS + 10, 4 * N_LEGS + 14)  # (4,) platform wxyz, base
_POINTS_AT = 4 * N_LEGS + 14


def points_slice(m: int) -> slice:
    """(3 m,) reflector positions [m], target k at 3 (k - 1): tracker frame, else base."""
    return slice(_POINTS_AT, _POINTS_AT + 3 * m)
