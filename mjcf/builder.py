"""A hexapod design becomes an MJCF model (mujoco.MjSpec).

Tree: world-fixed base; per leg a cylinder body at b_i carrying the U joint (two
orthogonal hinges at its origin, its z axis along the leg at home) and a rod body with
the slide; a free-joint platform carrying the S-joint sites a_i and the tracker target.
Each loop is closed by a site-form <connect> equality (rod top to platform a_i).

Leg scales (L_i = L0_i + s_i q_i): the rod-top site sits L0_i along z from b_i, so the
slide qpos is the physical travel x_i = s_i q_i. The drive's position actuator has
gear 1/s_i, so its length (what it servoes and what the encoder, an actuatorpos sensor,
reads) is x_i / s_i = q_i: the controller commands and reads q while the slide moves s q,
which is exactly what a drive pitch or counts-to-metres error does. Its gains are
kp s_i^2 and kv s_i^2, so the force on the slide, gear * kp s^2 (q_c - x / s), is
kp (x_c - x): the servo dynamics on the slide are those of s_i = 1. With all s_i = 1
(the nominal) gear and gains are the class defaults and nothing changes.

Tracker (optional `frames`): a world site where the tracker stands (base_in_tracker
inverted) and the target site on the platform at marker_in_platform; the tracker's
framepos / framequat sensors take the tracker site as reference, so MuJoCo itself
reports T_tm. Without frames the target is the platform frame seen from the base frame.

Point tracker (optional `targets`, (m, 3) in the platform frame): one site per reflector on
the platform and a framepos sensor of each, referred to the tracker site when there are
frames (MuJoCo reports the points in the tracker frame), else to the world (base) frame.

The rest of mjcf, by concept: names and the sensordata layout (mjcf.names), the home pose
(mjcf.home), the servo gains (mjcf.servo), the options (mjcf.options) and the files
(mjcf.export, written as Menagerie writes MJCF by mjcf.style, with mjcf.scene around it).
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import DesignError
from calib.mechanism.design import N_LEGS, Design
from calib.mechanism.frames import Frames
from calib.mechanism.ik import leg_vectors
from calib.mechanism.rotations import matrix_to_quat
from mjcf.compliance import add_payload, add_spring, stiffen_loops, weightless
from mjcf.home import check_design, home_state
from mjcf.names import (
    BASE_CLASS,
    DRIVE_CLASS,
    ENCODER_SLICE,
    GAP_SLICE,
    HOME_KEY,
    LEG_CLASS,
    PLATFORM_BODY,
    PLATFORM_CLASS,
    PLATFORM_JOINT,
    PLATFORM_POS,
    PLATFORM_POS_SLICE,
    PLATFORM_QUAT,
    PLATFORM_QUAT_SLICE,
    PLATFORM_SITE,
    POINT_SENSOR,
    POINT_TARGET_SITE,
    TRACKER_FRAME_SITE,
    TRACKER_POS,
    TRACKER_POS_SLICE,
    TRACKER_QUAT,
    TRACKER_QUAT_SLICE,
    TRACKER_SITE,
    encoder_name,
    gap_sensor_name,
    leg_name,
    points_slice,
)
from mjcf.options import ModelOptions
from mjcf.physical import slide_travel
from mjcf.sensors import add_sensors
from mjcf.servo import reflected_mass, servo_gains
from mjcf.sizes import (
    CYLINDER_RADIUS,
    ROD_RADIUS,
    SITE_SIZE,
    TRACKER_SITE_SIZE,
    base_plate_half,
    base_radius,
    drawing_scale,
    platform_plate_size,
)

Array = NDArray[np.float64]

# Names and the sensordata layout live in mjcf.names, the servo in mjcf.servo; bench and
# tests import them from here too.
__all__ = [
    "BASE_CLASS", "DRIVE_CLASS", "ENCODER_SLICE", "GAP_SLICE", "HOME_KEY", "LEG_CLASS",
    "PLATFORM_BODY", "PLATFORM_CLASS", "PLATFORM_JOINT", "PLATFORM_POS", "PLATFORM_POS_SLICE",
    "PLATFORM_QUAT", "PLATFORM_QUAT_SLICE", "PLATFORM_SITE", "POINT_SENSOR",
    "POINT_TARGET_SITE", "TRACKER_FRAME_SITE", "TRACKER_POS", "TRACKER_POS_SLICE",
    "TRACKER_QUAT", "TRACKER_QUAT_SLICE", "TRACKER_SITE", "build_model", "build_spec",
    "check_design", "encoder_name", "gap_sensor_name", "home_state", "leg_name",
    "platform_plate_size", "points_slice", "reflected_mass", "servo_gains",
]  # fmt: skip


def _frame_with_z(u: Array) -> Array:
    """A rotation (3, 3) whose third column is the unit vector u (3,)."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, u)
    x /= np.linalg.norm(x)
    y = np.cross(u, x)
    return np.stack([x, y, u], axis=1)


