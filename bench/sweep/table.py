"""The sweep's table: per number of poses, level and estimator, error against the bound.

Definitions are in DEFINITIONS (also written into the sweep JSON) and in bench.sweep.experiment.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bench.sim.chain_parameters import group_of
from bench.sim.gauge_truth import TruthInGauge
from bench.sweep import chain_config
from bench.sweep.chain_trials import chain_bounds, nominal_validation
from bench.sweep.config import SweepConfig
from bench.sweep.records import CSV_COLUMNS, OPTIONAL_COLUMNS, SweepRow, TrialKey, TrialRecord
from bench.sweep.scene import Scene
from bench.sweep.trials import term_truth
from calib.estimation.terms_gls import TermModel, term_bound
from calib.mechanism.design import Design, default_design
from calib.mechanism.frames import platform_in_tracker
from calib.mechanism.rotations import matrix_to_quat, quat_to_matrix
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.statistics.fisher import cramer_rao_bound, ols_covariance, point_cramer_rao_bound

Index = NDArray[np.intp]
# theta entries in metres (joints, offsets); model 48's leg scales follow, dimensionless.
_N_LENGTHS = 42
DEFINITIONS: dict[str, str] = {
    "rmse": "sqrt(mean over trials and parameters of (theta_hat - theta_true)^2) [m], "
    "joints and offsets (leg scales apart: scale_rmse)",
    "bound_std": "sqrt(mean over trials of trace(CRB)/p), CRB at the truth [m], same "
    "parameters; in the tracker frame the bound of the gauge-fixed parameters; with a point "
    "tracker the gauge-fixed bound of point data (calib.statistics.fisher)",
    "ratio": "rmse / bound_std",
    "predicted_std": "estimator's own theory: CRB (gls), least-squares sandwich (paper; "
    "null in the tracker frame, where the frames are registered in alternation) [m]",
    "z_rms": "sqrt(mean of (error / reported std)^2) over trials and all parameters",
    "sigma_rotation": "tracker orientation sigma [rad]; null for a point tracker",
    "scale_rmse": "as rmse, of the leg scales s_i (model 48; null otherwise) [-]",
    "scale_bound_std": "as bound_std, of the leg scales [-]",
    "scale_ratio": "scale_rmse / scale_bound_std",
    "val_position_rms": "RMS position error on the validation poses after calibration [m]",
    "val_rotation_rms": "RMS rotation error on the validation poses after calibration [rad]",
    "angle_rmse": "as rmse, of a PUS or RSS machine's rail directions and motor axes (tangent "
    "coordinates) and crank offsets (null otherwise) [rad]; rmse is then of its joints, rods "
    "and cranks [m]",
    "angle_bound_std": "as bound_std, of the directions and angles [rad]",
    "angle_ratio": "angle_rmse / angle_bound_std",
    "before_position_rms": "RMS position error on the validation poses through the nominal "
    "(before calibration; PUS and RSS, null otherwise) [m]",
    "before_rotation_rms": "the same, rotation [rad]",
}


def _bounds(
    config: SweepConfig, drawn: list[Any], level: int, nominal: Design
) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]]]:
    """Each drawn scene's Cramer-Rao bound of the sweep's estimate at noise `level`, and
    (base frame, pose tracker) the paper's method's sandwich covariance."""
    if config.chains:
        pairs = [chain_bounds(s, config.noise(level)) for s in drawn]
        return [c for c, _ in pairs], [o for _, o in pairs if o is not None]
    model, noise = config.calib_model, config.noise(level)
    crbs, ols = [], []
    for s in drawn:
        c = None if s.targets is None else s.targets.true
        truth = TruthInGauge.of(s.true, nominal, s.frames, c)
        p, R = truth.poses(s.positions, quat_to_matrix(s.quaternions))
        if truth.targets is not None:  # a point tracker's scene (its reflectors)
            tb = None if truth.frames is None else truth.frames.base_in_tracker
            pn = config.point_noise(level)
            crbs.append(
                point_cramer_rao_bound(truth.design, truth.targets, p, R, pn, model, tb, nominal)
            )
            continue
        if config.terms:
            crbs.append(_term_bound(config, s, truth, p, R, noise))
            continue
        crbs.append(cramer_rao_bound(truth.design, p, R, noise, model, truth.frames, nominal))
        if config.frame != "tracker":
            ols.append(ols_covariance(truth.design, p, R, noise, model, s.encoders))
    return crbs, ols


def parameter_blocks(config: SweepConfig) -> tuple[Index, Index, Index]:
    """Indices into theta of its lengths [m], its directions and angles [rad] and its
    scales [-] (UPS: joints and offsets, none, leg scales; chains: by parameter name)."""
    if config.chains:
        names = chain_config.nominal(config).parameter_names()
        groups = np.array([group_of(name) for name in names])
        return np.flatnonzero(groups == 0), np.flatnonzero(groups == 1), np.flatnonzero(groups == 2)
    model = config.model
    return np.arange(min(model, _N_LENGTHS)), np.arange(0), np.arange(_N_LENGTHS, model)


def _before(config: SweepConfig, drawn: list[Any]) -> dict[str, float | None]:
    """The nominal's validation RMS over the drawn scenes (chains; None for UPS)."""
    if not config.chains:
        return {"before_position_rms": None, "before_rotation_rms": None}
    ms = np.array([nominal_validation(s) for s in drawn])
    return {
        "before_position_rms": math.sqrt(float(np.mean(ms[:, 0]))),
        "before_rotation_rms": math.sqrt(float(np.mean(ms[:, 1]))),
    }


