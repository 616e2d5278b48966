"""Position-servo gains of the legs, from the leg-space mass the platform reflects onto them."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.mechanism.design import N_LEGS, Design
from calib.mechanism.ik import inverse_jacobian
from mjcf.home import home_state
from mjcf.options import ModelOptions
from mjcf.sizes import platform_plate_size

Array = NDArray[np.float64]
_PAYLOAD_DENSITY = 7850.0  # [kg/m^3] steel: a compact payload


def _payload_inertia(options: ModelOptions) -> Array:
    """Spatial inertia (6, 6) about the platform origin of the tuning payload (mjcf.compliance)
    [kg, kg m, kg m^2], in the platform frame at home's orientation."""
    m = options.tuning_payload
    r = np.asarray(options.payload_com, dtype=float)
    rx = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
    out = np.zeros((6, 6))
    out[:3, :3] = m * np.eye(3)
    out[:3, 3:] = -m * rx
    out[3:, :3] = m * rx
    out[3:, 3:] = payload_sphere_inertia(m) * np.eye(3) - m * rx @ rx
    return out


def payload_sphere_radius(mass: float) -> float:
    """Radius [m] of a payload of `mass` [kg] as a solid steel sphere."""
    return float((3.0 * mass / (4.0 * np.pi * _PAYLOAD_DENSITY)) ** (1.0 / 3.0))


def payload_sphere_inertia(mass: float) -> float:
    """Moment of inertia [kg m^2] of a payload of `mass` [kg] as a solid steel sphere."""
    return float(0.4 * mass * payload_sphere_radius(mass) ** 2)


def platform_leg_mass(design: Design, options: ModelOptions) -> Array:
    """Leg-space mass (6, 6) [kg] the platform and the tuning payload reflect at home."""
    p, R, _ = home_state(design)
    J = inverse_jacobian(design, p[None], R[None])[0]
    m = options.platform_mass
    radius, half_height = platform_plate_size(design)
    transverse = m * (3.0 * radius**2 + (2.0 * half_height) ** 2) / 12.0
    inertia = np.array([transverse, transverse, 0.5 * m * radius**2])
    M_x = np.diag(np.concatenate([np.full(3, m), inertia]))
    if options.loaded:
        M_x = M_x + _payload_inertia(options)
    J_inv = np.linalg.inv(J)
    out: Array = J_inv.T @ M_x @ J_inv
    return out


def reflected_mass(design: Design, options: ModelOptions) -> Array:
    """Leg-space mass matrix at home (6, 6) [kg]: J_x^-T M_x J_x^-1 plus the rod links."""
    rod = options.link_mass + options.drive_armature
    M_q: Array = platform_leg_mass(design, options) + rod * np.eye(N_LEGS)
    return M_q


def servo_gains(design: Design, options: ModelOptions) -> tuple[float, float]:
    """Position-servo gains (kp [N/m], kv [N s/m]) from the heaviest leg-space mode.

    MuJoCo's dampratio would use the slide's own (tree) inertia and miss the platform
    hanging on it through the loop; so the gains come from the largest eigenvalue m of
    the reflected mass. Under implicitfast the spring is explicit and the damper
    implicit: v' = (v - dt kp/m x) / (1 + d), d = kv dt / m. Its two eigenvalues
    coincide (discrete critical damping) at kp dt^2 / m = 2 + d - 2 sqrt(1 + d), where
    they are 1 / sqrt(1 + d): 0.41 per step for the default d = 5 (see ModelOptions).
    """
    m_max = float(np.max(np.linalg.eigvalsh(reflected_mass(design, options))))
    dt = options.timestep
    d = options.servo_bandwidth
    a = 2.0 + d - 2.0 * np.sqrt(1.0 + d)
    return float(a * m_max / dt**2), d * m_max / dt