def _set_link_inertia(body: mujoco.MjsBody, mass: float, length: float) -> None:
    """A slender rod of `mass` [kg] and `length` [m] along the body's z axis from its origin."""
    body.mass = mass
    body.ipos = [0.0, 0.0, 0.5 * length]
    transverse = mass * length**2 / 12.0
    # [kg m^2] a thin rod spins freely, only positivity matters; at most the transverse
    # inertia, else a short leg (a 50 mm hexapod) breaks MuJoCo's A + B >= C.
    axial = min(mass * 1e-4, transverse)
    body.inertia = [transverse, transverse, axial]
    body.explicitinertial = True


def build_spec(
    design: Design,
    options: ModelOptions | None = None,
    home: tuple[ArrayLike, ArrayLike] | None = None,
    frames: Frames | None = None,
    targets: ArrayLike | None = None,
) -> mujoco.MjSpec:
    """The MjSpec of `design` at its home pose, with the `home` keyframe closing every loop.

    `home` (p (3,) [m], R (3, 3)) overrides the default home, the FK of mid-stroke.
    `frames`: where the tracker stands and where its target sits on the platform; None,
    the tracker reads the platform frame in the base frame. `targets` (m, 3) [m]: the
    point tracker's reflectors in the platform frame (None: no point tracker).
    """
    opts = ModelOptions() if options is None else options
    points = np.zeros((0, 3)) if targets is None else np.asarray(targets, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or not np.all(np.isfinite(points)):
        raise DesignError(f"targets: expected finite (m, 3) positions, got shape {points.shape}")
    check_design(design, home)
    p_home, R_home, q_home = home_state(design, home)
    legs = leg_vectors(design, p_home[None], R_home[None])[0]
    kp, kv = servo_gains(design, opts)
    draw = drawing_scale(design)  # visual sizes only (mjcf.sizes)

    spec = mujoco.MjSpec()
    _set_options(spec, opts)
    # The elements are added in this order: the exported MJCF lists them so.
    drive_class, base_class = _add_defaults(spec, design, opts, kp, kv, draw)
    _add_base_plate(spec, design, base_class)
    _add_legs(spec, design, opts, legs, drive_class, draw)
    _add_platform(spec, design, opts, (p_home, R_home), frames, points, draw)
    _add_loops(spec, opts)
    _add_drives(spec, design, drive_class, kp, kv)
    add_sensors(spec, frames is not None, points.shape[0])
    _add_home_key(spec, design, p_home, R_home, q_home, opts.leg_stiffness is not None)
    return spec


def _set_options(spec: mujoco.MjSpec, opts: ModelOptions) -> None:
    """The model's name and physics options (implicit-fast Newton, no contacts)."""
    dt = opts.timestep
    spec.modelname = "hexapod"
    spec.compiler.degree = False
    spec.option.timestep = dt
    spec.option.gravity = opts.gravity_vector
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.solver = mujoco.mjtSolver.mjSOL_NEWTON
    spec.option.tolerance = opts.tolerance
    spec.option.iterations = opts.iterations
    spec.option.ls_tolerance = 1e-6
    # Links never touch in a calibration bench; collisions would only cost time.
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT


def _add_defaults(
    spec: mujoco.MjSpec, design: Design, opts: ModelOptions, kp: float, kv: float, draw: float
) -> tuple[mujoco.MjsDefault, mujoco.MjsDefault]:
    """The default classes (main, legs, drives, platform, base); the drive's and the base's."""
    main = spec.default
    main.geom.contype = 0
    main.geom.conaffinity = 0
    main.geom.group = 1
    main.geom.mass = 0.0
    main.site.group = 4
    main.site.size = [SITE_SIZE * draw] * 3
    leg_class = spec.add_default(LEG_CLASS, main)
    leg_class.geom.rgba = [0.6, 0.6, 0.65, 1.0]
    drive_class = spec.add_default(DRIVE_CLASS, leg_class)
    drive_class.joint.type = mujoco.mjtJoint.mjJNT_SLIDE
    drive_class.joint.armature = opts.drive_armature
    drive_class.actuator.set_to_position(kp=kp, kv=kv)
    if design.stroke is not None:
        drive_class.actuator.ctrllimited = True
        drive_class.actuator.ctrlrange = list(design.stroke)
    platform_class = spec.add_default(PLATFORM_CLASS, main)
    platform_class.geom.rgba = [0.2, 0.4, 0.8, 1.0]
    base_class = spec.add_default(BASE_CLASS, main)
    base_class.geom.rgba = [0.3, 0.3, 0.3, 1.0]
    return drive_class, base_class


def _add_base_plate(spec: mujoco.MjSpec, design: Design, base_class: mujoco.MjsDefault) -> None:
    """The base plate under the lowest base joint."""
    plate_half = base_plate_half(design)
    spec.worldbody.add_geom(
        base_class,
        name="base_plate",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[base_radius(design) * 1.1, plate_half, 0.0],
        pos=[0.0, 0.0, float(design.base_joints[:, 2].min()) - plate_half],
    )


def _add_legs(
    spec: mujoco.MjSpec,
    design: Design,
    opts: ModelOptions,
    legs: NDArray[np.float64],
    drive_class: mujoco.MjsDefault,
    draw: float,
) -> None:
    """Each leg at home (`legs` (6, 3) [m], base to platform joint): cylinder on two hinges
    at the base joint, rod on the slide, the site its loop closes at."""
    for i in range(N_LEGS):
        length = float(np.linalg.norm(legs[i]))
        frame = _frame_with_z(legs[i] / length)
        L0 = float(design.leg_offsets[i])
        cyl = spec.worldbody.add_body(
            name=leg_name(i, "cylinder"),
            pos=design.base_joints[i],
            quat=matrix_to_quat(frame),
            childclass=LEG_CLASS,
        )
        cyl.add_joint(name=leg_name(i, "u1"), type=mujoco.mjtJoint.mjJNT_HINGE, axis=[1, 0, 0])
        cyl.add_joint(name=leg_name(i, "u2"), type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0])
        _set_link_inertia(cyl, opts.link_mass, 0.5 * L0)
        weightless(cyl, opts)
        cyl.add_geom(
            name=leg_name(i, "cylinder_geom"),
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[0, 0, 0, 0, 0, 0.5 * L0],
            size=[CYLINDER_RADIUS * draw, 0, 0],
        )
        rod = cyl.add_body(name=leg_name(i, "rod"))
        rod.add_joint(drive_class, name=leg_name(i, "slide"), axis=[0, 0, 1])
        _set_link_inertia(rod, opts.link_mass, L0)
        weightless(rod, opts)
        rod.add_geom(
            name=leg_name(i, "rod_geom"),
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[0, 0, 0.25 * L0, 0, 0, L0],
            size=[ROD_RADIUS * draw, 0, 0],
        )
        add_spring(design, opts, rod, i).add_site(name=leg_name(i, "top"), pos=[0, 0, L0])


