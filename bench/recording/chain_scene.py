"""The recording of a PUS or RSS run: the run's Recorder with a 3D scene of chains.

The table, configuration, iterations, residuals and validations are the Recorder's
(bench.recording.recorder); the scene draws, for the nominal, true and identified
chains (grey, green, orange as DESIGN_COLORS): the base-side joints at q = 0 (rail
origins, motor centres), each rail over its stroke (PUS) or each crank's circle (RSS),
and the true machine at home: its platform outline and its rods from the carriage or
crank tip to the platform joint.
"""

from __future__ import annotations

import numpy as np
import rerun as rr
from numpy.typing import NDArray

from bench.recording.common import DESIGN_COLORS, closed
from bench.recording.recorder import Recorder
from calib.mechanism.chains.fk import home_pose, mid_stroke
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.design import N_LEGS

Array = NDArray[np.float64]
_CIRCLE = 48  # segments of a crank circle


def base_lines(chains: ChainSet) -> list[Array]:
    """Per chain the base-side joint's path [m] (k, 3): the rail over the stroke (PUS,
    +-0.1 m without one) or the crank tip's circle (RSS)."""
    if isinstance(chains, PusChains):
        lo, hi = chains.stroke or (-0.1, 0.1)
        q = np.stack([np.full(N_LEGS, lo), np.full(N_LEGS, hi)])
        ends = chains.base_side_joints(q)  # (2, 6, 3)
        return [ends[:, i] for i in range(N_LEGS)]
    if isinstance(chains, RssChains):
        angles = np.linspace(-np.pi, np.pi, _CIRCLE + 1)
        tips = chains.base_side_joints(np.repeat(angles[:, None], N_LEGS, axis=1))
        return [tips[:, i] for i in range(N_LEGS)]
    raise TypeError(f"not a PUS or RSS chain set: {type(chains).__name__}")


class ChainRecorder(Recorder):
    """A Recorder whose scene is a PUS or RSS machine (log_chains)."""

    def log_chains(self, chains: dict[str, ChainSet]) -> None:
        """Static scene of `chains` ("nominal", "true", "identified"; module docstring)."""
        true = chains["true"]
        self.layout.scene = True
        self.layout.scene_title = (
            f"bench [m]: {true.architecture} nominal grey, true green, identified orange; "
            f"the true machine at home"
        )
        self._log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        q0 = np.zeros((1, N_LEGS))
        for name, c in chains.items():
            color = DESIGN_COLORS.get(name, (255, 255, 255))
            self._log(
                f"world/base/joints/{name}",
                rr.Points3D(c.base_side_joints(q0)[0], colors=[color],
                            labels=[f"leg {i + 1} ({name})" for i in range(N_LEGS)]),
                static=True,
            )  # fmt: skip
            self._log(
                f"world/base/paths/{name}",
                rr.LineStrips3D(base_lines(c), colors=[color], radii=0.002),
                static=True,
            )
        p, R = home_pose(true)
        joints = true.platform_joints @ R.T + p
        q = true.inverse_kinematics(p[None], R[None], strict=False)
        q = np.where(np.isfinite(q), q, mid_stroke(true))
        feet = true.base_side_joints(q)[0]
        self._log(
            "world/platform/outline",
            rr.LineStrips3D([closed(joints)], colors=[(40, 90, 200)], radii=0.003),
            static=True,
        )
        self._log(
            "world/rods",
            rr.LineStrips3D(np.stack([feet, joints], axis=1), colors=[(150, 150, 150)],
                            radii=0.003),
            static=True,
        )  # fmt: skip
        self.layout.look_at = p
