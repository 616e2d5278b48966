"""The recording of a PUS or RSS run: the run's Recorder with a 3D scene of chains.

The table, configuration, iterations, residuals and validations are the Recorder's
(bench.recording.recorder); the scene draws, for the nominal, true and identified
chains (grey, green, orange as DESIGN_COLORS): the base-side joints at q = 0 (rail
origins, motor centres), each rail over its stroke (PUS) or each crank's circle (RSS),
and the true machine at home: its platform outline and its rods from the carriage or
crank tip to the platform joint. As the UPS scene does (Recorder.log_designs), arrows
nominal -> true (red) and true -> identified (orange), each magnified by its own 1-2-5
factor, move the base points b_i (rail origins, motor centres) and the platform joints
a_i; the axis arrows move the tip of each rail or motor axis drawn AXIS_LENGTH long.
Per pose (log_chain_poses, on the pose timeline): the rods, the platform outline and the
carriages (PUS) or cranks (RSS) of the machine at that pose. The residual chart
(log_chain_residuals) plots each chain's residual against its actuator, as the UPS one
does against the leg displacement. A run with planned calibration poses records through
ChainPlanRecorder: the plan's tab and criterion chart of bench.recording.plan, the
chains' rails or crank circles under the planned poses.
"""

from __future__ import annotations

import numpy as np
import rerun as rr
from numpy.typing import NDArray

from bench.recording.analysis import leg_residual_chart
from bench.recording.blueprint import LEG_RESIDUALS
from bench.recording.columns import leg_columns, pose_indexes, strip_array
from bench.recording.common import DESIGN_COLORS, LEG_COLORS, closed, magnification
from bench.recording.plan import PlanRecorder
from bench.recording.recorder import JOINT_ARROW_LENGTH, Recorder
from calib.mechanism.chains.fk import home_pose, mid_stroke
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.design import N_LEGS

Array = NDArray[np.float64]
_CIRCLE = 48  # segments of a crank circle
AXIS_LENGTH = 0.1  # [m] a rail or motor axis as drawn, from its base point
_HIDDEN_COLOR = (220, 30, 30)


def base_points(chains: ChainSet) -> Array:
    """b_i (6, 3) [m]: the rail origins (PUS) or the motor centres (RSS)."""
    if isinstance(chains, PusChains):
        return chains.design.rail_origins
    if isinstance(chains, RssChains):
        return chains.design.motor_centres
    raise TypeError(f"not a PUS or RSS chain set: {type(chains).__name__}")


