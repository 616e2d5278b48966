"""Rank checks that turn an unidentifiable problem into an error naming the lost directions."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.errors import IdentifiabilityError

Array = NDArray[np.float64]

# Jacobian columns are dimensionless (unit vectors and rotations), so singular values
# compare directly: below 1e-10 of the largest, a direction is lost to round-off and
# any estimate along it would be noise amplified 1e10 times.
RANK_TOLERANCE = 1e-10


def describe_direction(vector: Array, names: tuple[str, ...]) -> str:
    """A null-space direction as a readable combination, e.g. 'a1x + b1x'."""
    v = vector / np.abs(vector).max()
    if v[np.argmax(np.abs(v))] < 0:
        v = -v
    terms = []
    for k in np.argsort(-np.abs(v)):
        c = v[k]
        if abs(c) < 0.05:
            break
        coef = "" if abs(abs(c) - 1) < 0.005 else f"{abs(c):.2f}*"
        terms.append(("- " if c < 0 else "+ ") + coef + names[k])
    text = " ".join(terms)
    return text[2:] if text.startswith("+ ") else "-" + text[2:]


def check_rank(J: Array, names: tuple[str, ...], where: str) -> Array:
    """Raise IdentifiabilityError if J (m, p) is rank deficient; return its singular values (p,)."""
    m, p = J.shape
    if m < p:
        raise IdentifiabilityError(
            f"{where}: {m} residuals cannot identify {p} parameters ({', '.join(names)}); "
            f"measure at least {p} distinct poses"
        )
    if not np.all(np.isfinite(J)):
        raise IdentifiabilityError(f"{where}: the residual Jacobian is zero or not finite")
    s: Array = np.asarray(np.linalg.svd(J, compute_uv=False), dtype=np.float64)  # no vectors yet
    if s[0] == 0:
        raise IdentifiabilityError(f"{where}: the residual Jacobian is zero or not finite")
    lost = np.flatnonzero(s < RANK_TOLERANCE * s[0])
    if lost.size:
        _, s, Vt = np.linalg.svd(J, full_matrices=False)
        dirs = "; ".join(describe_direction(Vt[k], names) for k in lost)
        raise IdentifiabilityError(
            f"{where}: {lost.size} unidentifiable parameter direction(s): {dirs} "
            "(the poses do not vary enough: translation-only, too few distinct or "
            "duplicated poses cannot separate these)"
        )
    return s
