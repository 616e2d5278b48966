"""The restructured paper method (normal-equation steps, one layout for the six chains)
gives the estimates of the previous implementation (per-chain QR steps) to round-off."""

from __future__ import annotations

import numpy as np
import pytest

from calib.estimation.paper import check_distinct_poses, identify_paper
from calib.mechanism.design import Model, chain_size
from calib.mechanism.ik import inverse_kinematics
from calib.observations.noise import PoseNoise, sample_measurements
from tests.base_data import perturbed, poses
from tests.designs import DESIGNS
from tests.previous_paper import previous_paper

Array = np.ndarray


@pytest.mark.parametrize("name", sorted(DESIGNS))
@pytest.mark.parametrize("model", [36, 42, 48])
def test_estimates_equal_the_previous_implementation(name: str, model: Model) -> None:
    rng = np.random.default_rng(110 + model)
    nominal = DESIGNS[name]
    truth = perturbed(nominal, model, rng)
    p, R = poses(nominal, 50, rng)
    scale = float(np.mean(nominal.leg_offsets))
    noise = PoseNoise(1e-5 * scale, 5e-5)
    m = sample_measurements(p, R, inverse_kinematics(truth, p, R), noise, rng)
    check_distinct_poses(m, chain_size(model))
    result = identify_paper(nominal, m, model)
    theta, std, cond = previous_paper(nominal, m.positions, m.rotations, m.encoders, model)
    # 1e-12 relative to the parameters' size (joints ~ the machine, scales ~ 1).
    size = np.where(np.arange(model) < 42, scale, 1.0)
    assert np.max(np.abs(result.theta - theta) / size) <= 1e-12
    np.testing.assert_allclose(result.parameter_std, std, rtol=1e-10)
    np.testing.assert_allclose(result.condition_number, cond, rtol=1e-12)
