"""The forward problem of a point tracker at one estimate: residuals, Jacobians, covariance.

The predicted points, their sensitivities and their noise of calib.estimation.point_problem's
docstring (PointObservations solves this problem in the one core), for the poses given by
forward kinematics of the encoder readings: of UPS legs (point_linearise, calib.mechanism.ik)
or of any chain kind (chain_point_linearise, through calib.mechanism.chains' interface);
what follows the poses is one function (points_at_poses).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.errors import ConvergenceError
from calib.files.textfile import csv_line
from calib.mechanism.chains.fk import forward_kinematics as chain_fk
from calib.mechanism.chains.interface import ChainSet, placed_blocks
from calib.mechanism.design import Design, Model
from calib.mechanism.fk import FKResult, forward_kinematics
from calib.mechanism.frames import Transform
from calib.mechanism.ik import assemble_jacobian, chain_blocks, cross3, rotate_points, vector_norms
from calib.mechanism.rotations import skew
from calib.observations.points import PointMeasurements, PointNoise
from calib.statistics.whiten import whitening

Array = NDArray[np.float64]
N_TRACKER = 6  # base_in_tracker increments


@dataclass(frozen=True, eq=False)
class PointLinearisation:
    """The point problem at one estimate.

    Attributes:
        residuals: (n, 3m) measured minus predicted points [m].
        jacobian: (n, 3m, P) d(residual)/d(theta, base_in_tracker, targets).
        cholesky: (n, 3m, 3m) lower factors of the residual covariance.
        whitened: (n, 3m). whitened_jacobian: (n, 3m, P).
        positions: (n, 3), rotations: (n, 3, 3): the poses by FK (warm start for the next).
        encoder_lever: (n, 3m, 6) G = dy/dq (for variance components).
        point_sigma: (n, 3m) the per-coordinate point std [m].
    """

    residuals: Array
    jacobian: Array
    cholesky: Array
    whitened: Array
    whitened_jacobian: Array
    positions: Array
    rotations: Array
    encoder_lever: Array
    point_sigma: Array


def n_unknowns(model: int, n_targets: int, tracker: bool) -> int:
    """P: theta, base_in_tracker (tracker frame only), the targets."""
    return model + (N_TRACKER if tracker else 0) + 3 * n_targets


def point_linearise(
    design: Design,
    targets: Array,
    base_in_tracker: Transform | None,
    m: PointMeasurements,
    model: Model,
    noise: PointNoise,
    start: tuple[Array, Array] | None = None,
    leg_offset: Array | None = None,
) -> PointLinearisation:
    """Residuals, Jacobians and whitening at one estimate (module docstring).

    `base_in_tracker` None: the points are measured in the base frame. `start`: poses
    (n, 3), (n, 3, 3) to warm-start the forward kinematics from. `leg_offset` (n, 6) [m]:
    added to the legs' L0 + s q (the terms'). Raises ConvergenceError naming the line of
    the first data row whose forward kinematics fails.
    """
    q = m.encoders
    q_fk = q if leg_offset is None else q + leg_offset / design.leg_scales  # dL/ds stays q
    fk = forward_kinematics(design, q_fk, *(start if start is not None else (None, None)))
    _check_converged(fk)
    p, R = fk.positions, fk.rotations
    Ra = rotate_points(design.platform_joints, R)
    legs = Ra - design.base_joints[None]
    legs += p[:, None, :]
    u = legs / vector_norms(legs)[..., None]
    Jx = np.concatenate([u, cross3(Ra, u)], axis=-1)
    Jx_inv = np.linalg.inv(Jx)
    dx_dtheta = Jx_inv @ assemble_jacobian(chain_blocks(u, R, q, model), model)
    dx_dq = Jx_inv * design.leg_scales[None, None, :]
    return points_at_poses(p, R, dx_dtheta, dx_dq, targets, base_in_tracker, m, noise)


def chain_point_linearise(
    chains: ChainSet,
    targets: Array,
    base_in_tracker: Transform | None,
    m: PointMeasurements,
    noise: PointNoise,
    start: tuple[Array, Array] | None = None,
) -> PointLinearisation:
    """point_linearise on any chain kind: the poses by the chains' forward kinematics of
    the actuator readings, dx/dtheta = -(dr/dx)^-1 dr/dtheta and dx/dq = -(dr/dx)^-1
    diag(dr/dq) through the chain interface (the implicit function theorem on r = 0).
    For UPS chains these are point_linearise's sensitivities (dr/dx = -J_x)."""
    q = m.encoders
    fk = chain_fk(chains, q, *(start if start is not None else (None, None)))
    _check_converged(fk)
    p, R = fk.positions, fk.rotations
    _, G, dq, blocks = chains.linearisation(p, R, q)
    minus_inv = -np.linalg.inv(G)
    dx_dtheta = minus_inv @ placed_blocks(chains, blocks)
    dx_dq = minus_inv * dq[:, None, :]
    return points_at_poses(p, R, dx_dtheta, dx_dq, targets, base_in_tracker, m, noise)


