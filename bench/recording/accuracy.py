"""The workspace accuracy map's figures: predicted pose std of an identified model.

At commanded legs q the forward-kinematics pose x(theta) keeps the residual at zero, so
`dx/dtheta = J_x^-1 dr/dtheta` (calib.planning.information.pose_sensitivity) and a parameter
covariance Sigma predicts the pose covariance `S Sigma S^T` (6, 6). As in calib plan
(calib.planning.figures): position std = sqrt(trace of the position block) [m], orientation
std = sqrt(trace of the orientation block) [rad].

A PUS or RSS machine's map (chain_workspace_accuracy) is the same sum on the chain
interface: `dx/dtheta = -(dr/dx)^-1 dr/dtheta` at the actuators that close the loops.

Plain numpy on calib's kinematics; the Recorder only draws what this returns
(`Recorder.log_accuracy_map`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.mechanism.chains import fk as chain_fk
from calib.mechanism.chains.interface import ChainSet, dense_jacobian, outside_stroke
from calib.mechanism.design import Design, Model
from calib.mechanism.fk import home_pose
from calib.mechanism.ik import inverse_jacobian, inverse_kinematics, residual_jacobian

Array = NDArray[np.float64]


def predicted_pose_std(
    design: Design, covariance: ArrayLike, model: Model, p: ArrayLike, R: ArrayLike
) -> tuple[Array, Array]:
    """Position std (n,) [m] and orientation std (n,) [rad] at poses p (n, 3), R (n, 3, 3).

    `covariance` (model, model): of the identified theta (calib's IdentificationResult
    .covariance, of the gauge-fixed parameters in the tracker frame), `design` the
    identified design it belongs to.
    """
    C = np.asarray(covariance, dtype=float)
    p_arr = np.asarray(p, dtype=float)
    R_arr = np.asarray(R, dtype=float)
    if C.shape != (model, model):
        raise ValueError(f"covariance: expected ({model}, {model}), got {C.shape}")
    q = inverse_kinematics(design, p_arr, R_arr)
    S = np.linalg.solve(
        inverse_jacobian(design, p_arr, R_arr), residual_jacobian(design, p_arr, R_arr, model, q)
    )
    return _stds(S, C)


def _stds(S: NDArray[np.floating[Any]], C: Array) -> tuple[Array, Array]:
    """Position and orientation std (n,) of the pose covariances S C S^T, S (n, 6, k)."""
    pose_cov = S @ C @ np.swapaxes(S, 1, 2)
    diag = np.clip(np.diagonal(pose_cov, axis1=1, axis2=2), 0.0, None)
    position: Array = np.sqrt(diag[:, :3].sum(axis=1))
    orientation: Array = np.sqrt(diag[:, 3:].sum(axis=1))
    return position, orientation


def _grid_offsets(half_range: ArrayLike, per_axis: int) -> Array:
    """(per_axis^3, 3) [m] offsets on the grid within +-half_range (one or (3,))."""
    half = np.broadcast_to(np.asarray(half_range, dtype=float), (3,))
    axes = [np.linspace(-h, h, per_axis) for h in half]
    out: Array = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return out


def workspace_grid(
    design: Design, half_range: ArrayLike, per_axis: int = 7, centre: ArrayLike | None = None
) -> tuple[Array, Array]:
    """Poses on a per_axis^3 grid of positions within +-half_range [m] (one figure, or
    one per axis (3,)) of `centre` (3,) [m] (default home), at the home orientation, whose
    legs stay inside the stroke: p (n, 3) [m], R (n, 3, 3).

    A grid at one orientation rather than random poses: neighbouring points then differ
    by position only, so the colours of the map vary smoothly and can be read.
    """
    p_home, R_home = home_pose(design)
    offsets = _grid_offsets(half_range, per_axis)
    middle = p_home if centre is None else np.asarray(centre, dtype=float)
    p = middle[None] + offsets
    R = np.broadcast_to(R_home, (p.shape[0], 3, 3)).copy()
    if design.stroke is not None:
        q = inverse_kinematics(design, p, R)
        ok = np.all((q >= design.stroke[0]) & (q <= design.stroke[1]), axis=1)
        p, R = p[ok], R[ok]
    return p, R


def workspace_accuracy(
    design: Design,
    covariance: ArrayLike,
    model: Model,
    half_range: ArrayLike,
    per_axis: int = 7,
    centre: ArrayLike | None = None,
) -> tuple[Array, Array, Array]:
    """The map's data in one call: grid positions (n, 3) [m] (workspace_grid), position
    std (n,) [m] and orientation std (n,) [rad] (predicted_pose_std) there."""
    p, R = workspace_grid(design, half_range, per_axis, centre)
    position, orientation = predicted_pose_std(design, covariance, model, p, R)
    return p, position, orientation


def chain_workspace_accuracy(
    chains: ChainSet, covariance: ArrayLike, half_range: ArrayLike, per_axis: int = 7
) -> tuple[Array, Array, Array]:
    """workspace_accuracy for PUS or RSS `chains` (the identified ones; `covariance`
    (model, model) of their theta): grid positions (n, 3) [m] around their home pose, at
    its orientation, where every loop closes inside the stroke; position std (n,) [m]
    and orientation std (n,) [rad] there."""
    C = np.asarray(covariance, dtype=float)
    if C.shape != (chains.model, chains.model):
        raise ValueError(f"covariance: expected ({chains.model}, {chains.model}), got {C.shape}")
    p_home, R_home = chain_fk.home_pose(chains)
    p = p_home[None] + _grid_offsets(half_range, per_axis)
    R = np.broadcast_to(R_home, (p.shape[0], 3, 3)).copy()
    q = chains.inverse_kinematics(p, R, strict=False)
    ok = np.all(np.isfinite(q), axis=1) & ~outside_stroke(chains.stroke, q).any(axis=1)
    p, R, q = p[ok], R[ok], q[ok]
    S = -np.linalg.solve(chains.pose_jacobian(p, R, q), dense_jacobian(chains, p, R, q))
    position, orientation = _stds(S, C)
    return p, position, orientation
