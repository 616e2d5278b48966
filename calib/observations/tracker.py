"""The tracker kinds, defined once: what a measurement is (a full pose, or reflector points).

The configurations of bench run, bench sweep and the planner, and calib's API, all check a
tracker kind here; the command lines offer `TRACKER_KINDS` as their choices.
"""

from __future__ import annotations

from enum import StrEnum

from calib.errors import InputError


class Tracker(StrEnum):
    """What a measurement is: a full pose (6-DOF tracker) or reflector points."""

    POSE = "pose"
    POINTS = "points"


# The kinds as the command lines spell them, in the enum's order.
TRACKER_KINDS: tuple[str, ...] = tuple(kind.value for kind in Tracker)


def check_tracker(tracker: object, name: str = "tracker") -> None:
    """InputError naming `name` (the field or option) unless `tracker` is a tracker kind."""
    if not isinstance(tracker, str) or tracker not in TRACKER_KINDS:
        raise InputError(f"{name}: expected 'pose' or 'points', got {tracker!r}")
