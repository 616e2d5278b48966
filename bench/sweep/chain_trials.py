"""The trials and the bound of a PUS or RSS sweep (bench.sweep.trials runs the loop).

Each trial's pose data (bench.sweep.noisy.noisy_poses) are identified as `calib identify
--model M` does (calib.estimation.chain_procedure, the given noise), by GLS and, in the
base frame, the paper's per-chain method. The parameter error is theta of the identified
chains in the chart centred at the true chains' (unit vectors: tangent coordinates [rad]),
in the identification's gauge, minus the truth's, whose own chart coordinates are zero:
to first order the error in the coordinates both the reported covariance and the bound
use. Validation: the identified chains' FK of the validation poses' true actuators
against the true poses in the gauge (Newton from the chains' home).

The bound: the one core's gauge-fixed covariance of the chain observation model
(calib.estimation.chain_model) on the scene's noise-free data at the truth in the gauge
(calib.statistics.fisher.gauge_fixed_bound). The paper's method's own theory, the
least-squares sandwich `(J^T J)^-1 (sum_j J_j^T C_j J_j) (J^T J)^-1` at the truth (its
per-chain problems are one unweighted problem with a block-diagonal normal matrix), in
the base frame only, where it runs.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from bench.sim.chain_parameters import as_chains, in_chart
from bench.sweep.chain_scene import ChainScene
from bench.sweep.config import SweepConfig
from bench.sweep.noisy import noisy_poses
from calib.estimation.chain_model import ChainEstimate, ChainObservations
from calib.estimation.chain_procedure import identify_chain_measurements
from calib.estimation.noise_source import NoiseChoice
from calib.estimation.result import IdentificationResult
from calib.mechanism.chains.fk import forward_kinematics
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.fk import FKResult
from calib.mechanism.rotations import pose_error
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.statistics.fisher import gauge_fixed_bound

Array = NDArray[np.float64]
_SOURCE = "the trial's measurements"


class ChainTrials:
    """The TrialModel (bench.sweep.trials) of a chain scene."""

    def __init__(self, config: SweepConfig, scene: ChainScene) -> None:
        self.config, self.scene = config, scene
        true, _ = scene.truth_in_gauge()
        self.true = as_chains(true)
        self.val = scene.poses_in_gauge(scene.val_positions, scene.val_rotations)

    def identifiers(
        self, level: int, rng: np.random.Generator
    ) -> dict[str, Callable[[], IdentificationResult]]:
        config = self.config
        m = noisy_poses(config, level, self.scene, rng)
        choice = NoiseChoice(config.noise(level), "the sweep's noise level")
        design = self.scene.nominal.design

        def run(method: str) -> Callable[[], IdentificationResult]:
            return lambda: identify_chain_measurements(
                design, m, config.model, method, choice, _SOURCE, config.frame
            )

        return {name: run(name) for name in config.estimators}

    def error(self, result: IdentificationResult) -> Array:
        found = chains_of(result.design, self.config.model)
        return in_chart(found, self.true) - self.true.to_theta()

    def validation(self, result: IdentificationResult) -> tuple[FKResult, Array, Array]:
        # From the identified chains' home, not from the true poses: noise-free, the true
        # pose is within the tolerance and would come back unchanged, an error of exactly
        # 0 instead of the model's own.
        fk = forward_kinematics(
            chains_of(result.design, self.config.model), self.scene.val_encoders
        )
        return fk, *self.val


def nominal_validation(scene: ChainScene) -> tuple[float, float]:
    """Mean squared pose error [m^2, rad^2] of the nominal chains on the validation poses
    (FK of the true actuators against the true poses in the gauge): before calibration."""
    p, R = scene.poses_in_gauge(scene.val_positions, scene.val_rotations)
    fk = forward_kinematics(scene.nominal, scene.val_encoders).raise_on_failure()
    pe = pose_error(fk.positions, fk.rotations, p, R)
    return float(np.mean(np.sum(pe[:, :3] ** 2, axis=1))), float(
        np.mean(np.sum(pe[:, 3:] ** 2, axis=1))
    )


def chain_bounds(scene: ChainScene, noise: PoseNoise) -> tuple[Array, Array | None]:
    """The scene's Cramer-Rao bound (model, model) [SI^2] at `noise` and, in the base
    frame, the paper's method's sandwich covariance (module doc); None in the tracker frame."""
    true, frames = scene.truth_in_gauge()
    # The noise-free data; in the tracker frame the frames in the gauge take them to the
    # platform poses in the gauge (the measurements themselves do not depend on it).
    m = Measurements(scene.measured_positions, scene.measured_quaternions, scene.encoders)
    obs = ChainObservations(
        scene.nominal, m, noise, frames is not None, "Fisher information", "the sweep's poses"
    )
    estimate = ChainEstimate(true, frames)
    crb = gauge_fixed_bound(obs, estimate)
    if frames is not None:
        return crb, None
    lin = obs.linearise(estimate)
    J = lin.jacobian
    C = lin.cholesky @ np.swapaxes(lin.cholesky, -1, -2)
    A = np.linalg.inv(np.einsum("nik,nil->kl", J, J))
    sandwich: Array = A @ np.einsum("nik,nij,njl->kl", J, C, J) @ A
    return crb, sandwich
