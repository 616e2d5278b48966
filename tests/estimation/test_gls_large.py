"""GLS by normal equations accumulated in chunks (calib.estimation.gls_large) equals the dense
path."""

from __future__ import annotations

import numpy as np
import pytest

from calib.estimation.gls import identify_gls
from calib.mechanism.design import Model, default_design
from calib.mechanism.frames import Frames
from calib.observations.noise import PoseNoise
from calib.statistics.small_cholesky import cholesky_inverse
from tests.tracker_data import campaign, perturbed, poses, random_frames

NOISE = PoseNoise(1e-5, 5e-5, 1e-6)


@pytest.mark.parametrize(("model", "frame"), [(36, "base"), (42, "base"), (48, "tracker")])
def test_chunked_normal_equations_equal_the_dense_estimate(model: Model, frame: str) -> None:
    rng = np.random.default_rng(70 + model)
    nominal = default_design()
    truth = perturbed(nominal, model, rng)
    frames = random_frames(nominal, rng) if frame == "tracker" else Frames.identity()
    m = campaign(truth, frames, *poses(nominal, 1500, rng), NOISE, rng)
    dense = identify_gls(nominal, m, model, NOISE, frame=frame)
    chunked = identify_gls(nominal, m, model, NOISE, frame=frame, chunk=333)
    assert chunked.status == dense.status == "converged"
    # Same fixed point; the normal equations only change how accurately each step is
    # solved (eps cond^2 ~ 1e-10 relative), not where Gauss-Newton stops: the estimates
    # agree to round-off of the parameters (1e-12 relative, measured ~1e-15).
    scale = float(np.abs(dense.theta).max())
    assert np.abs(chunked.theta - dense.theta).max() <= 1e-12 * scale
    # The covariance from N^-1 loses ~eps cond(A)^2 ~ 1e-9 relative to QR's.
    np.testing.assert_allclose(chunked.parameter_std, dense.parameter_std, rtol=1e-7)
    assert dense.adequacy is not None and chunked.adequacy is not None
    assert chunked.adequacy.dof == dense.adequacy.dof
    assert chunked.adequacy.chi2 == pytest.approx(dense.adequacy.chi2, rel=1e-9)
    np.testing.assert_allclose(chunked.residuals, dense.residuals, rtol=0, atol=1e-15)


def test_the_vectorised_cholesky_inverse_matches_lapack() -> None:
    rng = np.random.default_rng(3)
    A = rng.normal(size=(500, 6, 6))
    C = A @ np.swapaxes(A, 1, 2) + 0.05 * np.eye(6)
    X = cholesky_inverse(C)
    # Both are backward stable: agreement to cond(C) eps of the entries.
    np.testing.assert_allclose(X, np.linalg.inv(np.linalg.cholesky(C)), rtol=0, atol=1e-10)
    np.testing.assert_allclose(
        X @ C @ np.swapaxes(X, 1, 2), np.broadcast_to(np.eye(6), C.shape), atol=1e-10
    )
