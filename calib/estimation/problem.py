"""The linearised identification problem: residuals, Jacobians and their whitening.

Residual of pose j, leg i (DESIGN.md): `r_ij = L0_i + s_i q_ij - |p_j + R_j a_i - b_i|` [m],
where (p_j, R_j) is the platform pose in the base frame. In the base frame it is the
measured pose; with a tracker in its own frame it is `T_tb^-1 T_tm,j T_pm^-1` of the
measured target pose, and the twelve frame parameters join theta:

    x = [theta (model), base_in_tracker (rho, omega), marker_in_platform (rho', omega')]

Frame increments: `p_tb += rho`, `R_tb <- exp(omega) R_tb` (tracker axes) and
`p_pm += rho'`, `R_pm <- exp(omega') R_pm` (platform axes).

Noise: the tracker's position noise (per axis, sigma_p) and orientation noise (a small
rotation, sigma_r) act on the target pose, the encoder noise (sigma_q) on q. To first
order the residual covariance of pose j is

    C_j = sigma_p^2 U U^T + sigma_r^2 V V^T + sigma_q^2 diag(s^2)          (6, 6) [m^2]

with U the leg directions u_i (rows) and V the rows `(R_j (a_i - p_pm)) x u_i`: the
rotation noise turns the platform about the target origin, not the platform origin.
Isotropic noise stays isotropic when rotated into base axes, so C does not depend on
base_in_tracker.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.mechanism.design import N_LEGS, Design, Model
from calib.mechanism.frames import Frames, Transform, platform_in_base
from calib.mechanism.ik import chain_blocks, cross3, rotate_points, vector_norms
from calib.mechanism.rotations import rotvec_to_matrix, skew
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.statistics.whiten import whitening

Array = NDArray[np.float64]
N_FRAME = 12  # base_in_tracker (6) + marker_in_platform (6)


@dataclass(frozen=True, eq=False)
class Linearisation:
    """The problem at one estimate.

    Attributes:
        residuals: (n, 6) r_ij [m].
        jacobian: (n, 6, P) dr/dx (P = model, + 12 with frames).
        cholesky: (n, 6, 6) lower factors L_j of C_j.
        whitened: (n, 6) L_j^-1 r_j.
        whitened_jacobian: (n, 6, P) L_j^-1 dr_j/dx.
        position_lever: (n, 6, 3) U (rows u_i). rotation_lever: (n, 6, 3) V.
        scales: (6,) the leg scales s_i.
    """

    residuals: Array
    jacobian: Array
    cholesky: Array
    whitened: Array
    whitened_jacobian: Array
    position_lever: Array
    rotation_lever: Array
    scales: Array

    def cofactors(self) -> Array:
        """(3, n, 6, 6) Q_k with C_j = sum_k sigma_k^2 Q_kj (position, rotation, encoder)."""
        U, V = self.position_lever, self.rotation_lever
        n = U.shape[0]
        Q = np.empty((3, n, N_LEGS, N_LEGS))
        Q[0] = U @ np.swapaxes(U, -1, -2)
        Q[1] = V @ np.swapaxes(V, -1, -2)
        Q[2] = np.diag(self.scales**2)[None]
        return Q


@dataclass(frozen=True, eq=False)
class Estimate:
    """A geometry and, with a tracker in its own frame, its measuring frames."""

    design: Design
    frames: Frames | None = None


def base_poses(measurements: Measurements, frames: Frames | None) -> tuple[Array, Array]:
    """Platform poses (n, 3), (n, 3, 3) in the base frame implied by the measurements."""
    R = measurements.rotations
    if frames is None:
        return measurements.positions, R
    return platform_in_base(frames, measurements.positions, R)


def frame_pose_derivatives(frames: Frames, p: Array, R: Array) -> Array:
    """D (n, 6, 12): the platform-pose increment (dp, dphi) per unit frame increment."""
    R_tbT = frames.base_in_tracker.rotation.T
    p_pm = frames.marker_in_platform.position
    n = p.shape[0]
    D = np.zeros((n, 6, N_FRAME))
    D[:, :3, 0:3] = -R_tbT
    D[:, :3, 3:6] = skew(p) @ R_tbT
    D[:, 3:, 3:6] = -R_tbT
    D[:, :3, 6:9] = -R
    D[:, :3, 9:12] = -R @ skew(p_pm)
    D[:, 3:, 9:12] = -R
    return D


def residuals_and_covariance(
    design: Design,
    measurements: Measurements,
    noise: PoseNoise,
    frames: Frames | None = None,
    term_length: Array | None = None,
) -> tuple[Array, Array, Array, Array, Array, Array, Array]:
    """r (n, 6), C (n, 6, 6) and what the Jacobians need: p, R, R a_i, u, V.

    The light part of `linearise` (no Jacobian), for cost evaluations of many poses.
    `term_length` (n, 6) [m]: leg length the non-geometric terms add (calib.mechanism.terms).
    """
    p, R = base_poses(measurements, frames)
    Ra = rotate_points(design.platform_joints, R)
    legs = Ra - design.base_joints[None]
    legs += p[:, None, :]
    lengths = vector_norms(legs)
    r: Array = design.leg_offsets + design.leg_scales * measurements.encoders - lengths
    if term_length is not None:
        r += term_length
    u = legs / lengths[..., None]
    lever = Ra if frames is None else Ra - (R @ frames.marker_in_platform.position)[:, None, :]
    V = cross3(lever, u)
    C = noise.sigma_position**2 * (u @ np.swapaxes(u, -1, -2))
    C += noise.sigma_rotation**2 * (V @ np.swapaxes(V, -1, -2))
    C += noise.sigma_encoder**2 * np.diag(design.leg_scales**2)[None]
    return r, C, p, R, Ra, u, V


def linearise(
    design: Design,
    measurements: Measurements,
    model: Model,
    noise: PoseNoise,
    frames: Frames | None = None,
    term_length: Array | None = None,
) -> Linearisation:
    """Residuals, Jacobians and whitening at (design, frames); see the module docstring.

    `term_length` (n, 6) [m]: leg length the non-geometric terms add (their columns are
    calib.estimation.terms_gls's).
    """
    r, C, p, R, Ra, u, V = residuals_and_covariance(
        design, measurements, noise, frames, term_length
    )
    q = measurements.encoders
    L = whitening(C)
    Linv = np.linalg.inv(L)  # (n, 6, 6) lower triangular
    w: Array = np.einsum("nij,nj->ni", Linv, r)
    blocks = chain_blocks(u, R, q, model)
    n, k = blocks.shape[0], blocks.shape[2]
    P = model + (0 if frames is None else N_FRAME)
    J = np.zeros((n, N_LEGS, P))
    W = np.zeros((n, N_LEGS, P))
    # Leg i's row is non-zero in its own chain only: L^-1 J is the outer product of
    # column i of L^-1 with that row, chain by chain.
    W[..., :36] = (Linv[..., None] * blocks[:, None, :, :6]).reshape(n, N_LEGS, 36)
    for i in range(N_LEGS):
        J[:, i, 6 * i : 6 * i + 6] = blocks[:, i, :6]
        for extra, start in ((6, 36), (7, 42)):
            if k > extra:
                J[:, i, start + i] = blocks[:, i, extra]
                W[:, :, start + i] = Linv[:, :, i] * blocks[:, i, extra][:, None]
    if frames is not None:
        Jx = np.concatenate([u, cross3(Ra, u)], axis=-1)
        Jf = -(Jx @ frame_pose_derivatives(frames, p, R))
        J[..., model:] = Jf
        W[..., model:] = Linv @ Jf
    return Linearisation(r, J, L, w, W, u, V, design.leg_scales)


def update_frames(frames: Frames, step: Array) -> Frames:
    """Frames after an increment (12,) in the parametrisation of the module docstring."""
    tb, pm = frames.base_in_tracker, frames.marker_in_platform
    dR = rotvec_to_matrix(np.stack([step[3:6], step[9:12]]))
    return Frames(
        Transform(tb.position + step[0:3], dR[0] @ tb.rotation),
        Transform(pm.position + step[6:9], dR[1] @ pm.rotation),
    )
