"""A PUS or RSS design becomes an MJCF model (mujoco.MjSpec), as mjcf.builder does for UPS.

PUS leg i: a carriage body at the rail origin b_i with the actuated slide along e_i (the
slide's qpos the carriage travel x = s q; gear 1/s_i and gains s^2 as mjcf.builder's
legs), carrying the rod on a U joint (hinges u1, u2, the rod's z axis along the rod at
home), the rod's top site at l_i. RSS leg i: a crank body at the motor centre b_i, its z
axis the motor axis w_i and x the crank reference u_i, turned by the actuated hinge (qpos
the motor angle q), carrying at its tip r_i (cos phi0, sin phi0, 0) the rod on a ball
joint (damped: the rod's spin about itself is free in a 6-RSS and only the damping stops
it), the rod's top site at l_i. Each loop is closed at the platform joint a_i by a
site-form <connect>; position servos on the actuator joints; encoders are their actuator
lengths (m or rad); the platform, the tracker and the sensordata layout are
mjcf.builder's, so bench.sim.session reads either model by mjcf.names.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.pus_design import PusDesign
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.design import N_LEGS, Design
from calib.mechanism.frames import Frames
from calib.mechanism.rotations import matrix_to_quat
from mjcf.builder import (
    _add_base_plate,
    _add_defaults,
    _add_loops,
    _add_platform,
    _frame_with_z,
    _set_link_inertia,
    _set_options,
)
from mjcf.chain_servo import chain_home, chain_servo_gains, drive_armature
from mjcf.names import HOME_KEY, LEG_CLASS, leg_name
from mjcf.options import ModelOptions
from mjcf.sensors import add_sensors
from mjcf.sizes import CYLINDER_RADIUS, ROD_RADIUS, drawing_scale, platform_plate_size

Array = NDArray[np.float64]


def drawing_design(chains: PusChains | RssChains) -> Design:
    """The UPS design whose legs run from the fixed base points (rail origins, motor
    centres) to the platform joints at home: its home is the machine's, and mjcf's
    platform, base plate, scene and sizes are drawn from it."""
    p, R, _ = chain_home(chains)
    d = chains.design
    fixed = d.rail_origins if isinstance(d, PusDesign) else d.motor_centres
    legs = chains.platform_joints @ R.T + p - fixed
    return Design(fixed, chains.platform_joints, np.linalg.norm(legs, axis=1))


def _defaults(
    spec: mujoco.MjSpec,
    chains: ChainSet,
    drawn: Design,
    opts: ModelOptions,
    kp: float,
    kv: float,
    draw: float,
) -> tuple[mujoco.MjsDefault, mujoco.MjsDefault]:
    """mjcf.builder's default classes, the drive class on the chains' actuator joints with
    their stroke (m or rad); the drive's and the base's class."""
    drive, base = _add_defaults(spec, drawn, opts, kp, kv, draw)
    if isinstance(chains, RssChains):
        drive.joint.type = mujoco.mjtJoint.mjJNT_HINGE
    if chains.stroke is not None:
        drive.actuator.ctrllimited = True
        drive.actuator.ctrlrange = list(chains.stroke)
    return drive, base


def _add_rod(
    parent: mujoco.MjsBody, i: int, frame: Array, length: float, opts: ModelOptions, draw: float
) -> mujoco.MjsBody:
    """The rod body of leg i: z along the rod (`frame` (3, 3) relative to `parent`)."""
    rod = parent.add_body(name=leg_name(i, "rod"), quat=matrix_to_quat(frame))
    _set_link_inertia(rod, opts.link_mass, length)
    rod.add_geom(
        name=leg_name(i, "rod_geom"),
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=[0, 0, 0, 0, 0, length],
        size=[ROD_RADIUS * draw, 0, 0],
    )
    rod.add_site(name=leg_name(i, "top"), pos=[0, 0, length])
    return rod


def _add_pus_legs(
    spec: mujoco.MjSpec,
    chains: PusChains,
    opts: ModelOptions,
    rods: Array,
    drive: mujoco.MjsDefault,
    draw: float,
) -> None:
    """Rail, carriage on the slide, rod on the U joint; `rods` (6, 3) base to a_i at home."""
    d = chains.design
    lo, hi = chains.stroke or (-0.1 * draw, 0.1 * draw)
    for i in range(N_LEGS):
        b, e = d.rail_origins[i], d.rail_directions[i]
        spec.worldbody.add_geom(
            name=leg_name(i, "rail"),
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[*(b + d.scales[i] * lo * e), *(b + d.scales[i] * hi * e)],
            size=[0.8 * ROD_RADIUS * draw, 0, 0],
            rgba=[0.85, 0.55, 0.2, 1.0],
        )
        carriage = spec.worldbody.add_body(
            name=leg_name(i, "carriage"), pos=b, childclass=LEG_CLASS
        )
        carriage.add_joint(drive, name=leg_name(i, "slide"), axis=e)
        carriage.mass, carriage.inertia = opts.link_mass, [opts.link_mass * 1e-4] * 3
        carriage.ipos = [0.0, 0.0, 0.0]
        carriage.explicitinertial = True
        carriage.add_geom(name=leg_name(i, "carriage_geom"), type=mujoco.mjtGeom.mjGEOM_SPHERE,
                          size=[CYLINDER_RADIUS * draw, 0, 0])  # fmt: skip
        length = float(d.rod_lengths[i])
        rod = _add_rod(carriage, i, _frame_with_z(rods[i] / length), length, opts, draw)
        rod.add_joint(name=leg_name(i, "u1"), type=mujoco.mjtJoint.mjJNT_HINGE, axis=[1, 0, 0])
        rod.add_joint(name=leg_name(i, "u2"), type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0])


def _add_rss_legs(
    spec: mujoco.MjSpec,
    chains: RssChains,
    opts: ModelOptions,
    rods: Array,
    q_home: Array,
    drive: mujoco.MjsDefault,
    draw: float,
) -> None:
    """Crank on the motor hinge, rod on a ball joint at its tip; `rods` (6, 3) at home."""
    d = chains.design
    u, v = d.crank_basis()
    for i in range(N_LEGS):
        F0 = np.stack([u[i], v[i], d.motor_axes[i]], axis=1)  # the crank's frame at q = 0
        r, phi0 = float(d.crank_lengths[i]), float(d.crank_offsets[i])
        crank = spec.worldbody.add_body(name=leg_name(i, "crank"), pos=d.motor_centres[i],
                                        quat=matrix_to_quat(F0), childclass=LEG_CLASS)  # fmt: skip
        crank.add_joint(drive, name=leg_name(i, "motor"), axis=[0, 0, 1])
        tip = r * np.array([np.cos(phi0), np.sin(phi0), 0.0])
        m = opts.link_mass
        crank.mass, crank.ipos = m, 0.5 * tip
        crank.inertia = [m * r**2 / 12 + m * 1e-4, m * r**2 / 12 + m * 1e-4, m * r**2 / 12]
        crank.explicitinertial = True
        crank.add_geom(name=leg_name(i, "crank_geom"), type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                       fromto=[0, 0, 0, *tip], size=[CYLINDER_RADIUS * draw, 0, 0])  # fmt: skip
        c, s = np.cos(q_home[i]), np.sin(q_home[i])
        turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        length = float(d.rod_lengths[i])
        # The rod's home frame seen from the crank turned by q_home (ball at identity).
        frame = turn.T @ F0.T @ _frame_with_z(rods[i] / length)
        rod = _add_rod(crank, i, frame, length, opts, draw)
        rod.pos = tip
        axial = min(m * 1e-4, m * length**2 / 12)
        # Per-step damping of the free spin ~ axial / dt: the spin decays by half a step.
        rod.add_joint(name=leg_name(i, "ball"), type=mujoco.mjtJoint.mjJNT_BALL,
                      damping=axial / opts.timestep)  # fmt: skip


def build_chain_spec(
    chains: PusChains | RssChains,
    options: ModelOptions | None = None,
    frames: Frames | None = None,
    targets: Array | None = None,
) -> mujoco.MjSpec:
    """The MjSpec of a PUS or RSS machine at its home (mid-stroke), with the `home` key."""
    opts = ModelOptions() if options is None else options
    points = np.zeros((0, 3)) if targets is None else np.asarray(targets, dtype=float)
    p_home, R_home, q_home = chain_home(chains)
    rods = chains.platform_joints @ R_home.T + p_home - chains.base_side_joints(q_home[None])[0]
    drawn = drawing_design(chains)
    kp, kv = chain_servo_gains(chains, opts, platform_plate_size(drawn)[0])
    draw = drawing_scale(drawn)
    spec = mujoco.MjSpec()
    _set_options(spec, opts)
    drive, base_class = _defaults(spec, chains, drawn, opts, kp, kv, draw)
    _add_base_plate(spec, drawn, base_class)
    if isinstance(chains, PusChains):
        _add_pus_legs(spec, chains, opts, rods, drive, draw)
    else:
        _add_rss_legs(spec, chains, opts, rods, q_home, drive, draw)
    _add_platform(spec, drawn, opts, (p_home, R_home), frames, points, draw)
    _add_loops(spec, opts)
    _add_drives(spec, chains, opts, kp, kv, drive)
    add_sensors(spec, frames is not None, points.shape[0])
    _add_home_key(spec, chains, p_home, R_home, q_home)
    return spec


def _add_drives(
    spec: mujoco.MjSpec,
    chains: ChainSet,
    opts: ModelOptions,
    kp: float,
    kv: float,
    drive: mujoco.MjsDefault,
) -> None:
    """Position servos on the actuator joints (PUS: geared by the drive scale)."""
    joint = "slide" if isinstance(chains, PusChains) else "motor"
    armature = drive_armature(chains, opts)
    for i in range(N_LEGS):
        spec.joint(leg_name(i, joint)).armature = float(armature[i])
        act = spec.add_actuator(drive, name=leg_name(i, "drive"), target=leg_name(i, joint),
                                trntype=mujoco.mjtTrn.mjTRN_JOINT)  # fmt: skip
        if isinstance(chains, PusChains) and chains.design.scales[i] != 1.0:
            s_i = float(chains.design.scales[i])
            act.gear = [1.0 / s_i, 0, 0, 0, 0, 0]
            act.set_to_position(kp=kp * s_i**2, kv=kv * s_i**2)


def _add_home_key(spec: mujoco.MjSpec, chains: ChainSet, p: Array, R: Array, q: Array) -> None:
    """The `home` keyframe: actuators at home, U joints 0 or balls at identity, platform."""
    if isinstance(chains, PusChains):
        legs = [[float(chains.design.scales[i] * q[i]), 0.0, 0.0] for i in range(N_LEGS)]
    else:
        legs = [[float(q[i]), 1.0, 0.0, 0.0, 0.0] for i in range(N_LEGS)]
    qpos = np.concatenate([np.ravel(legs), p, matrix_to_quat(R)])
    spec.add_key(name=HOME_KEY, qpos=qpos, ctrl=q)


def build_chain_model(
    chains: PusChains | RssChains,
    options: ModelOptions | None = None,
    frames: Frames | None = None,
    targets: Array | None = None,
) -> mujoco.MjModel:
    """The compiled MjModel (see `build_chain_spec`)."""
    return build_chain_spec(chains, options, frames, targets).compile()
