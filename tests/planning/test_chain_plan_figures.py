"""The chain planner's figures against a Monte Carlo of the identification itself.

A plan's predicted parameter std and after-calibration pose error (calib.planning.figures
through the chain observation model) are what GLS on noisy data of the planned poses
achieves: over T noise draws, the mean squared length-parameter error, the mean squared
position and orientation error of the identified chains' FK at validation poses, and the
Mahalanobis distance of the parameter error in the planned information agree with the
prediction within four standard errors of the trials' own means.
"""

from __future__ import annotations

import numpy as np
import pytest

from calib.estimation.chain_model import ChainObservations
from calib.estimation.core import identify
from calib.estimation.paper import SolverOptions
from calib.mechanism.chains.fk import forward_kinematics
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.pus_design import default_pus_design
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.chains.rss_design import rss_design
from calib.mechanism.rotations import pose_error
from calib.observations.noise import PoseNoise, sample_measurements
from calib.planning.candidates import CandidateLimits, PoseBox, sample_box
from calib.planning.chain_information import chain_measurements
from calib.planning.figures import covariances, figures_batch, figures_of, validation_grams
from calib.planning.information import information_blocks, pose_sensitivity
from calib.planning.poses import PlanOptions, plan_poses, planning_context

NOISE = PoseNoise(10e-6, 50e-6, 1e-6)
BOX = PoseBox(0.06, 0.15)
TRIALS = 80


def _agree(samples: list[float], predicted: float, what: str) -> None:
    x = np.array(samples)
    sem = float(np.std(x, ddof=1) / np.sqrt(len(x)))
    assert abs(float(np.mean(x)) - predicted) < 4 * sem, (what, float(np.mean(x)), predicted, sem)


@pytest.mark.parametrize("kind", ["pus", "rss"])
def test_predicted_std_and_pose_error_are_what_gls_achieves(kind: str) -> None:
    chains = PusChains(default_pus_design(), 54) if kind == "pus" else RssChains(rss_design())
    options = PlanOptions(
        box=BOX, noise=NOISE, model=chains.model, candidates=300, validation=20,
        random_sets=5, seed=4,
    )  # fmt: skip
    context = planning_context(chains, options)
    plan = plan_poses(context, 16)
    space = context.space
    blocks = information_blocks(space, plan.poses)
    flat = blocks.reshape(-1, space.size)
    F = flat.T @ flat
    rng = np.random.default_rng(11)
    held = sample_box(chains, BOX, CandidateLimits(), 25, rng)
    grams = validation_grams(pose_sensitivity(space, held))
    predicted = figures_of(figures_batch(space, covariances(F[None]), grams)[0])
    clean = chain_measurements(chains, plan.poses)
    q_held = chains.inverse_kinematics(held.positions, held.rotations)
    lengths = space.length_columns
    theta0 = chains.to_theta()
    squares: dict[str, list[float]] = {"lengths": [], "position": [], "orientation": []}
    distances = []
    for _ in range(TRIALS):
        m = sample_measurements(clean.positions, clean.rotations, clean.encoders, NOISE, rng)
        found = identify(ChainObservations(chains, m, NOISE), SolverOptions())
        est = chains_of(found.design, chains.model)
        assert isinstance(est, type(chains))
        e = est.theta_in_chart(chains) - theta0  # type: ignore[arg-type]
        distances.append(float(e @ F @ e))
        squares["lengths"].append(float(np.mean(e[lengths] ** 2)))
        fk = forward_kinematics(est, q_held, held.positions, held.rotations).raise_on_failure()
        err = pose_error(fk.positions, fk.rotations, held.positions, held.rotations)
        squares["position"].append(float(np.mean(np.sum(err[:, :3] ** 2, axis=1))))
        squares["orientation"].append(float(np.mean(np.sum(err[:, 3:] ** 2, axis=1))))
    _agree(squares["lengths"], predicted.rms_parameter_std**2, "parameter std")
    _agree(squares["position"], predicted.rms_position_std**2, "position std")
    _agree(squares["orientation"], predicted.rms_orientation_std**2, "orientation std")
    _agree(distances, float(space.size), "Mahalanobis")
