"""Home state and position-servo gains of a PUS or RSS machine (mjcf.servo for UPS legs).

The leg-space mass in actuator coordinates is G^T M_x G plus the drives' armature, with
G = dx/dq = -(dr/dx)^-1 diag(dr/dq) from the chains' derivatives at home. An RSS motor's
armature is ModelOptions.drive_armature times its crank length squared: the same
reflected mass at the crank tip as a slide's, so both kinds settle at the same rate.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.mechanism.chains.fk import home_pose
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.design import N_LEGS
from mjcf.options import ModelOptions

Array = NDArray[np.float64]


def chain_home(chains: ChainSet) -> tuple[Array, Array, Array]:
    """Home pose p (3,), R (3, 3) (FK of mid-stroke) and its actuators q (6,) = IK(home)."""
    p, R = home_pose(chains)
    return p, R, chains.inverse_kinematics(p[None], R[None])[0]


def drive_armature(chains: ChainSet, options: ModelOptions) -> Array:
    """Armature (6,) of each actuator joint [kg for slides, kg m^2 for motors]."""
    if isinstance(chains, RssChains):
        out: Array = options.drive_armature * chains.design.crank_lengths**2
        return out
    return np.full(N_LEGS, options.drive_armature)


def chain_reflected_mass(chains: ChainSet, options: ModelOptions, radius: float) -> Array:
    """Actuator-space mass matrix at home (6, 6): the platform (a disc of `radius` [m]
    and ModelOptions.platform_mass) through G, plus the drives' armature."""
    p, R, q = chain_home(chains)
    J = chains.pose_jacobian(p[None], R[None], q[None])[0]
    D = chains.actuator_derivative(p[None], R[None], q[None])[0]
    G = -np.linalg.solve(J, np.diag(D))
    m = options.platform_mass
    inertia = np.array([m * radius**2 / 4, m * radius**2 / 4, m * radius**2 / 2])
    M_x = np.diag(np.concatenate([np.full(3, m), inertia]))
    out: Array = G.T @ M_x @ G + np.diag(drive_armature(chains, options))
    return out


def chain_servo_gains(
    chains: ChainSet, options: ModelOptions, radius: float
) -> tuple[float, float]:
    """(kp, kv) for discrete critical damping of the heaviest actuator-space mode (as
    mjcf.servo.servo_gains: kp dt^2 / m = 2 + d - 2 sqrt(1 + d), kv dt / m = d)."""
    m_max = float(np.max(np.linalg.eigvalsh(chain_reflected_mass(chains, options, radius))))
    dt, d = options.timestep, options.servo_bandwidth
    return float((2.0 + d - 2.0 * np.sqrt(1.0 + d)) * m_max / dt**2), d * m_max / dt