def _block_figures(err: Any, crbs: list[Any], block: Index, prefix: str) -> dict[str, float | None]:
    """RMSE, bound std and their ratio of one block of theta (None when it is empty)."""
    if not block.size:
        return {f"{prefix}_rmse": None, f"{prefix}_bound_std": None, f"{prefix}_ratio": None}
    rmse = math.sqrt(float(np.mean(err[:, block] ** 2)))
    bound = _mean_std(crbs, block)
    return {f"{prefix}_rmse": rmse, f"{prefix}_bound_std": bound, f"{prefix}_ratio": rmse / bound}


def aggregate(
    config: SweepConfig, scenes: dict[tuple[int, int], Any], done: Mapping[TrialKey, TrialRecord]
) -> list[SweepRow]:
    """The table: one row per (number of poses, level, estimator), in a fixed order;
    `scenes` bench.sweep.scene.Scene or bench.sweep.chain_scene.ChainScene by key."""
    lengths, angles, scales = parameter_blocks(config)
    nominal = default_design()
    points = config.tracker == "points"
    rows = []
    for n_index, n_poses in enumerate(config.poses):
        for level in range(len(config.sigma_positions)):
            noise = config.noise(level)
            drawn = [scenes[(n_index, draw)] for draw in range(config.draws)]
            crbs, ols = _bounds(config, drawn, level, nominal)
            before = _before(config, drawn)
            keys = [
                (n_index, level, d, t) for d in range(config.draws) for t in range(config.trials)
            ]
            records = [done[k] for k in keys]
            bound = _mean_std(crbs, lengths)
            for name in config.estimators:
                trials = [r.estimators[name] for r in records]
                err = np.array([t.error for t in trials])
                z = np.array([t.z for t in trials])
                rmse = math.sqrt(float(np.mean(err[:, lengths] ** 2)))
                theory = crbs if name == "gls" else ols
                predicted = _mean_std(theory, lengths) if theory else None
                rows.append(
                    SweepRow(
                        n_poses=n_poses,
                        sigma_position=noise.sigma_position,
                        sigma_rotation=None if points else noise.sigma_rotation,
                        sigma_encoder=noise.sigma_encoder,
                        estimator=name,
                        trials=len(records),
                        rmse=rmse,
                        bound_std=bound,
                        ratio=rmse / bound,
                        predicted_std=predicted,
                        rmse_over_predicted=None if predicted is None else rmse / predicted,
                        z_rms=math.sqrt(float(np.mean(z**2))),
                        val_position_rms=math.sqrt(
                            float(np.mean([t.val_position_ms for t in trials]))
                        ),
                        val_rotation_rms=math.sqrt(
                            float(np.mean([t.val_rotation_ms for t in trials]))
                        ),
                        mean_iterations=float(np.mean([t.iterations for t in trials])),
                        converged_fraction=float(np.mean([t.converged for t in trials])),
                        **_block_figures(err, crbs, scales, "scale"),
                        **_block_figures(err, crbs, angles, "angle"),
                        **before,
                        **_term_figures(config, err, z, crbs),
                    )
                )
    return rows


def _term_bound(
    config: SweepConfig, s: Scene, truth: TruthInGauge, p: Any, R: Any, noise: PoseNoise
) -> Any:
    """The extended model's bound at the scene's truth (calib.estimation.terms_gls)."""
    if truth.frames is None:
        m = Measurements(p, matrix_to_quat(R), s.encoders, {}, s.covariates)
    else:
        p_t, R_t = platform_in_tracker(truth.frames, p, R)
        m = Measurements(p_t, matrix_to_quat(R_t), s.encoders, {}, s.covariates)
    tm = TermModel(config.term_names, config.loading.settings)
    return term_bound(
        truth.design, term_truth(config, s), m, config.calib_model, noise, tm, truth.frames,
        default_design(),
    )  # fmt: skip


def _term_figures(config: SweepConfig, err: Any, z: Any, crbs: list[Any]) -> dict[str, float]:
    """Per identified term: RMSE, bound std, their ratio and the z-score RMS."""
    out: dict[str, float] = {}
    for k, term in enumerate(config.term_names):
        block = np.arange(config.model + 6 * k, config.model + 6 * (k + 1))
        rmse = math.sqrt(float(np.mean(err[:, block] ** 2)))
        bound = _mean_std(crbs, block)
        out[f"{term}_rmse"] = rmse
        out[f"{term}_bound_std"] = bound
        out[f"{term}_ratio"] = rmse / bound
        out[f"{term}_z_rms"] = math.sqrt(float(np.mean(z[:, block] ** 2)))
    return out


