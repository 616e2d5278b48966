"""Validation (a) and the table on analytic data: pure calib, no simulation."""

from __future__ import annotations

import re

import numpy as np
import pytest

from bench.run.validation import (
    AXES,
    PoseErrors,
    bench_validation,
    fk_validation,
    format_table,
    parameter_errors,
    parameter_figures,
    validation_figures,
)
from calib.estimation.paper import identify_paper
from calib.mechanism.design import Design, default_design
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import matrix_to_quat, rpy_to_matrix
from calib.observations.poses import Measurements

Array = np.ndarray


def _poses(rng: np.random.Generator, n: int) -> tuple[Array, Array]:
    p = np.array([0.0, 0.0, 0.6]) + rng.uniform(-1, 1, (n, 3)) * [0.04, 0.04, 0.03]
    R = rpy_to_matrix(rng.uniform(-1, 1, (n, 3)) * np.deg2rad(5))
    return p, R


def _truth(rng: np.random.Generator) -> tuple[Design, Design]:
    nominal = default_design()
    true = nominal.with_theta(nominal.to_theta(36) + rng.normal(0.0, 1e-3, 36))
    return nominal, true


def test_fk_validation_after_identification_is_at_round_off() -> None:
    rng = np.random.default_rng(4)
    nominal, true = _truth(rng)
    p, R = _poses(rng, 40)
    m = Measurements(p, matrix_to_quat(R), inverse_kinematics(true, p, R))
    identified = identify_paper(nominal, m, 36).design
    pv, Rv = _poses(rng, 15)
    v = fk_validation(true, nominal, identified, pv, Rv)
    # 1 mm joint errors give mm-level pose errors before calibration...
    assert 1e-4 < v.before.max_abs[:3].max() < 1e-2
    # ...and, with exact data, only round-off after: the paper's 1e-10 mm is 1e-13 m;
    # 1e-12 m (1e-9 mm) leaves room for FK's 1e-13 m leg tolerance times cond(J_x) ~ 5.
    assert v.after.max_abs[:3].max() <= 1e-12
    assert v.after.max_abs[3:].max() <= 1e-11
    params = parameter_errors(true, nominal, identified, 36)
    assert np.max(np.abs(params.after)) <= 1e-11
    assert np.allclose(params.before, nominal.to_theta(36) - true.to_theta(36))


def test_bench_validation_and_statistics() -> None:
    targets_p = np.zeros((2, 3))
    targets_R = np.stack([np.eye(3)] * 2)
    before_p = np.array([[1e-3, 0.0, 0.0], [-3e-3, 0.0, 0.0]])
    v = bench_validation(targets_p, targets_R, (before_p, targets_R), (targets_p, targets_R))
    assert v.before.max_abs[0] == pytest.approx(3e-3)
    assert v.before.rms[0] == pytest.approx(np.sqrt((1e-6 + 9e-6) / 2))
    assert np.all(v.after.errors == 0.0)
    figures = validation_figures(v)
    assert figures["before"]["max"]["x_mm"] == pytest.approx(3.0)
    assert set(figures["after"]["rms"]) == {"x_mm", "y_mm", "z_mm", "rx_rad", "ry_rad", "rz_rad"}


def test_pose_errors_reject_bad_shapes() -> None:
    with pytest.raises(ValueError, match="shape"):
        PoseErrors(np.zeros((3, 5)))


def test_table_prints_the_figures() -> None:
    rng = np.random.default_rng(1)
    nominal, true = _truth(rng)
    pv, Rv = _poses(rng, 5)
    v = fk_validation(true, nominal, true, pv, Rv)
    params = parameter_errors(true, nominal, true, 36)
    text = format_table((v,), params)
    rows = {
        line[:12].strip(): [float(x) for x in line[12:].split()]
        for line in text.splitlines()
        if re.match(r"(before|after)", line)
    }
    figures = validation_figures(v)
    for k, axis in enumerate(AXES):
        unit = "mm" if k < 3 else "rad"
        assert rows["before max"][k] == pytest.approx(
            figures["before"]["max"][f"{axis}_{unit}"], rel=1e-3
        )
    pf = parameter_figures(params)
    assert rows["before"] == pytest.approx([pf["before"]["max"], pf["before"]["rms"]], rel=1e-3)
    assert rows["after"] == [0.0, 0.0]


def test_table_of_model_48_has_scales_in_ppm_and_the_registration_block() -> None:
    from bench.sim.gauge_truth import RegistrationErrors

    rng = np.random.default_rng(3)
    nominal = default_design()
    true = nominal.with_theta(
        nominal.to_theta(48) + np.r_[rng.normal(0, 1e-3, 42), 0.01 * np.ones(6)]
    )
    found = true.with_theta(true.to_theta(48) + np.r_[rng.normal(0, 1e-6, 42), 2e-6 * np.ones(6)])
    params = parameter_errors(true, nominal, found, 48)
    figures = parameter_figures(params)
    assert figures["scales"]["unit"] == "ppm"
    assert figures["scales"]["before"]["max"] == pytest.approx(1e4)
    assert figures["scales"]["after"]["rms"] == pytest.approx(2.0)
    assert figures["before"]["max"] == pytest.approx(1e3 * np.max(np.abs(params.before[:42])))
    reg = RegistrationErrors((1e-6, 2e-6), (3e-6, 4e-6))
    p, R = _poses(rng, 4)
    v = bench_validation(p, R, (p, R), (p, R))
    text = format_table((v,), params, reg.table())
    assert "Parameter error vs hidden truth (joints and offsets) [mm]" in text
    assert "Leg-scale error vs hidden truth (6 parameters) [ppm]" in text
    assert re.search(r"base_in_tracker\s+1\.000e-03\s+2\.000e\+00", text)
    assert re.search(r"marker_in_platform\s+3\.000e-03\s+4\.000e\+00", text)
    assert reg.figures()["marker_in_platform"] == {"position": 3e-3, "rotation": 4.0}
