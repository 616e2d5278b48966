"""Rank checks that turn an unidentifiable problem into an error naming the lost directions,
and the covariance of what the data determine (one function for every instrument)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.errors import IdentifiabilityError
from calib.statistics.whiten import inverse_from_triangle, triangular_factor

Array = NDArray[np.float64]

# Jacobian columns are dimensionless (unit vectors and rotations), so singular values
# compare directly: below 1e-10 of the largest, a direction is lost to round-off and
# any estimate along it would be noise amplified 1e10 times.
RANK_TOLERANCE = 1e-10


def describe_direction(vector: Array, names: tuple[str, ...], most: int = 6) -> str:
    """A parameter direction as a readable combination, e.g. 'a1x + b1x'.

    Terms below 5% of the largest are dropped; beyond the `most` largest, '+ ...' says so.
    """
    v = vector / np.abs(vector).max()
    if v[np.argmax(np.abs(v))] < 0:
        v = -v
    order = [k for k in np.argsort(-np.abs(v), kind="stable") if abs(v[k]) >= 0.05]
    terms = []
    for k in order[:most]:
        c = v[k]
        coef = "" if abs(abs(c) - 1) < 0.005 else f"{abs(c):.2f}*"
        terms.append(("- " if c < 0 else "+ ") + coef + names[k])
    if len(order) > most:
        terms.append("+ ...")
    text = " ".join(terms)
    return text[2:] if text.startswith("+ ") else "-" + text[2:]


def check_rank(J: Array, names: tuple[str, ...], where: str, basis: Array | None = None) -> Array:
    """Raise IdentifiabilityError if J (m, p) is rank deficient; return its singular values (p,).

    With `basis` (P, p), J is a Jacobian restricted to the directions `basis` spans (the
    gauge-fixed ones) and lost directions are named in the P original `names`.
    """
    _check_rows(J, where)
    return _full_rank_singular_values(J, names, where, basis)


def _check_rows(J: Array, where: str) -> None:
    """IdentifiabilityError when J (m, p) has fewer rows than columns or is not finite."""
    m, p = J.shape
    if m < p:
        raise IdentifiabilityError(
            f"{where}: {m} residuals cannot identify {p} parameters; measure more distinct poses"
        )
    if not np.all(np.isfinite(J)):
        raise IdentifiabilityError(f"{where}: the residual Jacobian is zero or not finite")


def _full_rank_singular_values(
    J: Array, names: tuple[str, ...], where: str, basis: Array | None
) -> Array:
    """check_rank's test of a finite J (m >= p) or of its triangular factor R (p, p), whose
    singular values and right singular vectors are J's."""
    s: Array = np.asarray(np.linalg.svd(J, compute_uv=False), dtype=np.float64)  # no vectors yet
    if s[0] == 0:
        raise IdentifiabilityError(f"{where}: the residual Jacobian is zero or not finite")
    lost = np.flatnonzero(s < RANK_TOLERANCE * s[0])
    if lost.size:
        _, s, Vt = np.linalg.svd(J, full_matrices=False)
        vectors = Vt if basis is None else (basis @ Vt.T).T
        dirs = "; ".join(describe_direction(vectors[k], names) for k in lost)
        raise IdentifiabilityError(
            f"{where}: {lost.size} unidentifiable parameter direction(s): {dirs} "
            "(the poses do not vary enough: translation-only, too few distinct or "
            "duplicated poses cannot separate these)"
        )
    return s


def gauge_fixed_covariance(
    W: Array, names: tuple[str, ...], where: str, basis: Array | None = None
) -> tuple[Array, Array]:
    """The covariance (P, P) of the unknowns from a stacked whitened Jacobian W (N, P), and
    the singular values of W (W U with a basis).

    Whatever the instrument (pose residuals, reflector points): `(W^T W)^-1`, or with
    `basis` U (P, p) of the steps the gauge allows `U (U^T W^T W U)^-1 U^T`, the bound of
    the gauge-fixed unknowns. IdentifiabilityError (check_rank) names lost directions.
    One QR gives both: the singular values are those of its triangle (p, p).
    """
    A = W if basis is None else W @ basis
    _check_rows(A, where)
    R = triangular_factor(A)
    s = _full_rank_singular_values(R, names, where, basis)
    cov = inverse_from_triangle(R)
    return (cov if basis is None else basis @ cov @ basis.T), s


# The identification linearises the kinematics about the estimate; the Jacobian changes
# by O(1) when a joint moves by O(platform radius). A direction whose standard deviation
# exceeds this fraction of the platform radius is outside the range where the linear
# error model (and its std) holds: the poses do not determine it at this noise. Good
# calibration sets sit far below (60 poses, +-0.1 rad, 100 um tracker: 2% of the radius);
# translation-only poses with tracker jitter sit far above (> 100 radii).
DETERMINED_FRACTION = 0.1


def check_determined(covariance: Array, names: tuple[str, ...], scale: float, where: str) -> None:
    """Raise IdentifiabilityError if some direction's std exceeds DETERMINED_FRACTION * scale.

    Args:
        covariance: (p, p) parameter covariance [m^2] (e.g. the Cramer-Rao bound).
        names: the p parameter names.
        scale: the machine's size [m] (the platform radius).
        where: what the message names (file or data set).
    """
    weak = undetermined(covariance, names, scale)
    if weak is not None:
        raise IdentifiabilityError(
            f"{where}: {weak}: use poses with more varied rotations, more poses or a better tracker"
        )


def undetermined(covariance: Array, names: tuple[str, ...], scale: float) -> str | None:
    """What check_determined refuses (how many directions, the weakest and its std), or None.

    Args as check_determined's.
    """
    values, vectors = np.linalg.eigh(covariance)
    limit = DETERMINED_FRACTION * scale
    weak = np.flatnonzero(np.sqrt(np.maximum(values, 0.0)) > limit)
    if not weak.size:
        return None
    worst = int(np.argmax(values))
    return (
        f"{weak.size} parameter direction(s) are not determined at this noise; "
        f"the weakest, {describe_direction(vectors[:, worst], names)}, only to "
        f"+-{np.sqrt(values[worst]) * 1e3:.3g} mm (limit {limit * 1e3:.3g} mm, "
        f"{DETERMINED_FRACTION:.0%} of the platform radius)"
    )
