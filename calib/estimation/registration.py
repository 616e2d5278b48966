"""Registration: a campaign's measuring frames with the geometry fixed.

A pose tracker measures `T_tm,j = X T_bp,j Y` with `X = base_in_tracker`, `Y =
marker_in_platform` and `T_bp,j` the platform pose, which the geometry gives from the
encoders by forward kinematics. The closed-form start needs no guess from the user:

1. `T_bp,j` by forward kinematics of the (nominal) design;
2. relative motions `A = T_tm,i^-1 T_tm,j` and `B = T_bp,i^-1 T_bp,j` satisfy `B Y = Y A`
   (hand-eye calibration): the rotation vectors obey `beta = R_Y alpha`, solved by
   orthogonal Procrustes (Park and Martin 1994, IEEE T-RA 10(5)), then the translation by
   linear least squares `(R_B - I) t_Y = R_Y t_A - t_B`;
3. `X = T_tm,j Y^-1 T_bp,j^-1`, averaged over the poses (chordal mean of the rotations).

It holds for any tracker placement and orientation (upside down included); it needs
rotations about at least two distinct axes. Gauss-Newton on the whitened leg residuals
(calib.estimation.pose_model.register_frames: the one core on the frame columns only)
then refines the twelve frame parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.errors import IdentifiabilityError, InputError
from calib.estimation.result import Status
from calib.mechanism.design import Design
from calib.mechanism.fk import forward_kinematics
from calib.mechanism.frames import Frames, Transform
from calib.mechanism.rotations import matrix_to_rotvec
from calib.observations.poses import Measurements

Array = NDArray[np.float64]
Index = NDArray[np.intp]
FRAME_PARAMETER_NAMES: tuple[str, ...] = tuple(
    f"{frame}_{part}{c}" for frame in ("tb", "pm") for part in "pr" for c in "xyz"
)
# Relative misfit of the measured to the legs' relative rotations beyond which the data
# are not this machine's (a few per cent is nominal FK error and tracker noise).
HANDEYE_MISFIT_LIMIT = 0.15
# Relative rotations closer to pi than this have an ill-defined axis: not used.
_MAX_RELATIVE_ANGLE = 2.5  # [rad]


@dataclass(frozen=True, eq=False)
class Registration:
    """The frames of one campaign.

    Attributes:
        frames: base_in_tracker and marker_in_platform.
        status: how the iterations ended (calib.estimation.result.Status).
        iterations: Gauss-Newton steps.
        residual_rms: RMS leg residual at the solution [m].
        covariance: (12, 12) of the frame increments (calib.estimation.problem's parametrisation).
        whitened: (n, 6) whitened residuals at the solution.
    """

    frames: Frames
    status: Status
    iterations: int
    residual_rms: float
    covariance: Array
    whitened: Array


def _project_rotation(M: Array) -> Array:
    """The rotation nearest to M (3, 3) in the Frobenius norm."""
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt)) or 1.0
    out: Array = U @ np.diag([1.0, 1.0, d]) @ Vt
    return out


def _relative(p: Array, R: Array, i: Index, j: Index) -> tuple[Array, Array]:
    """T_i^-1 T_j for index arrays i, j: positions (k, 3), rotations (k, 3, 3)."""
    RiT = np.swapaxes(R[i], -1, -2)
    return np.einsum("kab,kb->ka", RiT, p[j] - p[i]), RiT @ R[j]


def relative_rotation_pairs(n: int) -> tuple[Index, Index]:
    """Index pairs (i, j): every pose against the first, and consecutive poses."""
    k = np.arange(n)
    i = np.concatenate([np.zeros(n - 1, dtype=np.intp), k[:-1]])
    j = np.concatenate([k[1:], k[1:]])
    return i, j


def handeye_rotation(R_t: Array, R_b: Array) -> tuple[Array, float, NDArray[np.bool_]]:
    """R_Y, the relative misfit and the pairs used, for measured (n, 3, 3) and FK rotations.

    The misfit is median |R_Y alpha - beta| / median |beta| over the pairs: a few per cent
    for data that fit (nominal FK errors), O(1) for orientations that are not rotations of
    the platform's (a wrong quaternion order). Raises IdentifiabilityError (no `source`:
    callers add it) when the relative rotations do not span two axes.
    """
    i, j = relative_rotation_pairs(R_t.shape[0])
    RA = np.swapaxes(R_t[i], -1, -2) @ R_t[j]
    RB = np.swapaxes(R_b[i], -1, -2) @ R_b[j]
    alpha, beta = matrix_to_rotvec(RA), matrix_to_rotvec(RB)
    use = (np.linalg.norm(alpha, axis=1) < _MAX_RELATIVE_ANGLE) & (
        np.linalg.norm(beta, axis=1) < _MAX_RELATIVE_ANGLE
    )
    H = beta[use].T @ alpha[use]
    s = np.linalg.svd(H, compute_uv=False) if use.any() else np.zeros(3)
    if not s[0] > 0 or s[1] < 1e-6 * s[0]:
        raise IdentifiabilityError(
            "the poses rotate about one axis only (or not at all); registering "
            "the tracker's frames needs rotations about at least two distinct axes"
        )
    R_Y = _project_rotation(H)
    misfit = np.linalg.norm(alpha[use] @ R_Y.T - beta[use], axis=1)
    scale = float(np.median(np.linalg.norm(beta[use], axis=1)))
    return R_Y, float(np.median(misfit)) / scale if scale > 0 else np.inf, use


def closed_form_frames(design: Design, measurements: Measurements, source: str) -> Frames:
    """The frames from the design's FK of the encoders and the measured poses (module doc)."""
    fk = forward_kinematics(design, measurements.encoders)
    return frames_from_kinematics(fk.positions, fk.rotations, fk.ok, measurements, source)


