"""On the MuJoCo bench, the achieved parameter error of planned poses is the predicted one.

One plan (24 D-optimal poses of the default design), one run of it (`RunConfig(plan=...)`:
the hidden machine, the settled poses, the prediction of bench.run.campaign.predict), then T
noise draws on the same settled poses, each measured and identified as the run does.

Band derivation. To first order the error of trial t, e_t = identified - true parameters
(in the gauge), is N(0, Sigma) with Sigma the predicted covariance (the planner's bound
for these poses and this noise; GLS, weighted by the true noise, attains it). Then

- Mahalanobis (frame base, Sigma of full rank p): e^T Sigma^-1 e ~ chi2(p) exactly, so
  the mean over T trials divided by p is chi2(T p) / (T p);
- RMSE: RMSE_t^2 = |e_L|^2 / n_L over the n_L length parameters has mean s^2, s the
  predicted rms parameter std, and is a sum of chi2(1) weighted by the eigenvalues of
  Sigma_L; Satterthwaite: ~ s^2 chi2(nu) / nu with nu = tr(Sigma_L)^2 / tr(Sigma_L^2)
  (mean and variance exact), so mean_t RMSE_t^2 / s^2 ~ chi2(T nu) / (T nu);
- per-parameter z_ti = e_ti / sigma_i: mean over t and i of z^2 has mean 1, and with
  rho the correlation matrix of Sigma variance 2 sum(rho^2) / (T p^2), so the same
  Satterthwaite form with nu = p^2 / sum(rho^2) per trial.

Each is checked against its two-sided chi-square band at level ALPHA. What the first-order
model leaves out is far inside the bands (half-widths >= 12 % at T = 40): Sigma is taken
at the nominal design, the truth is 3 mm away on a ~0.3 m lever (~1 %), and at 10 um noise
the estimator's nonlinearity is ~1e-4 relative.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from scipy.stats import chi2

from bench.run.campaign import identify, measure
from bench.run.config import RunConfig, derive_seeds
from bench.run.experiment import run_experiment
from bench.run.planned import PlannedPoses
from bench.run.result import RunResult
from bench.sim.session import Session
from calib.mechanism.design import default_design
from calib.mechanism.rotations import matrix_to_quat, quat_to_matrix
from calib.observations.noise import PoseNoise
from calib.planning.candidates import PoseBox, PoseSet
from calib.planning.exchange import ExchangeOptions
from calib.planning.information import information_blocks, information_space
from calib.planning.poses import PlanOptions, plan_poses, planning_context
from mjcf.options import ModelOptions

TRIALS = 40
ALPHA = 1e-3


def _band(dof: float) -> tuple[float, float]:
    """Two-sided ALPHA band of chi2(dof) / dof."""
    lo, hi = chi2.ppf([ALPHA / 2, 1 - ALPHA / 2], dof) / dof
    return float(lo), float(hi)


@pytest.fixture(scope="module")
def plan() -> PlannedPoses:
    """24 D-optimal poses over the run's workspace box for the run's default noise."""
    options = PlanOptions(
        box=PoseBox(0.08, 0.2), noise=PoseNoise(10e-6, 50e-6), candidates=400,
        validation=50, random_sets=10, exchange=ExchangeOptions(restarts=1), seed=7,
    )  # fmt: skip
    made = plan_poses(planning_context(default_design(), options), 24)
    poses = made.poses
    return PlannedPoses("test plan", poses.positions, matrix_to_quat(poses.rotations))


def _trials(run: RunResult) -> np.ndarray:
    """(TRIALS, model) parameter errors of fresh noise draws on the run's settled poses."""
    config = run.config
    session = Session(run.platform, ModelOptions(gravity=config.gravity))
    seeds = derive_seeds(config.seed)
    noise_seeds = np.random.default_rng(2026).integers(0, 2**32, TRIALS)
    truth = run.truth.design.to_theta(config.calib_model)
    errors = []
    for s in noise_seeds:
        m = measure(session, run.calibration, config, {**seeds, "noise": int(s)})
        result = identify(run.platform.nominal, m, config)
        errors.append(result.theta[: config.model] - truth)
    return np.array(errors)


def _covariance(run: RunResult, plan: PlannedPoses) -> np.ndarray:
    """The predicted covariance (model, model) of the gauge-fixed parameters, computed
    here from calib's information blocks (the frames: the identified ones, as predict)."""
    config = run.config
    assert run.prediction is not None and isinstance(run.prediction.noise, PoseNoise)
    space = information_space(
        run.platform.nominal, run.prediction.noise, config.calib_model, config.frame,
        run.identification.frames,
    )  # fmt: skip
    B = information_blocks(space, PoseSet(plan.positions, quat_to_matrix(plan.quaternions)))
    C = np.linalg.inv(np.einsum("nrp,nrq->pq", B, B))
    out: np.ndarray = space.theta_basis @ C @ space.theta_basis.T
    return out


@pytest.mark.parametrize(
    "kind",
    [
        {},  # the paper's case: base frame, 36 parameters
        {"frame": "tracker", "model": 48, "scale_sigma": 0.01},  # a real machine's
    ],
    ids=["base-36", "tracker-48"],
)
def test_achieved_parameter_rmse_of_planned_poses_agrees_with_the_predicted_std(
    plan: PlannedPoses, kind: dict[str, Any]
) -> None:
    run = run_experiment(RunConfig(plan=plan, validation=3, recording=None, **kind))
    assert run.prediction is not None
    s = run.prediction.evaluation.figures.rms_parameter_std
    Sigma = _covariance(run, plan)
    n_len = 36 if run.config.model == 36 else 42
    # The run's predicted figure is the std of this covariance (the planner's figure).
    assert s == pytest.approx(np.sqrt(np.mean(np.diag(Sigma)[:n_len])), rel=1e-9)
    e = _trials(run)

    ratio = float(np.mean(e[:, :n_len] ** 2)) / s**2
    S_L = Sigma[:n_len, :n_len]
    nu = np.trace(S_L) ** 2 / np.trace(S_L @ S_L)
    lo, hi = _band(TRIALS * nu)
    assert lo <= ratio <= hi, (ratio, lo, hi)

    sigma = np.sqrt(np.diag(Sigma))
    rho = Sigma / np.outer(sigma, sigma)
    p = Sigma.shape[0]
    z2 = float(np.mean((e / sigma) ** 2))
    lo, hi = _band(TRIALS * p**2 / np.sum(rho**2))
    assert lo <= z2 <= hi, (z2, lo, hi)

    if run.config.frame == "base":  # full rank: the exact chi-square of the Mahalanobis form
        q = float(np.mean(np.einsum("tp,pq,tq->t", e, np.linalg.inv(Sigma), e))) / p
        lo, hi = _band(TRIALS * p)
        assert lo <= q <= hi, (q, lo, hi)