def _add_platform(
    spec: mujoco.MjSpec,
    design: Design,
    opts: ModelOptions,
    home: tuple[NDArray[np.float64], NDArray[np.float64]],
    frames: Frames | None,
    points: NDArray[np.float64],
    draw: float,
) -> None:
    """The free platform at `home` (p (3,) [m], R (3, 3)): plate, joint sites, the tracker's
    target (and the tracker's stand with `frames`), the reflectors `points` (m, 3) [m]."""
    p_home, R_home = home
    plat = spec.worldbody.add_body(
        name=PLATFORM_BODY, pos=p_home, quat=matrix_to_quat(R_home), childclass=PLATFORM_CLASS
    )
    plat.add_freejoint(name=PLATFORM_JOINT)
    weightless(plat, opts)
    add_payload(opts, plat)
    radius, half_height = platform_plate_size(design)
    # The plate carries the platform mass, so its inertia is the solid cylinder's.
    plat.add_geom(
        name="platform_plate",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[radius, half_height, 0.0],
        mass=opts.platform_mass,
    )
    for i in range(N_LEGS):
        plat.add_site(name=leg_name(i, "platform_joint"), pos=design.platform_joints[i])
    plat.add_site(name=PLATFORM_SITE, pos=[0, 0, 0], quat=[1, 0, 0, 0])
    if frames is None:
        plat.add_site(name=TRACKER_SITE, pos=[0, 0, 0], quat=[1, 0, 0, 0])
    else:
        marker = frames.marker_in_platform
        plat.add_site(name=TRACKER_SITE, pos=marker.position, quat=marker.quaternion)
        stand = frames.base_in_tracker.inverse()  # the tracker's pose in the base frame
        spec.worldbody.add_site(
            name=TRACKER_FRAME_SITE,
            pos=stand.position,
            quat=stand.quaternion,
            size=[TRACKER_SITE_SIZE * draw] * 3,
        )
    for k, c in enumerate(points, start=1):
        plat.add_site(name=POINT_TARGET_SITE.format(k=k), pos=c)