def base_axes(chains: ChainSet) -> Array:
    """The unit rail directions (PUS) or motor axes (RSS) (6, 3)."""
    if isinstance(chains, PusChains):
        return chains.design.rail_directions
    if isinstance(chains, RssChains):
        return chains.design.motor_axes
    raise TypeError(f"not a PUS or RSS chain set: {type(chains).__name__}")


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
        self.layout.residual_part = "chain"
        self._log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        q0 = np.zeros((1, N_LEGS))
        home = home_pose(true)
        for name, c in chains.items():
            color = DESIGN_COLORS.get(name, (255, 255, 255))
            # Leg numbers once, at the nominal base joints; the rest on hover.
            numbers = name == "nominal"
            self._log(
                f"world/base/joints/{name}",
                rr.Points3D(c.base_side_joints(q0)[0], colors=[color],
                            labels=[f"{i + 1}" if numbers else f"chain {i + 1} ({name})"
                                    for i in range(N_LEGS)],
                            show_labels=numbers),
                static=True,
            )  # fmt: skip
            self._log(
                f"world/base/paths/{name}",
                rr.LineStrips3D(base_lines(c), colors=[color], radii=0.002),
                static=True,
            )
            self._log(
                f"world/platform/joints/{name}",
                rr.Points3D(c.platform_joints @ home[1].T + home[0], colors=[color],
                            labels=[f"a_{i + 1} ({name})" for i in range(N_LEGS)],
                            show_labels=False),
                static=True,
            )  # fmt: skip
        nominal, identified = chains.get("nominal"), chains.get("identified")
        if nominal is not None:
            self.layout.hidden_factor = self._chain_arrows(
                nominal, true, home, "errors", "nominal->true", _HIDDEN_COLOR
            )
        if identified is not None:
            self.layout.remaining_factor = self._chain_arrows(
                true, identified, home, "errors_remaining", "true->identified",
                DESIGN_COLORS["identified"],
            )  # fmt: skip
        arrows = [
            f"x{f:g} {what}"
            for f, what in ((self.layout.hidden_factor, "nominal→true (red)"),
                            (self.layout.remaining_factor, "true→identified"))
            if f is not None
        ]  # fmt: skip
        self.layout.scene_title = (
            f"bench [m]: {true.architecture} nominal grey, true green, identified orange"
            + ("; arrows " + ", ".join(arrows) if arrows else "")
        )
        p, R = home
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

    def _chain_arrows(
        self,
        start: ChainSet,
        end: ChainSet,
        home: tuple[Array, Array],
        entity: str,
        what: str,
        color: tuple[int, int, int],
    ) -> float:
        """Arrows start -> end of b_i (world/base/<entity>/joints), of a_i with the platform
        at `home` (p (3,) [m], R (3, 3); world/platform/<entity>/joints) and of each axis tip
        (world/base/<entity>/axes), one 1-2-5 factor drawing the largest at most
        JOINT_ARROW_LENGTH long; returns it."""
        b0 = base_points(start)
        tips = b0 + AXIS_LENGTH * base_axes(start)
        moves = {
            "world/base": base_points(end) - b0,
            "axes": AXIS_LENGTH * (base_axes(end) - base_axes(start)),
            "world/platform": end.platform_joints - start.platform_joints,
        }
        factor = magnification(
            np.concatenate(list(moves.values())), JOINT_ARROW_LENGTH, (1.0, 2.0, 5.0)
        )
        p, R = home
        a0 = start.platform_joints @ R.T + p
        for path, origin, delta, kind in (
            (f"world/base/{entity}/joints", b0, moves["world/base"], "b_i"),
            (f"world/base/{entity}/axes", tips, moves["axes"], "axis tip"),
            (f"world/platform/{entity}/joints", a0, moves["world/platform"] @ R.T, "a_i"),
        ):
            self._log(
                path,
                rr.Arrows3D(
                    origins=origin, vectors=factor * delta, colors=[color], radii=0.0025,
                    labels=[f"{kind} error {what} x{factor:g}, chain {i + 1}"
                            for i in range(N_LEGS)],
                    show_labels=False,
                ),
                static=True,
            )  # fmt: skip
        return factor

    def log_chain_poses(
        self, first_index: int, chains: ChainSet, p: Array, R: Array, q: Array
    ) -> None:
        """Per pose k (pose index first_index + k) of `chains` at p (n, 3) [m], R (n, 3, 3),
        actuators q (n, 6) [m or rad]: the rods from the base-side joint to the platform
        joint (world/legs), the platform outline (world/platform_at_pose) and the
        carriages as points (world/carriages, PUS) or the cranks from the motor centre to
        the tip (world/cranks, RSS)."""
        n = p.shape[0]
        if n == 0:
            return
        tops = np.einsum("nij,kj->nki", R, chains.platform_joints) + p[:, None, :]
        feet = chains.base_side_joints(q)  # (n, 6, 3)
        indexes = pose_indexes(first_index, n, None)
        rods = np.stack([feet, tops], axis=2)
        labels = [f"rod {i + 1}" for i in range(N_LEGS)]
        self._columns("world/legs", indexes, leg_columns(rods, LEG_COLORS, labels), n)
        outline = np.concatenate([tops, tops[:, :1]], axis=1)  # (n, 7, 3) closed
        self._log("world/platform_at_pose", rr.LineStrips3D.from_fields(
            colors=[(40, 90, 200)], radii=0.002), static=True)  # fmt: skip
        self._columns(
            "world/platform_at_pose", indexes,
            rr.LineStrips3D.columns(strips=strip_array(outline)), n,
        )  # fmt: skip
        if isinstance(chains, RssChains):
            cranks = np.stack([np.broadcast_to(chains.design.motor_centres, feet.shape), feet], 2)
            self._columns("world/cranks", indexes, leg_columns(cranks, LEG_COLORS, labels), n)
        else:
            self._log("world/carriages", rr.Points3D.from_fields(
                colors=[(230, 140, 30)], radii=rr.Radius.ui_points(5.0)), static=True)  # fmt: skip
            positions = rr.Points3D.columns(positions=feet.reshape(-1, 3))
            self._columns(
                "world/carriages", indexes, list(positions.partition(np.full(n, N_LEGS))), n
            )

    def log_chain_residuals(self, chains: ChainSet, q: Array, residuals: Array) -> None:
        """The static chart of the residuals (n, 6) [m] against the actuators q (n, 6)
        [m or rad] of the same poses, a fitted line per chain (a trend in q is an error
        the model does not hold)."""
        what = "carriage travel q [mm]" if isinstance(chains, PusChains) else "motor angle q [mrad]"
        caption = "lines: fit per chain; a slope is an error the model does not hold"
        chart = leg_residual_chart(q, residuals, against=(what, 1e3, caption), part="chain")
        self.log_chart(LEG_RESIDUALS, f"chain residual [µm] vs {what}", chart)


class ChainPlanRecorder(ChainRecorder, PlanRecorder):
    """A ChainRecorder with the plan's content (bench.recording.plan.PlanRecorder)."""
