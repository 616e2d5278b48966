"""Guards against misleading results: without each, a wrong or over-confident result
would pass with exit 0."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import InputError
from calib.estimation.point_procedure import PointNoiseChoice, identify_point_measurements
from calib.estimation.procedure import identify_measurements, resolve_noise
from calib.estimation.registration import closed_form_frames
from calib.mechanism.design import default_design
from calib.mechanism.frames import Frames
from calib.observations.noise import PoseNoise
from calib.observations.points import PointMeasurements, PointNoise
from calib.observations.poses import Measurements
from calib.warning_records import WarningCode
from tests.point_data import measure, targets_for
from tests.tracker_data import campaign, perturbed, poses, random_frames


def _plain(m: Measurements) -> Measurements:
    return Measurements(m.positions, m.quaternions, m.encoders)


def test_a_partly_given_noise_still_rescales_the_std() -> None:
    rng = np.random.default_rng(21)
    nominal = default_design()
    truth = perturbed(nominal, 36, rng)
    real = PoseNoise(1e-4, 5e-4, 1e-6)
    m = _plain(campaign(truth, Frames.identity(), *poses(nominal, 100, rng), real, rng))
    choice = resolve_noise(m, "m", sigma_encoder=1e-6)
    assert choice.assumed and "partly given" in choice.origin
    result = identify_measurements(nominal, m, 36, "gls", choice, "m.csv")
    z = (result.theta - truth.to_theta(36)) / result.parameter_std
    # Rescaled by the variance factor (~100 here): z RMS near 1, not near 10. The band is
    # loose because the assumed position/rotation ratio differs from the real one.
    assert 0.5 <= float(np.sqrt(np.mean(z**2))) <= 2.0


def test_noise_estimate_does_not_hide_a_scale_error() -> None:
    rng = np.random.default_rng(22)
    nominal = default_design()
    truth = nominal.with_theta(
        np.concatenate([nominal.to_theta(42), [1.0, 1.0, 1.01, 1.0, 1.0, 1.0]])
    )
    m = _plain(
        campaign(truth, Frames.identity(), *poses(nominal, 100, rng), PoseNoise(1e-5, 5e-5), rng)
    )
    result = identify_measurements(
        nominal, m, 42, "gls", resolve_noise(m, "m", estimate=True), "m.csv"
    )
    assert any("no test here" in n for n in result.notes)
    assert any(
        w.code is WarningCode.MODEL_ERROR and "leg 3" in w.message and "scale s_3" in w.message
        for w in result.warnings
    )


def test_swapped_encoder_columns_are_named_when_registering() -> None:
    rng = np.random.default_rng(23)
    nominal = default_design()
    m = campaign(perturbed(nominal, 36, rng), random_frames(nominal, rng), *poses(nominal, 40, rng))
    swapped = Measurements(m.positions, m.quaternions, m.encoders[:, [1, 0, 2, 3, 4, 5]])
    with pytest.raises(InputError, match="swapped or mislabelled encoder columns"):
        closed_form_frames(nominal, swapped, "m.csv")


def test_points_in_millimetres_or_in_the_wrong_frame_are_refused() -> None:
    rng = np.random.default_rng(24)
    nominal = default_design()
    truth = perturbed(nominal, 36, rng)
    frames = random_frames(nominal, rng)
    c = targets_for(nominal, 2, rng)
    noise = PointNoise(1e-5, 0.0, 1e-6)
    m = measure(truth, c, frames.base_in_tracker, *poses(nominal, 40, rng))
    choice = PointNoiseChoice(noise, "given")
    mm = PointMeasurements(m.points * 1e3, m.encoders)
    with pytest.raises(InputError, match=r"mm vs m"):
        identify_point_measurements(nominal, c, mm, 36, "gls", choice, "p.csv", "tracker")
    with pytest.raises(InputError, match="--frame tracker"):
        identify_point_measurements(nominal, c, m, 36, "gls", choice, "p.csv", "base")


def test_point_robust_finds_one_blunder() -> None:
    rng = np.random.default_rng(25)
    nominal = default_design()
    truth = perturbed(nominal, 48, rng)
    frames = random_frames(nominal, rng)
    c = targets_for(nominal, 3, rng)
    noise = PointNoise(1e-5, 0.0, 1e-6)
    m = measure(truth, c, frames.base_in_tracker, *poses(nominal, 80, rng), noise, rng)
    choice = PointNoiseChoice(noise, "given")
    clean = identify_point_measurements(nominal, c, m, 48, "gls-robust", choice, "p", "tracker")
    assert clean.outliers == () and clean.warnings == ()
    y = m.points.copy()
    y[6, 1] += 1e-3  # 100 sigma on one coordinate of one reflector
    bad = identify_point_measurements(
        nominal, c, PointMeasurements(y, m.encoders), 48, "gls-robust", choice, "p", "tracker"
    )
    assert bad.outliers == (6,)
    assert bad.adequacy is not None and bad.adequacy.passed


@pytest.mark.parametrize(("model", "method"), [(36, "gls"), (42, "paper"), (48, "gls")])
def test_as_few_poses_as_unknowns_is_an_exact_fit_and_says_so(model: int, method: str) -> None:
    rng = np.random.default_rng(22)
    nominal = default_design()
    truth = perturbed(nominal, model, rng)  # type: ignore[arg-type]
    # A fine tracker: with as few poses as unknowns the std must still pass the
    # determinedness check (5 % of the radius) for the fit to go ahead.
    noise = PoseNoise(1e-7, 5e-7, 1e-8)
    k = {36: 6, 42: 7, 48: 8}[model]
    for n, exact in ((k, True), (k + 1, False)):
        m = _plain(campaign(truth, Frames.identity(), *poses(nominal, n, rng), noise, rng))
        choice = resolve_noise(m, "m", 1e-7, 5e-7, 1e-8)
        result = identify_measurements(nominal, m, model, method, choice, "m.csv")  # type: ignore[arg-type]
        said = [w.message for w in result.warnings if w.code is WarningCode.EXACT_FIT]
        assert (result.adequacy is None) == exact
        assert len(said) == (1 if exact else 0), result.warnings
        if exact:
            assert said[0].startswith(f"{k} poses for {k} parameters per chain")


def test_a_point_sigma_in_the_wrong_unit_is_named() -> None:
    from calib.estimation.point_procedure import resolve_point_noise
    from calib.mechanism.frames import Transform

    rng = np.random.default_rng(23)
    nominal = default_design()
    c = targets_for(nominal, 2, rng)
    m = measure(nominal, c, Transform.identity(), *poses(nominal, 20, rng))
    with pytest.raises(InputError, match=r"--noise-pos: 0\.5 is more than ten times the spread"):
        resolve_point_noise(m, "m.meta.json", sigma_point=0.5)
    assert resolve_point_noise(m, "m.meta.json", sigma_point=1e-5).noise.sigma_point == 1e-5