def _add_loops(spec: mujoco.MjSpec, opts: ModelOptions) -> None:
    """The connect equality closing each leg's loop at its platform joint."""
    dt = opts.timestep
    for i in range(N_LEGS):
        spec.add_equality(
            name=leg_name(i, "loop"),
            type=mujoco.mjtEq.mjEQ_CONNECT,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            name1=leg_name(i, "top"),
            name2=leg_name(i, "platform_joint"),
            solref=[opts.solref_timeconst * dt, opts.solref_dampratio],
            solimp=[opts.impedance, opts.impedance, 0.001, 0.5, 2.0],
        )


def _add_drives(
    spec: mujoco.MjSpec, design: Design, drive_class: mujoco.MjsDefault, kp: float, kv: float
) -> None:
    """The position servo on each slide, geared by the leg scale."""
    for i in range(N_LEGS):
        drive = spec.add_actuator(
            drive_class,
            name=leg_name(i, "drive"),
            target=leg_name(i, "slide"),
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
        )
        s_i = float(design.leg_scales[i])
        if s_i != 1.0:
            # Actuator length q = x / s; gains s^2 keep kp, kv on the slide (module doc).
            drive.gear = [1.0 / s_i, 0, 0, 0, 0, 0]
            drive.set_to_position(kp=kp * s_i**2, kv=kv * s_i**2)


def _add_home_key(
    spec: mujoco.MjSpec, design: Design, p_home: Array, R_home: Array, q_home: Array, springs: bool
) -> None:
    """The `home` keyframe: slides at the home commands (springs relaxed), the platform at
    the home pose."""
    per_leg = 4 if springs else 3  # two hinges, the drive's slide (and the spring's)
    qpos = np.zeros(7 + (legs := per_leg * N_LEGS))
    qpos[2:legs:per_leg] = slide_travel(design, q_home)
    qpos[legs : legs + 3] = p_home
    qpos[legs + 3 :] = matrix_to_quat(R_home)
    spec.add_key(name=HOME_KEY, qpos=qpos, ctrl=q_home)


def build_model(
    design: Design,
    options: ModelOptions | None = None,
    home: tuple[ArrayLike, ArrayLike] | None = None,
    frames: Frames | None = None,
    targets: ArrayLike | None = None,
) -> mujoco.MjModel:
    """The compiled MjModel of `design` (see `build_spec`), its loops stiffened under load."""
    model = build_spec(design, options, home, frames, targets).compile()
    stiffen_loops(model, ModelOptions() if options is None else options)
    return model
