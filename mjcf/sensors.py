"""The bench model's sensors (mjcf.builder and mjcf.chain_builder alike): encoders,
tracker pose, loop gaps, true platform pose and reflector points, in the order of the
sensordata slices (mjcf.names)."""

from __future__ import annotations

import mujoco

from calib.mechanism.design import N_LEGS
from mjcf.names import (
    PLATFORM_POS,
    PLATFORM_QUAT,
    PLATFORM_SITE,
    POINT_SENSOR,
    POINT_TARGET_SITE,
    TRACKER_FRAME_SITE,
    TRACKER_POS,
    TRACKER_QUAT,
    TRACKER_SITE,
    encoder_name,
    gap_sensor_name,
    leg_name,
)


def add_sensors(spec: mujoco.MjSpec, tracker_frame: bool, n_points: int) -> None:
    """Encoders, tracker, loop gaps, platform pose and points, in the order of the slices.

    tracker_frame: the tracker sensors measure in the frame of the TRACKER_FRAME_SITE
    (else in the world, i.e. base, frame). n_points: reflector sites on the platform.
    """
    site, actuator = mujoco.mjtObj.mjOBJ_SITE, mujoco.mjtObj.mjOBJ_ACTUATOR
    kind = mujoco.mjtSensor
    tracker_ref = TRACKER_FRAME_SITE if tracker_frame else ""
    rows: list[tuple[str, mujoco.mjtSensor, mujoco.mjtObj, str, str]] = [
        (encoder_name(i), kind.mjSENS_ACTUATORPOS, actuator, leg_name(i, "drive"), "")
        for i in range(N_LEGS)
    ]
    rows += [
        (TRACKER_POS, kind.mjSENS_FRAMEPOS, site, TRACKER_SITE, tracker_ref),
        (TRACKER_QUAT, kind.mjSENS_FRAMEQUAT, site, TRACKER_SITE, tracker_ref),
    ]
    rows += [
        (
            gap_sensor_name(i),
            kind.mjSENS_FRAMEPOS,
            site,
            leg_name(i, "top"),
            leg_name(i, "platform_joint"),
        )
        for i in range(N_LEGS)
    ]
    rows += [
        (PLATFORM_POS, kind.mjSENS_FRAMEPOS, site, PLATFORM_SITE, ""),
        (PLATFORM_QUAT, kind.mjSENS_FRAMEQUAT, site, PLATFORM_SITE, ""),
    ]
    rows += [
        (POINT_SENSOR.format(k=k), kind.mjSENS_FRAMEPOS, site, POINT_TARGET_SITE.format(k=k),
         tracker_ref)
        for k in range(1, n_points + 1)
    ]  # fmt: skip
    for name, sensor_type, objtype, objname, refname in rows:
        sensor = spec.add_sensor(name=name, type=sensor_type, objtype=objtype, objname=objname)
        if refname:
            sensor.reftype = site
            sensor.refname = refname
