"""The loaded machine: a payload body on the platform and a spring in series with each drive.

Leg compliance (DESIGN.md, "Non-geometric terms": L_i = ... + c_i f_i) is realised by
physics. Each leg gets a second slide, between the drive's rod and the site its loop
closes at, with a joint spring of stiffness k_i (springref 0): under the axial tension
f_i the leg grows by f_i / k_i while the drive, whose actuator length the encoder reads,
stays where its servo holds it. So c_i = 1 / k_i exactly in statics, whatever the servo's
own stiffness (the encoder reads the drive, not the command).

The payload is a body welded to the platform at `payload_com`, of mass `payload`. With
`gravity` off, the platform and the legs are weightless (MuJoCo gravcomp 1) and gravity
acts on the payload alone: the legs then carry exactly the load of the nominal's `"load"`
and, being weightless two-force members between a U and an S joint, carry it axially.
With `gravity` on, the platform's and links' weight is added (not in the load: an
unmodelled error, as without a payload).

Dynamics only set how fast a pose settles, never where (statics): the springs' damping is
b = DAMPING_SCALE 2 sqrt(k m) + k dt, m the heaviest leg-space mode the platform and the
tuning payload reflect (mjcf.servo.platform_leg_mass) plus the spring's own armature
(DAMPING_SCALE 1 is the discrete critical damping of that mode; of 0.1-1, 0.5 settled
the payload levels 0, 0.5, 1 fastest at 50 kg, and settles 10-200 kg, measured). The
damper is implicit (implicitfast), the spring explicit, and the k dt part keeps every
lighter mode stable (the step map's trace condition 0 < k dt^2 / m < 2 (2 + b dt / m)
holds for every m once b >= k dt / 2). The drives' armature grows with the payload
(loaded_armature).
"""

from __future__ import annotations

import mujoco
import numpy as np

from calib.mechanism.design import N_LEGS, Design
from mjcf.names import PLATFORM_BODY, leg_name
from mjcf.options import ModelOptions
from mjcf.servo import payload_sphere_inertia, platform_leg_mass

PAYLOAD_BODY = "payload"
# The spring slide's own armature, relative to the drive's (numerical, no weight): at 0.1
# the loaded machine diverged, at 0.2-0.3 the full payload level settled in 150-950
# steps; 0.4-0.7 all settle in 80-90 steps on average (50 kg, 5e7 N/m, measured).
SPRING_ARMATURE_RATIO = 0.5
TIP_MASS = 0.01  # [kg] the leg end the loop closes at
# loaded_armature's factor: at 2-3 the loaded levels diverged or took 170-640 steps.
ARMATURE_RATIO = 5.0
DAMPING_SCALE = 0.5
LOOP_WEIGHT_SCALE = 0.01


def spring_damping(design: Design, options: ModelOptions, stiffness: float) -> float:
    """Damping [N s/m] of a leg spring of `stiffness` [N/m] (module docstring)."""
    m = float(np.max(np.linalg.eigvalsh(platform_leg_mass(design, options))))
    m += spring_armature(options)
    return float(DAMPING_SCALE * 2.0 * np.sqrt(stiffness * m) + stiffness * options.timestep)


def spring_armature(options: ModelOptions) -> float:
    """The spring slide's armature [kg]."""
    return SPRING_ARMATURE_RATIO * options.drive_armature


def weightless(body: mujoco.MjsBody, options: ModelOptions) -> None:
    """Compensate `body`'s weight when only the payload weighs (module docstring)."""
    if options.loaded and not options.gravity:
        body.gravcomp = 1.0


def add_spring(
    design: Design, options: ModelOptions, rod: mujoco.MjsBody, i: int
) -> mujoco.MjsBody:
    """Leg i's spring slide on its rod (0-based i); the body the loop closes at (the rod
    itself for rigid legs)."""
    if options.leg_stiffness is None:
        return rod
    k = float(options.leg_stiffness[i])
    tip = rod.add_body(name=leg_name(i, "tip"))
    tip.add_joint(
        name=leg_name(i, "spring"),
        type=mujoco.mjtJoint.mjJNT_SLIDE,
        axis=[0, 0, 1],
        stiffness=k,
        springref=0.0,
        damping=spring_damping(design, options, k),
        armature=spring_armature(options),
    )
    # A light end piece: its weight is compensated like the links' (weightless).
    tip.mass = TIP_MASS
    tip.ipos = [0.0, 0.0, float(design.leg_offsets[i])]
    tip.inertia = [1e-6 * options.link_mass] * 3
    tip.explicitinertial = True
    weightless(tip, options)
    return tip


def add_payload(options: ModelOptions, platform: mujoco.MjsBody) -> None:
    """The payload body welded to the platform (a steel sphere's inertia), if loaded."""
    if not options.loaded:
        return
    body = platform.add_body(name=PAYLOAD_BODY, pos=list(options.payload_com))
    m = options.payload
    body.mass = m
    body.ipos = [0.0, 0.0, 0.0]  # the centre of mass at the body origin, payload_com
    body.inertia = [payload_sphere_inertia(m)] * 3
    body.explicitinertial = True


def stiffen_loops(model: mujoco.MjModel, options: ModelOptions) -> None:
    """Lower the leg ends' and the platform's inverse weight to LOOP_WEIGHT_SCALE times the
    platform's (in place), so the loops hold under load: MuJoCo scales a connect's
    regulariser R = (1 - d) / d * diagApprox with the bodies' invweight0 (the impedance d
    is capped at 0.9999), which for a light leg end (the U hinges' transverse swing, ~13
    / kg) opens a loop by 4e-7 m under 300 N. The reference acceleration (solref) is
    unchanged. Measured (bench.run.terms.unmodelled_deflection): the legs' deflection
    beyond c_i f_i is 3e-7 m at 100 kg as compiled, 7e-10 m with the leg ends at the
    platform's weight, 7-9e-12 m at 50 and 200 kg with both at a hundredth of it, the
    settle steps unchanged."""
    if options.leg_stiffness is None:
        return
    platform = model.body(PLATFORM_BODY).id
    weight = LOOP_WEIGHT_SCALE * model.body_invweight0[platform]
    for i in range(N_LEGS):
        model.body_invweight0[model.body(leg_name(i, "tip")).id] = weight
    model.body_invweight0[platform] = weight


def loaded_armature(design: Design, options: ModelOptions) -> float:
    """The drives' armature [kg] for the tuning payload: at least ARMATURE_RATIO times the
    heaviest leg-space mode the platform and payload reflect, so the leg-space modes keep
    nearly equal masses and one servo (kp, kv) damps them all (mjcf.options); it has no
    weight, so the statics do not change."""
    m = float(np.max(np.linalg.eigvalsh(platform_leg_mass(design, options))))
    return max(options.drive_armature, ARMATURE_RATIO * m)
