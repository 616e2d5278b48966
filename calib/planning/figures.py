"""What a pose set buys: parameter std and predicted pose std over validation poses.

For a pose set with reduced information `F = sum_j B_j^T B_j` (p, p) (calib.planning.information)
the parameter covariance is `Sigma_z = F^-1` and theta's is `U_theta Sigma_z U_theta^T`
(the gauge-fixed bound with frames). At a validation pose v with FK sensitivity
S_v = dx/dz (6, p), the predicted pose covariance is `S_v Sigma_z S_v^T`; its position
block's trace is the expected squared length of the position error, so

    position std at v    = sqrt(trace of the 3x3 position block)      [m]
    orientation std at v = sqrt(trace of the 3x3 orientation block)   [rad]

worst = the largest over the validation poses, rms = sqrt of the mean square. The
traces are Frobenius products <Sigma_z, S_pos^T S_pos>, so all validation poses and
many pose sets cost one matrix product.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.planning.information import Space

Array = NDArray[np.float64]
FIELDS: tuple[str, ...] = (
    "rms_parameter_std",
    "rms_scale_std",
    "worst_position_std",
    "rms_position_std",
    "worst_orientation_std",
    "rms_orientation_std",
)


@dataclass(frozen=True)
class PlanFigures:
    """The figures of one pose set (module docstring); inf where the set is singular.

    Attributes:
        rms_parameter_std: rms std of the length parameters (joints; offsets for 42, 48;
            a chain machine's a_i, b_i, rod and crank lengths) [m].
        rms_scale_std: rms std of the leg or drive scales s_i [-] (models 48, 60), else nan.
        worst_position_std: largest predicted position std over the validation poses [m].
        rms_position_std: rms predicted position std over the validation poses [m].
        worst_orientation_std: largest predicted orientation std [rad].
        rms_orientation_std: rms predicted orientation std [rad].
    """

    rms_parameter_std: float
    rms_scale_std: float
    worst_position_std: float
    rms_position_std: float
    worst_orientation_std: float
    rms_orientation_std: float

    def to_dict(self) -> dict[str, float | None]:
        """SI values; nan (no scales) and inf (singular) become None for JSON."""
        return {f: (v if math.isfinite(v := getattr(self, f)) else None) for f in FIELDS}


@dataclass(frozen=True, eq=False)
class Validation:
    """The validation poses' Gram matrices, flattened for Frobenius products.

    Attributes:
        position: (m, p*p) rows vec(S_pos^T S_pos) [m^2 per unit z^2].
        orientation: (m, p*p) rows vec(S_rot^T S_rot).
    """

    position: Array
    orientation: Array


def validation_grams(sensitivity: Array) -> Validation:
    """From FK sensitivities dx/dz (m, 6, p) of the validation poses."""
    m, _, p = sensitivity.shape
    Sp, Sr = sensitivity[:, :3], sensitivity[:, 3:]
    pos = np.swapaxes(Sp, 1, 2) @ Sp
    rot = np.swapaxes(Sr, 1, 2) @ Sr
    return Validation(pos.reshape(m, p * p), rot.reshape(m, p * p))


def covariances(information: Array) -> Array:
    """Sigma_z = F^-1 (s, p, p) of information matrices (s, p, p); inf where singular.

    A set whose information is not positive definite to round-off (Cholesky fails)
    has no finite bound.
    """
    s, p, _ = information.shape
    out = np.full((s, p, p), np.inf)
    try:
        L = np.linalg.cholesky(information)
        ok = np.all(np.isfinite(L), axis=(1, 2))
    except np.linalg.LinAlgError:
        L = np.zeros_like(information)
        ok = np.zeros(s, dtype=bool)
        for k in range(s):
            try:
                L[k] = np.linalg.cholesky(information[k])
                ok[k] = bool(np.all(np.isfinite(L[k])))
            except np.linalg.LinAlgError:
                pass
    if np.any(ok):
        Linv = np.linalg.solve(L[ok], np.broadcast_to(np.eye(p), (int(ok.sum()), p, p)))
        out[ok] = np.swapaxes(Linv, 1, 2) @ Linv
    return out


def set_information(blocks: Array, sets: NDArray[np.intp]) -> Array:
    """F (s, p, p) of pose sets given as candidate indices (s, K) into blocks (n, r, p)."""
    s, K = sets.shape
    _, r, p = blocks.shape
    rows = blocks[sets].reshape(s, r * K, p)
    out: Array = np.swapaxes(rows, 1, 2) @ rows
    return out


def figures_batch(space: Space, cov: Array, validation: Validation) -> Array:
    """(s, 6) figures in FIELDS order from covariances Sigma_z (s, p, p)."""
    s, p, _ = cov.shape
    Ut = space.theta_basis
    finite = np.all(np.isfinite(cov), axis=(1, 2))
    out = np.full((s, len(FIELDS)), np.inf)
    if not np.any(finite):
        return out
    C = cov[finite]
    var_theta = np.sum((Ut[None] @ C) * Ut[None], axis=2)  # diag(U_t C U_t^T) (s', model)
    lengths, scales = space.length_columns, space.scale_columns
    flat = C.reshape(C.shape[0], p * p)
    var_pos = np.maximum(flat @ validation.position.T, 0.0)  # (s', m) [m^2]
    var_rot = np.maximum(flat @ validation.orientation.T, 0.0)
    cols = [
        np.sqrt(np.mean(var_theta[:, lengths], axis=1)),
        np.sqrt(np.mean(var_theta[:, scales], axis=1)) if scales.size else np.full(len(C), np.nan),
        np.sqrt(var_pos.max(axis=1)),
        np.sqrt(var_pos.mean(axis=1)),
        np.sqrt(var_rot.max(axis=1)),
        np.sqrt(var_rot.mean(axis=1)),
    ]
    out[finite] = np.stack(cols, axis=1)
    if not scales.size:
        out[:, 1] = np.nan
    return out


def figures_of(row: Array) -> PlanFigures:
    """PlanFigures from one row (6,) of `figures_batch`."""
    return PlanFigures(*(float(v) for v in row))


@dataclass(frozen=True)
class RandomComparison:
    """Figures of random pose sets of one size from the same box, field by field.

    Attributes:
        sets: how many random sets.
        median: the median of each figure over the sets.
        best5: the 5th percentile of each figure (the luckiest 5 % of random sets).
    """

    sets: int
    median: PlanFigures
    best5: PlanFigures


def random_comparison(
    space: Space,
    blocks: Array,
    validation: Validation,
    size: int,
    sets: int,
    rng: np.random.Generator,
    chunk: int = 50,
) -> RandomComparison:
    """`sets` random `size`-subsets of the candidate blocks (n, r, p), each drawn by
    `rng.choice(n, size, replace=False)` in order, and their figures' median and 5th
    percentile (singular sets count as inf)."""
    n = blocks.shape[0]
    draws = np.stack([rng.choice(n, size, replace=False) for _ in range(sets)]).astype(np.intp)
    rows = []
    for start in range(0, sets, chunk):  # bounded memory: chunk * rK * p floats
        part = draws[start : start + chunk]
        rows.append(figures_batch(space, covariances(set_information(blocks, part)), validation))
    table = np.concatenate(rows)
    with np.errstate(invalid="ignore"):
        median = np.percentile(table, 50, axis=0)
        best5 = np.percentile(table, 5, axis=0)
    return RandomComparison(sets, figures_of(median), figures_of(best5))