def _mean_std(covariances: list[Any], block: Index) -> float:
    """sqrt(mean over draws of trace(C[block, block]) / size): the RMS std of a block."""
    traces = [float(np.sum(np.diagonal(C)[block])) for C in covariances]
    return math.sqrt(float(np.mean(traces)) / block.size)


def csv_text(rows: list[SweepRow]) -> str:
    """The table as CSV (floats in repr precision; an empty cell where a figure is null);
    the terms' columns only when a row has them."""
    extra = [c for c in OPTIONAL_COLUMNS if any(getattr(r, c) is not None for r in rows)]
    columns = [*CSV_COLUMNS, *extra]
    lines = [",".join(columns)]
    for row in rows:
        lines.append(",".join(_cell(getattr(row, c)) for c in columns))
    return "\n".join(lines) + "\n"


def _cell(value: Any) -> str:
    if value is None:
        return ""
    return repr(value) if isinstance(value, float) else str(value)


# The console table's optional blocks: (field prefix, label, unit); factor 1e6 each.
_BLOCKS = (("scale", "s", "ppm"), ("angle", "a", "urad"))


def format_table(rows: list[SweepRow]) -> str:
    """The console summary of the table: um (parameters, validation) and urad; leg scales
    in ppm; a chain sweep's directions and angles in urad, and the nominal's validation
    error before calibration."""
    blocks = [b for b in _BLOCKS if any(getattr(r, f"{b[0]}_rmse") is not None for r in rows)]
    before = any(r.before_position_rms is not None for r in rows)
    head = (
        f"{'poses':>5} {'sigma_p um':>10} {'estimator':>9} {'RMSE um':>10} {'bound um':>10} "
        f"{'ratio':>6} {'z RMS':>6} {'val pos um':>10} {'val rot urad':>12}"
    )
    for _, label, unit in blocks:
        head += f" {f'{label} RMSE {unit}':>11} {f'{label} bound {unit}':>12} {f'{label} ratio':>7}"
    if before:
        head += f" {'before pos um':>13} {'before rot urad':>15}"
    lines = [head]
    for r in rows:
        line = (
            f"{r.n_poses:>5} {r.sigma_position * 1e6:>10.4g} {r.estimator:>9} "
            f"{r.rmse * 1e6:>10.4g} {r.bound_std * 1e6:>10.4g} {r.ratio:>6.3f} "
            f"{r.z_rms:>6.3f} {r.val_position_rms * 1e6:>10.4g} "
            f"{r.val_rotation_rms * 1e6:>12.4g}"
        )
        for prefix, _, _ in blocks:
            rmse, bound = getattr(r, f"{prefix}_rmse"), getattr(r, f"{prefix}_bound_std")
            line += (
                f" {rmse * 1e6:>11.4g} {bound * 1e6:>12.4g} {getattr(r, f'{prefix}_ratio'):>7.3f}"
            )
        if r.before_position_rms is not None and r.before_rotation_rms is not None:
            line += f" {r.before_position_rms * 1e6:>13.4g} {r.before_rotation_rms * 1e6:>15.4g}"
        lines.append(line)
    lines += _term_lines(rows)
    return "\n".join(lines)


def _term_lines(rows: list[SweepRow]) -> list[str]:
    """Per row and identified term: RMSE and bound (SI), their ratio, the z-score RMS."""
    out = []
    for r in rows:
        for term in ("thermal", "backlash", "compliance"):
            rmse = getattr(r, f"{term}_rmse")
            if rmse is None:
                continue
            out.append(
                f"{r.n_poses:>5} {r.sigma_position * 1e6:>10.4g} {term:>9}: RMSE {rmse:.4g}, "
                f"bound {getattr(r, f'{term}_bound_std'):.4g} (SI), ratio "
                f"{getattr(r, f'{term}_ratio'):.3f}, z RMS {getattr(r, f'{term}_z_rms'):.3f}"
            )
    return out


def worse_than_nominal(rows: list[SweepRow]) -> list[str]:
    """One line per row whose validation error after calibration is not below the
    nominal's (a chain sweep's before figure): the poses do not determine the model at
    that noise."""
    return [
        f"{r.n_poses} poses at --noise-pos {r.sigma_position:g} m, {r.estimator}: the "
        f"validation position error after calibration ({r.val_position_rms * 1e6:.4g} um RMS) "
        f"is not below the nominal's ({r.before_position_rms * 1e6:.4g} um); the parameters' "
        f"bound there is {r.bound_std * 1e6:.4g} um: measure more poses, over more of the "
        "workspace, or with a better tracker"
        for r in rows
        if r.before_position_rms is not None and r.val_position_rms >= r.before_position_rms
    ]
