"""Observability indices of a pose set and its weakest parameter directions.

The indices are functions of the singular values s_1 >= ... >= s_m of the identification
Jacobian; here it is the whitened one (noise-weighted, L_j^-1 dr_j/dx stacked to (6n, m)
for a pose tracker, (3kn, m) for k point targets; gauge-fixed with frames or targets:
calib.planning.information), so that `s_i^-2` are the
eigenvalues of the Cramer-Rao bound and the indices compare pose sets at the noise
planned for. Units: 1/m for the joint and offset columns (leg scales: 1/1). n is the
number of poses.

    O1 = (s_1 s_2 ... s_m)^(1/m) / sqrt(n)   Borm and Menq 1991, Int. J. Robotics Research
                                             10(1):51-63 (the volume of the confidence
                                             ellipsoid per pose: D-optimality)
    O2 = s_m / s_1                           Driels and Pathre 1990, J. Robotic Systems
                                             7(2):197-223 (the inverse condition number)
    O3 = s_m                                 Nahvi, Hollerbach and Hayward 1994, Proc. IEEE
                                             ICRA, "Calibration of a parallel robot using
                                             multiple kinematic closed loops" (the longest
                                             axis of the ellipsoid: E-optimality)
    O4 = s_m^2 / s_1                         Nahvi and Hollerbach 1996, Proc. IEEE ICRA,
                                             "The noise amplification index for optimal
                                             pose selection in robot calibration"
    O5 = 1 / (1/s_1^2 + ... + 1/s_m^2)       Sun and Hollerbach 2008, Proc. IEEE ICRA,
                                             "Observability index selection for robot
                                             calibration" (1 / trace of the bound:
                                             A-optimality)

Larger is better for all five. The weakest directions are the eigenvectors of the bound
of theta with the largest eigenvalues: the parameter combinations the poses determine
worst, named like `a3z - b3z` (calib.statistics.rank.describe_direction), with their std.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.statistics.rank import describe_direction

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ObservabilityIndices:
    """O1-O5 and the condition number of one whitened Jacobian (module docstring).

    Attributes:
        poses: n, the number of poses. rows: the Jacobian's rows (6n, or 3kn for points).
        parameters: m, the number of (gauge-fixed) coordinates.
        o1, o2, o3, o4, o5: the indices [1/m, -, 1/m, 1/m, 1/m^2].
        condition_number: s_1 / s_m.
        smallest: s_m [1/m]. largest: s_1 [1/m].
    """

    poses: int
    rows: int
    parameters: int
    o1: float
    o2: float
    o3: float
    o4: float
    o5: float
    condition_number: float
    smallest: float
    largest: float

    def to_dict(self) -> dict[str, float]:
        return {
            "O1": self.o1,
            "O2": self.o2,
            "O3": self.o3,
            "O4": self.o4,
            "O5": self.o5,
            "condition_number": self.condition_number,
        }


def observability(whitened: Array, poses: int) -> ObservabilityIndices:
    """The indices of a whitened Jacobian (rows, m) of `poses` poses (full column rank)."""
    s = np.linalg.svd(whitened, compute_uv=False)
    m = s.size
    smin, smax = float(s[-1]), float(s[0])
    # The geometric mean through logs: the product of 36 values ~1e6 overflows nothing,
    # but of 48 values 1e8 would.
    o1 = math.exp(float(np.mean(np.log(s)))) / math.sqrt(poses) if smin > 0 else 0.0
    o5 = 1.0 / float(np.sum(1.0 / s**2)) if smin > 0 else 0.0
    return ObservabilityIndices(
        poses=poses,
        rows=int(whitened.shape[0]),
        parameters=m,
        o1=o1,
        o2=smin / smax,
        o3=smin,
        o4=smin**2 / smax,
        o5=o5,
        condition_number=smax / smin if smin > 0 else math.inf,
        smallest=smin,
        largest=smax,
    )


@dataclass(frozen=True, eq=False)
class WeakDirection:
    """A parameter combination the poses determine poorly.

    Attributes:
        description: e.g. 'a3z - 0.52*b3z' (terms below 5 % of the largest dropped).
        std: the std of v^T theta for the unit vector v [SI, m for joints].
        vector: (model,) the unit vector v.
    """

    description: str
    std: float
    vector: Array


def weakest_directions(
    covariance: Array, names: tuple[str, ...], count: int = 3
) -> tuple[WeakDirection, ...]:
    """The `count` directions of largest std of a theta covariance (model, model) [SI^2]."""
    values, vectors = np.linalg.eigh(covariance)
    order = np.argsort(values)[::-1][:count]
    out = []
    for k in order:
        v = vectors[:, k]
        out.append(
            WeakDirection(describe_direction(v, names), math.sqrt(max(values[k], 0.0)), v.copy())
        )
    return tuple(out)
