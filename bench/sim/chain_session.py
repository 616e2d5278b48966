"""A measurement session on a PUS or RSS machine: bench.sim.session's, another model.

The simulation, the ramped commands, the settle criterion and the sensors are
bench.sim.session.Session's; this subclass builds the machine's model
(mjcf.chain_builder), commands the nominal chains' inverse kinematics, checks the stroke
in the actuator's unit (m or rad) and checks each settled pose against the forward
kinematics of the true chains (calib.mechanism.chains.fk). The tracker reads what
MuJoCo's frame sensors report, as on a UPS machine: the platform frame in the base frame,
or the target frame in the tracker frame, and a point tracker's reflectors.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bench.sim.chain_real import ChainPlatform
from bench.sim.session import BATCH, Session, SettleCriterion
from bench.sim.settled import COMMAND_STEP, check_commands
from calib.files.fields import require_positive_int
from calib.mechanism.chains.fk import forward_kinematics, home_pose
from calib.mechanism.chains.interface import check_stroke
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.fk import FKResult
from calib.mechanism.rotations import quat_to_matrix
from mjcf.chain_builder import build_chain_model
from mjcf.options import ModelOptions

Array = NDArray[np.float64]


def default_criterion(platform: ChainPlatform) -> SettleCriterion:
    """SettleCriterion's defaults; an RSS motor's command ramps by COMMAND_STEP [m] over
    its longest crank [rad] per step, so the crank tips move as fast as UPS slides do."""
    if isinstance(platform.true, RssChains):
        return SettleCriterion(
            command_step=COMMAND_STEP / float(platform.true.design.crank_lengths.max())
        )
    return SettleCriterion()


class ChainSession(Session):
    """Drives one PUS or RSS machine (see bench.sim.session.Session for the arguments)."""

    def __init__(
        self,
        platform: ChainPlatform,
        options: ModelOptions | None = None,
        criterion: SettleCriterion | None = None,
        threads: int = 2,
        batch: int = BATCH,
    ) -> None:
        require_positive_int("ChainSession", "threads", threads)
        require_positive_int("ChainSession", "batch", batch)
        self.chain_platform = platform
        self.options = ModelOptions() if options is None else options
        self.criterion = default_criterion(platform) if criterion is None else criterion
        self.batch = batch
        self.unit = "rad" if isinstance(platform.true, RssChains) else "m"
        targets = None if platform.targets is None else platform.targets.true
        model = build_chain_model(platform.true, self.options, platform.frames, targets)
        self.models = [model]
        self._start(model, 0 if targets is None else targets.shape[0], threads)
        self._true_home = home_pose(platform.true)

    def nominal_commands(self, positions: ArrayLike, quaternions: ArrayLike) -> Array:
        """Actuator commands (n, 6) [m or rad]: the nominal chains' IK of target poses."""
        p = np.atleast_2d(np.asarray(positions, dtype=float))
        R = quat_to_matrix(np.atleast_2d(np.asarray(quaternions, dtype=float)))
        return self.chain_platform.nominal.inverse_kinematics(p, R)

    def check_commands(self, commands: ArrayLike, first: int = 0) -> Array:
        """Commands as (n, 6); WorkspaceError naming pose and leg outside the true stroke."""
        c = check_commands(commands, None, first)
        check_stroke(self.chain_platform.true, c, self.unit)
        return c

    def _true_poses(self, cmd: Array) -> FKResult:
        """The true chains' forward kinematics of commands (m, 6), from the true home."""
        return forward_kinematics(self.chain_platform.true, cmd, *self._true_home)

    @property
    def frame(self) -> str:
        """The frame the tracker measures in: "tracker" (its own) or "base"."""
        return "base" if self.chain_platform.frames is None else "tracker"
