"""The tracker-frame gauge of any chain kind (DESIGN.md "Measuring frames", "Other
architectures"), after calib.estimation.gauge for UPS (whose chains it moves by
calib.estimation.gauge.design_in_gauge).

Moving the base frame by G (every base-side point b_i, every base-fixed direction: PUS
rail directions, RSS motor axes and crank references, and T_tb with them) or the platform
frame by H (every a_i and T_pm) changes no measurement (the RSS crank references are
fixed, not parameters: the moved cranks keep them and turn their offsets instead). The
gauge: the base frame in which
the b_i (rail origins, motor centres) best fit the nominal's, the platform frame likewise
for the a_i (Kabsch). Its conditions are linear in b_i and a_i, which are theta entries
0:3 (a_i) and 3:6 (b_i) of every chain's block for every kind.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.errors import DesignError
from calib.estimation.gauge import N_GAUGE, design_in_gauge, kabsch
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.chains.pus_design import PusDesign
from calib.mechanism.chains.rss_design import RssDesign, crank_basis
from calib.mechanism.design import N_LEGS, Design
from calib.mechanism.frames import Transform
from calib.mechanism.rotations import skew

Array = NDArray[np.float64]


def base_points(chains: ChainSet) -> Array:
    """The b_i (6, 3) [m] of a chain set (U-joint centres, rail origins, motor centres)."""
    d = chains.design
    if isinstance(d, Design):
        return d.base_joints
    if isinstance(d, PusDesign):
        return d.rail_origins
    if isinstance(d, RssDesign):
        return d.motor_centres
    raise DesignError(f"not a PUS or RSS design: {type(d).__name__}")


def crank_turn(u_moved: Array, axes: Array, references: Array) -> Array:
    """(6,) [rad]: the angle about the moved axes (6, 3) from the fixed references' u to
    the moved cranks' u (6, 3): what the crank offsets gain when the references stay."""
    u_fixed, v_fixed = crank_basis(axes, references)
    out: Array = np.arctan2(
        np.einsum("ik,ik->i", u_moved, v_fixed), np.einsum("ik,ik->i", u_moved, u_fixed)
    )
    return out


def chain_gauge_basis(nominal: ChainSet, n_extra: int, base: bool = True) -> Array:
    """U (P, P - 12): orthonormal steps (P = model + n_extra) that keep the twelve Kabsch
    conditions of the nominal's b_i and a_i at zero (rows: sum db, sum db x b_nom, the
    same for a); without `base` (the data fix the base frame) the six of the a_i only,
    U (P, P - 6)."""
    C = np.zeros((N_GAUGE, nominal.model + n_extra))
    b_nom, a_nom = base_points(nominal), nominal.platform_joints
    for i in range(N_LEGS):
        idx = nominal.chain_indices(i)
        # d(b x n) = db x n = -[n]x db
        C[0:3, idx[3:6]] = np.eye(3)
        C[3:6, idx[3:6]] = -skew(b_nom[i])
        C[6:9, idx[0:3]] = np.eye(3)
        C[9:12, idx[0:3]] = -skew(a_nom[i])
    if not base:
        C = C[6:]
    _, s, Vt = np.linalg.svd(C)
    rank = int(np.sum(s > 1e-12 * s[0]))
    out: Array = Vt[rank:].T
    return out


def chain_gauge_transforms(chains: ChainSet, nominal: ChainSet) -> tuple[Transform, Transform]:
    """(G, H): the base- and platform-frame changes that put `chains` in the gauge."""
    G = kabsch(base_points(chains), base_points(nominal))
    H = kabsch(chains.platform_joints, nominal.platform_joints)
    return G, H


def chains_in_gauge(chains: ChainSet, G: Transform, H: Transform) -> ChainSet:
    """The chains with the base frame changed by G and the platform frame by H."""
    d, R = chains.design, G.rotation
    if isinstance(d, Design):
        return chains_of(design_in_gauge(d, G, H), chains.model)
    a = H.apply(chains.platform_joints)
    if isinstance(d, PusDesign):
        moved: PusDesign | RssDesign = PusDesign(
            G.apply(d.rail_origins), d.rail_directions @ R.T, d.rod_lengths, a, d.scales,
            d.stroke,
        )  # fmt: skip
    elif isinstance(d, RssDesign):
        w = d.motor_axes @ R.T
        moved = RssDesign(
            G.apply(d.motor_centres), w, d.crank_references, d.crank_lengths,
            d.crank_offsets + crank_turn(d.crank_basis()[0] @ R.T, w, d.crank_references),
            d.rod_lengths, a, d.stroke,
        )  # fmt: skip
    else:
        raise DesignError(f"not a PUS or RSS design: {type(d).__name__}")
    return chains_of(moved, chains.model)
