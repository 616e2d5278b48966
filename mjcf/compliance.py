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

Dynamics only set how fast a pose settles, never where (statics). The damper is implicit
(implicitfast), the spring explicit; the k dt part of the damping b = DAMPING_SCALE 2
sqrt(k m) + k dt turns the spring implicit too (backward Euler: the implicit damper's
(M + dt b) v' = ... holds -k (x + dt v') once b carries k dt). MuJoCo solves the loop
closures' forces with the plain mass matrix, before the implicit step: with a damper much
heavier per step than the inertia it moves (b dt well above the armature) those forces
are out of step with the motion, and the loaded machine diverged (measured: b dt at 4-8
times the spring slide's armature; 1-2.4 times held). So the spring slide's armature is
set per leg from its stiffness, k dt^2 / SPRING_STEP_STIFFNESS, which caps every spring
mode's per-step stiffness k dt^2 / m at SPRING_STEP_STIFFNESS (discrete critical damping
would then contract it by 1 / (1 + sqrt(0.7)) = 0.54 per step), and m in b is that
armature plus the heaviest leg-space mode the platform and the tuning payload reflect
(mjcf.servo.platform_leg_mass). With the armature drawn from k dt^2, the payload's own
inertia weighs less the larger the timestep: the loaded bench steps at 5 ms
(bench.sim.load.LOADED_TIMESTEP), what these constants were tuned at (at 1 ms 200 kg on
1e7 N/m diverged). The drives' armature grows with the payload (loaded_armature).

Mean settle steps to 1e-13 m over 96 workspace poses, levels 0, 0.5, 1 (50 kg on 5e7
N/m; 200 kg on 1e7 N/m; the rigid machine: 47.6): the spring armature at half the
drives', DAMPING_SCALE 0.5, ARMATURE_RATIO 5, 1 ms (as before): 83, 313; the per-leg
armature at 0.5, 5 ms: 66, 74; DAMPING_SCALE 0.75, ARMATURE_RATIO 20: 56, 65;
SPRING_STEP_STIFFNESS 0.7: 51, 73 (0.9 damping: 50, 81; 0.6 and 0.75: 53, 67). Starting
each pose from its level's equilibrium at home instead of the relaxed springs changes
none of these (the ramp, not the payload's drop, excites the slow modes).
"""

from __future__ import annotations

import mujoco
import numpy as np

from calib.mechanism.design import N_LEGS, Design
from mjcf.names import PLATFORM_BODY, leg_name
from mjcf.options import ModelOptions
from mjcf.servo import payload_sphere_inertia, platform_leg_mass

PAYLOAD_BODY = "payload"
# Each spring mode's largest per-step stiffness k dt^2 / m [-] (module docstring): the
# settle steps of the two README payloads traded against each other from 0.5 to 0.7.
SPRING_STEP_STIFFNESS = 0.7
TIP_MASS = 0.01  # [kg] the leg end the loop closes at
# loaded_armature's factor: at 2-3 the loaded levels diverged or took 170-640 steps (1 ms);
# at 5 ms the spectral radius falls from 5 to 20 and is flat beyond (0.70, 0.63 at 40).
ARMATURE_RATIO = 20.0
DAMPING_SCALE = 0.75
LOOP_WEIGHT_SCALE = 0.0001


def spring_damping(design: Design, options: ModelOptions, stiffness: float) -> float:
    """Damping [N s/m] of a leg spring of `stiffness` [N/m] (module docstring)."""
    m = float(np.max(np.linalg.eigvalsh(platform_leg_mass(design, options))))
    m += spring_armature(options, stiffness)
    return float(DAMPING_SCALE * 2.0 * np.sqrt(stiffness * m) + stiffness * options.timestep)


def spring_armature(options: ModelOptions, stiffness: float) -> float:
    """The armature [kg] of a spring slide of `stiffness` [N/m] (module docstring; tuned
    at bench.sim.load.LOADED_TIMESTEP)."""
    return stiffness * options.timestep**2 / SPRING_STEP_STIFFNESS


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
        armature=spring_armature(options, k),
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
    platform's weight, 7-9e-12 m at 50 and 200 kg with both at a hundredth of it (1 ms
    steps). It grows as the timestep squared (the loops' time constant is 2 steps): at 5
    ms, 1.7-1.9e-10 m at a hundredth, 1.7-1.9e-11 at a thousandth, 1.8-1.9e-12 m at
    LOOP_WEIGHT_SCALE, the settle steps unchanged throughout."""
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
