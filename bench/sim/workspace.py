"""Workspace around home, and a sampler of poses whose nominal legs stay inside the stroke."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.errors import InputError, WorkspaceError
from calib.files.fields import require_nonnegative, require_positive_int
from calib.mechanism.design import Design
from calib.mechanism.fk import home_pose
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import matrix_to_quat, rotvec_to_matrix
from calib.planning.candidates import MAX_BOX_ROTATION

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Workspace:
    """Uniform box of poses around home.

    Attributes:
        translation: half-range of each of x, y, z about home [m].
        rotation: half-range of each rotation-vector component about home [rad] (base axes).
        margin: legs must stay this far inside the stroke [m].
        max_draws: rejection-sampling budget per requested pose.
    """

    translation: float = 0.05
    rotation: float = 0.1
    margin: float = 0.005
    max_draws: int = 100

    def __post_init__(self) -> None:
        for name in ("translation", "rotation", "margin"):
            require_nonnegative("Workspace", name, getattr(self, name))
        if self.rotation >= MAX_BOX_ROTATION:  # as calib plan's box: one rotation per vector
            raise InputError(
                f"Workspace.rotation: must be below {MAX_BOX_ROTATION:.4f} rad (pi/sqrt(3)), "
                f"got {self.rotation!r}"
            )
        require_positive_int("Workspace", "max_draws", self.max_draws)

    def sample(self, design: Design, n: int, rng: np.random.Generator) -> tuple[Array, Array]:
        """n poses: positions (n, 3) [m] and wxyz quaternions (n, 4), nominal legs in stroke.

        Draws in batches of n and keeps the first n accepted, so the result depends only
        on the rng state.
        """
        if n < 1:
            raise InputError(f"Workspace.sample: n must be >= 1, got {n}")
        p_home, R_home = home_pose(design)
        lo, hi = (-np.inf, np.inf) if design.stroke is None else design.stroke
        kept_p: list[Array] = []
        kept_R: list[Array] = []
        count = 0
        for _ in range(self.max_draws):
            dp = rng.uniform(-self.translation, self.translation, (n, 3))
            dphi = rng.uniform(-self.rotation, self.rotation, (n, 3))
            p = p_home[None] + dp
            R = rotvec_to_matrix(dphi) @ R_home[None]
            q = inverse_kinematics(design, p, R)
            ok = np.all((q >= lo + self.margin) & (q <= hi - self.margin), axis=1)
            kept_p.append(p[ok])
            kept_R.append(R[ok])
            count += int(ok.sum())
            if count >= n:
                break
        if count < n:
            raise WorkspaceError(
                f"workspace: only {count} of {n} poses fit the stroke with margin "
                f"{self.margin} m after {self.max_draws} batches; shrink the workspace"
            )
        positions = np.concatenate(kept_p)[:n]
        quats = matrix_to_quat(np.concatenate(kept_R)[:n])
        return positions, quats
