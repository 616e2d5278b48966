"""The bench's leg compliance: a payload body on the platform held by hidden springs in
series with the drives (mjcf.compliance), settled by physics, recorded as a real campaign
would (the mass column, the nominal's load), identified with --terms compliance."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bench.run.config import RunConfig
from bench.run.experiment import run_experiment
from bench.run.result import RunResult
from bench.run.terms import hidden_compliance
from bench.sim.load import PAYLOAD_COM
from calib.errors import InputError
from calib.mechanism.rotations import quat_to_matrix
from calib.mechanism.terms import Load, leg_forces
from calib.observations.poses import Measurements
from tests.rrd_read import rrd_column

# The bench's own deflection beyond c_i f_i the README's payloads keep to (the loops'
# softness under load, mjcf.compliance.stiffen_loops).
UNMODELLED_LIMIT = 1e-9  # [m]


@pytest.fixture(scope="module")
def loaded(tmp_path_factory: pytest.TempPathFactory) -> RunResult:
    out = tmp_path_factory.mktemp("loaded") / "run.rrd"
    config = RunConfig(
        seed=3, poses=90, validation=4, noise_pos=0.0, noise_rot=0.0, model=48,
        terms="compliance", recording=out, payload=50.0, leg_stiffness=5e7,
        payload_levels=(0.0, 0.5, 1.0),
    )  # fmt: skip
    return run_experiment(config)


def test_the_campaign_records_its_payload_and_the_nominal_its_load(loaded: RunResult) -> None:
    m = loaded.measurements
    assert isinstance(m, Measurements) and m.covariates is not None
    assert m.covariates.mass is not None
    np.testing.assert_array_equal(m.covariates.mass[:6], [0.0, 25.0, 50.0, 0.0, 25.0, 50.0])
    assert loaded.files is not None
    nominal = json.loads(Path(loaded.files.nominal).read_text())
    assert nominal["load"]["mass"] == 50.0 and nominal["load"]["com"] == list(PAYLOAD_COM)
    # The springs are hidden truth: the measurement metadata does not carry them.
    assert "leg_stiffness" not in m.metadata["model_options"]
    # The recording plots each leg's residual against its force, before and after.
    for when in ("before", "after"):
        markers = rrd_column(loaded.files.recording, f"/charts/terms_compliance_{when}/markers",
                             "Points2D:positions")  # fmt: skip
        assert np.array(markers[0]).shape == (90 * 6, 2)


def test_the_scene_draws_the_payload_at_its_centre_of_mass(loaded: RunResult) -> None:
    assert loaded.files is not None
    path = loaded.files.recording
    (centers,) = rrd_column(path, "/world/platform/payload", "Ellipsoids3D:centers")
    (half_sizes,) = rrd_column(path, "/world/platform/payload", "Ellipsoids3D:half_sizes")
    np.testing.assert_allclose(centers, [PAYLOAD_COM], rtol=1e-7)
    # 50 kg of steel (7850 kg/m^3), the sphere the payload's inertia is simulated as.
    radius = (3.0 * 50.0 / (4.0 * np.pi * 7850.0)) ** (1.0 / 3.0)
    np.testing.assert_allclose(half_sizes, [[radius] * 3], rtol=1e-6)


def test_noise_free_compliance_comes_back_from_the_springs(loaded: RunResult) -> None:
    terms = loaded.terms
    assert terms is not None and terms.unmodelled is not None
    # The settled legs stand where L0 + s q + c f says, but for the loops' softness.
    assert terms.unmodelled <= UNMODELLED_LIMIT, terms.unmodelled
    m = loaded.measurements
    assert isinstance(m, Measurements) and m.covariates is not None
    assert m.covariates.mass is not None
    R = quat_to_matrix(m.quaternions)
    f = leg_forces(loaded.platform.true, m.positions, R, m.covariates.mass, Load(50.0, PAYLOAD_COM))
    hidden = hidden_compliance(loaded.config)
    found = loaded.identification.terms
    assert hidden is not None and found is not None and found.terms == ("compliance",)
    # A length error of at most UNMODELLED_LIMIT moves c_i by at most about that over the
    # spread of its leg's force (the geometry absorbs the rest); measured 5e-14 m/N
    # against 8.5e-9 to 1.8e-8 m/N.
    bound = UNMODELLED_LIMIT / np.ptp(f, axis=0)
    err = np.abs(found.values["compliance"] - hidden)
    assert np.all(err <= 2 * bound), (err, bound)
    summary = loaded.summary()["figures"]["terms"]
    assert summary["compliance"]["hidden"] == hidden.tolist()
    assert summary["unmodelled_deflection"] == terms.unmodelled
    # Every term modelled, noise-free: <= 1e-8 m after calibration, in the geometry, by
    # the FK of the true legs and on the bench (the compliance compensated under load).
    assert loaded.parameters.stats()["after"][0] <= 1e-8
    for validation in (loaded.fk, loaded.bench):
        assert np.max(np.abs(validation.after.errors[:, :3])) <= 1e-8, validation.name
        assert np.max(np.abs(validation.before.errors[:, :3])) >= 1e-4


def test_compliance_unmodelled_leaves_the_loaded_bench_off() -> None:
    """The same machine identified without --terms: the geometry absorbs the deflection
    of the campaign's loads and the bench misses its targets by far more."""
    config = RunConfig(
        seed=3, poses=40, validation=4, noise_pos=0.0, noise_rot=0.0, model=48,
        recording=None, payload=50.0, leg_stiffness=5e7, payload_levels=(0.0, 0.5, 1.0),
    )  # fmt: skip
    result = run_experiment(config)
    assert np.max(np.abs(result.bench.after.errors[:, :3])) >= 1e-6


def test_a_payload_needs_springs_and_fractions() -> None:
    with pytest.raises(InputError, match="--payload and --leg-stiffness: give both"):
        RunConfig(payload=10.0, recording=None)
    with pytest.raises(InputError, match="--payload-levels: expected fractions"):
        RunConfig(payload=10.0, leg_stiffness=1e7, payload_levels=(1.5,), recording=None)
    with pytest.raises(InputError, match="need the pose tracker"):
        RunConfig(payload=10.0, leg_stiffness=1e7, tracker="points", recording=None)


def test_noisy_compliance_is_within_its_std() -> None:
    """With the default tracker noise (10 um, 50 urad) the identified compliance of a
    200 kg payload on 1e7 N/m springs sits within 4.5 of its parameter_std of the springs
    (6 coefficients: a 4.5-sigma excursion of any has probability 4e-5)."""
    config = RunConfig(
        seed=6, poses=120, validation=1, model=48, terms="compliance", recording=None,
        payload=200.0, leg_stiffness=1e7, payload_levels=(0.0, 0.5, 1.0),
    )  # fmt: skip
    result = run_experiment(config).identification
    hidden = hidden_compliance(config)
    assert hidden is not None and result.terms is not None
    z = (result.terms.values["compliance"] - hidden) / result.parameter_std[48:54]
    assert np.max(np.abs(z)) <= 4.5, z