def frames_from_kinematics(
    p_fk: Array, R_fk: Array, ok: NDArray[np.bool_], measurements: Measurements, source: str
) -> Frames:
    """The frames from the platform poses (n, 3), (n, 3, 3) the nominal's FK of the
    encoders gives (`ok` (n,): where it converged) and the measured poses: hand-eye, then
    the averaged X (module doc). Any chain kind's FK."""
    # Exact copies of a row add no relative motion, only pairs of identical poses whose
    # zero rotations would make the misfit's median meaningless: each row counts once.
    rows = np.concatenate(
        [measurements.positions, measurements.quaternions, measurements.encoders], 1
    )
    first = np.sort(np.unique(rows, axis=0, return_index=True)[1])
    good = first[ok[first]]
    if good.size < 3:
        failed = first.size - good.size
        copies = len(measurements) - first.size
        raise IdentifiabilityError(
            f"{source}: registering the frames needs at least 3 distinct poses whose nominal "
            f"forward kinematics succeeds; {good.size} of the {len(measurements)} rows are"
            + (
                f", the other {copies} repeat them exactly (one pose measured again?)"
                if copies
                else ""
            )
            + (" (wrong encoder units or columns?)" if failed else "")
        )
    p_b, R_b = p_fk[good], R_fk[good]
    p_t, R_t = measurements.positions[good], measurements.rotations[good]
    try:
        R_Y, misfit, _ = handeye_rotation(R_t, R_b)
    except IdentifiabilityError as exc:
        raise IdentifiabilityError(f"{source}: {exc}") from None
    if misfit > HANDEYE_MISFIT_LIMIT:
        raise InputError(
            f"{source}: the measured relative rotations misfit those of the legs by "
            f"{misfit:.0%} (data that fit: a few per cent): swapped or mislabelled encoder "
            "columns, a wrong nominal design, or orientations that are not the target's?"
        )
    i, j = relative_rotation_pairs(good.size)
    tA, _ = _relative(p_t, R_t, i, j)
    tB, RB = _relative(p_b, R_b, i, j)
    lhs = (RB - np.eye(3)).reshape(-1, 3)
    rhs = (np.einsum("ab,kb->ka", R_Y, tA) - tB).reshape(-1)
    t_Y = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    Y = Transform(t_Y, R_Y)
    # X_j = T_tm,j Y^-1 T_bp,j^-1
    Yi = Y.inverse()
    R_X = R_t @ Yi.rotation @ np.swapaxes(R_b, -1, -2)
    p_tm_of_platform = np.einsum("kab,b->ka", R_t, Yi.position) + p_t
    t_X = p_tm_of_platform - np.einsum("kab,kb->ka", R_X, p_b)
    X = Transform(t_X.mean(axis=0), _project_rotation(R_X.sum(axis=0)))
    return Frames(X, Y)
