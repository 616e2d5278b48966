"""The gauge of identification in the tracker's frame (DESIGN.md "Measuring frames").

With `base_in_tracker` and `marker_in_platform` free, moving the base frame (all b_i and
T_tb with it) or the platform frame (all a_i and T_pm with it) changes no measurement:
twelve directions are not observable. Convention: the identified base frame is the one
in which the identified b_i best fit the nominal b_i (rigid least squares, equal weights:
Kabsch), the platform frame likewise for a_i. The optimality conditions of that fit are

    sum_i b_i = sum_i b_i,nom        sum_i b_i x b_i,nom = 0          (and the same for a_i)

which are *linear* in the b_i: the gauge-fixed parameters form an affine subspace, and
`constraint_matrix` gives the twelve rows that a parameter step must keep at zero.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.mechanism.design import Design, Model, check_model
from calib.mechanism.frames import Frames, Transform
from calib.mechanism.rotations import skew

Array = NDArray[np.float64]
N_GAUGE = 12


def kabsch(points: Array, reference: Array) -> Transform:
    """The rigid T minimising sum_i |T(points_i) - reference_i|^2, for (k, 3) point sets."""
    cp, cr = points.mean(axis=0), reference.mean(axis=0)
    H = (points - cp).T @ (reference - cr)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return Transform(cr - R @ cp, R)


def gauge_transforms(design: Design, nominal: Design) -> tuple[Transform, Transform]:
    """(G, H): the base-frame and platform-frame changes that put `design` in the gauge.

    x_base,new = G x_base,old and x_platform,new = H x_platform,old.
    """
    G = kabsch(design.base_joints, nominal.base_joints)
    H = kabsch(design.platform_joints, nominal.platform_joints)
    return G, H


def design_in_gauge(design: Design, G: Transform, H: Transform) -> Design:
    """The design with its base frame changed by G and its platform frame by H."""
    return Design(
        G.apply(design.base_joints),
        H.apply(design.platform_joints),
        design.leg_offsets,
        design.stroke,
        design.leg_scales,
    )


def frames_in_gauge(frames: Frames, G: Transform, H: Transform) -> Frames:
    """The measuring frames after the base frame changed by G and the platform frame by H.

    T_tb' = T_tb G^-1 and T_pm' = H T_pm, so T_tb' (G T_bp H^-1) T_pm' = T_tb T_bp T_pm.
    """
    return Frames(frames.base_in_tracker.compose(G.inverse()), H.compose(frames.marker_in_platform))


def poses_in_gauge(p_bp: Array, R_bp: Array, G: Transform, H: Transform) -> tuple[Array, Array]:
    """Platform poses (n, 3), (n, 3, 3) after the frame changes: T_bp' = G T_bp H^-1."""
    Hi = H.inverse()
    R = G.rotation @ R_bp @ Hi.rotation
    p = (R_bp @ Hi.position + p_bp) @ G.rotation.T + G.position
    return p, R


def to_gauge(design: Design, nominal: Design) -> tuple[Design, Transform, Transform]:
    """`design` in the gauge of `nominal`, and the (G, H) that took it there."""
    G, H = gauge_transforms(design, nominal)
    return design_in_gauge(design, G, H), G, H


def constraint_matrix(nominal: Design, model: Model, n_extra: int = 0, base: bool = True) -> Array:
    """C (12 | 6, model + n_extra): the linearised gauge conditions, C @ step = 0.

    Rows: sum of the b steps (3), sum of b_step x b_nom (3), then the same for a.
    Columns beyond the model (frames, targets) are unconstrained. `base=False` keeps only
    the platform rows (a point tracker measuring in the base frame: the base frame is
    then fixed by the measurements).
    """
    check_model(model)
    C = np.zeros((N_GAUGE, model + n_extra))
    for i in range(6):
        a_cols = slice(6 * i, 6 * i + 3)
        b_cols = slice(6 * i + 3, 6 * i + 6)
        # d(b x n) = db x n = -[n]x db
        C[0:3, b_cols] = np.eye(3)
        C[3:6, b_cols] = -skew(nominal.base_joints[i])
        C[6:9, a_cols] = np.eye(3)
        C[9:12, a_cols] = -skew(nominal.platform_joints[i])
    return C if base else C[6:]


def allowed_directions(nominal: Design, model: Model, n_extra: int = 0, base: bool = True) -> Array:
    """U (P, P - 12 | P - 6): orthonormal basis of the null space of C (P = model + n_extra)."""
    C = constraint_matrix(nominal, model, n_extra, base)
    _, s, Vt = np.linalg.svd(C)
    rank = int(np.sum(s > 1e-12 * s[0]))
    out: Array = Vt[rank:].T
    return out