def _check_converged(fk: FKResult) -> None:
    """ConvergenceError naming the line of the first data row whose forward kinematics
    fails."""
    if not np.all(fk.ok):
        row = int(np.flatnonzero(~fk.ok)[0])
        raise ConvergenceError(
            f"line {csv_line(row)}: forward kinematics of the encoder readings fails "
            f"({int(np.sum(~fk.ok))} of {fk.ok.size} poses; legs outside the workspace?)"
        )


def points_at_poses(
    p: Array,
    R: Array,
    dx_dtheta: Array,
    dx_dq: Array,
    targets: Array,
    base_in_tracker: Transform | None,
    m: PointMeasurements,
    noise: PointNoise,
) -> PointLinearisation:
    """The point problem at the poses p (n, 3), R (n, 3, 3) that the kinematics gives,
    with their sensitivities dx/dtheta (n, 6, model) and dx/dq (n, 6, 6) (module
    docstring of calib.estimation.point_problem); any chain kind's."""
    n, k, model = len(m), m.n_targets, dx_dtheta.shape[-1]
    tb = Transform.identity() if base_in_tracker is None else base_in_tracker
    Rc = rotate_points(targets, R)  # (n, k, 3)
    world = Rc + p[:, None, :]
    y = world @ tb.rotation.T + tb.position
    # dy/dx per target: R_tb [I, -[R c]x]  (n, k, 3, 6)
    Dy = np.empty((n, k, 3, 6))
    Dy[..., :3] = tb.rotation
    Dy[..., 3:] = -tb.rotation @ skew(Rc)
    P = n_unknowns(model, k, base_in_tracker is not None)
    dy = np.zeros((n, k, 3, P))
    dy[..., :model] = Dy @ dx_dtheta[:, None]
    col: int = model
    if base_in_tracker is not None:
        dy[..., col : col + 3] = np.eye(3)
        dy[..., col + 3 : col + 6] = -skew(y - tb.position)
        col += N_TRACKER
    RtbR = tb.rotation @ R  # (n, 3, 3)
    for t in range(k):
        dy[:, t, :, col + 3 * t : col + 3 * t + 3] = RtbR
    J = -dy.reshape(n, 3 * k, P)
    r = (m.points - y).reshape(n, 3 * k)
    G = (Dy @ dx_dq[:, None]).reshape(n, 3 * k, 6)
    sigma = noise.sigma_point + noise.distance_coefficient * vector_norms(y)  # (n, k)
    sig = np.repeat(sigma, 3, axis=1)
    C = noise.sigma_encoder**2 * (G @ np.swapaxes(G, -1, -2))
    C[:, np.arange(3 * k), np.arange(3 * k)] += sig**2
    L = whitening(C)
    Linv = np.linalg.inv(L)
    w: Array = np.einsum("nij,nj->ni", Linv, r)
    W: Array = Linv @ J
    return PointLinearisation(r, J, L, w, W, p, R, G, sig)
