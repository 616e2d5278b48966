"""Base-frame sweeps of model 48: the paper's sandwich covariance needs the encoder
readings for the leg-scale columns."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from bench.cli import main
from bench.sim.workspace import Workspace
from calib.mechanism.design import Design, default_design
from calib.mechanism.ik import inverse_jacobian, inverse_kinematics, residual_jacobian
from calib.mechanism.rotations import quat_to_matrix
from calib.observations.noise import PoseNoise
from calib.statistics.fisher import ols_covariance


def test_a_base_frame_model_48_sweep_reports_the_papers_prediction(tmp_path: Path) -> None:
    stdout, stderr = io.StringIO(), io.StringIO()
    args = ["sweep", "--out", str(tmp_path), "--noise-pos", "1e-5", "--trials", "40"]
    args += ["--poses", "20", "--model", "48", "--executor", "serial"]
    args += ["--simulator", "analytic"]
    code = main(args, stdout, stderr)
    assert code == 0, stderr.getvalue()
    rows = {r["estimator"]: r for r in json.loads((tmp_path / "sweep.json").read_text())["rows"]}
    paper = rows["paper"]
    assert paper["predicted_std"] is not None and paper["scale_ratio"] is not None
    # The paper's errors follow its sandwich covariance (seeded: 1.03 here).
    assert 0.8 < paper["rmse_over_predicted"] < 1.2


def test_ols_covariance_of_model_48_matches_monte_carlo_of_the_linearised_problem() -> None:
    rng = np.random.default_rng(48)
    nominal = default_design()
    true = Design(
        nominal.base_joints,
        nominal.platform_joints,
        nominal.leg_offsets,
        nominal.stroke,
        leg_scales=1.0 + 0.05 * rng.standard_normal(6),
    )
    p, quat = Workspace().sample(nominal, 20, rng)
    R = quat_to_matrix(quat)
    q = inverse_kinematics(true, p, R)
    noise = PoseNoise(1e-5, 5e-5, 2e-6)
    V = ols_covariance(true, p, R, noise, 48, q)
    assert np.allclose(V, ols_covariance(true, p, R, noise, 48))  # default: q from IK
    # Linearised OLS: the residual of a pose error dx and encoder errors e_q is
    # r = J_x dx - s e_q, the step (J^T J)^-1 J^T r; 4000 draws give its covariance to
    # about 2 % in the trace.
    J = residual_jacobian(true, p, R, 48, q).reshape(-1, 48)
    Jx = inverse_jacobian(true, p, R)
    sd = np.array([noise.sigma_position] * 3 + [noise.sigma_rotation] * 3)
    dx = sd * rng.standard_normal((4000, 20, 6))
    e_q = noise.sigma_encoder * rng.standard_normal((4000, 20, 6))
    r = (np.einsum("nij,knj->kni", Jx, dx) - true.leg_scales * e_q).reshape(4000, -1)
    steps = np.linalg.lstsq(J, r.T, rcond=None)[0].T
    empirical = steps.T @ steps / len(steps)
    assert abs(np.trace(empirical) / np.trace(V) - 1) < 0.08
    assert abs(np.trace(empirical[42:, 42:]) / np.trace(V[42:, 42:]) - 1) < 0.08
