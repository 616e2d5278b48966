"""The sweep's table: per number of poses, level and estimator, error against the bound.

Definitions are in DEFINITIONS (also written into the sweep JSON) and in bench.sweep.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from bench.sweep_config import SweepConfig
from bench.sweep_scene import Scene
from calib.fisher import cramer_rao_bound, ols_covariance
from calib.geometry import Model
from calib.rotations import quat_to_matrix

ESTIMATORS: tuple[str, ...] = ("paper", "gls")
CSV_COLUMNS: tuple[str, ...] = (
    "n_poses", "sigma_position", "sigma_rotation", "sigma_encoder", "estimator", "trials",
    "rmse", "bound_std", "ratio", "predicted_std", "rmse_over_predicted", "z_rms",
    "val_position_rms", "val_rotation_rms", "mean_iterations", "converged_fraction",
)  # fmt: skip
DEFINITIONS: dict[str, str] = {
    "rmse": "sqrt(mean over trials and parameters of (theta_hat - theta_true)^2) [m]",
    "bound_std": "sqrt(mean over trials of trace(CRB)/p), CRB at the truth [m]",
    "ratio": "rmse / bound_std",
    "predicted_std": "estimator's own theory: CRB (gls), least-squares sandwich (paper) [m]",
    "z_rms": "sqrt(mean of (error / reported std)^2) over trials and parameters",
    "val_position_rms": "RMS position error on the validation poses after calibration [m]",
    "val_rotation_rms": "RMS rotation error on the validation poses after calibration [rad]",
}


def aggregate(
    config: SweepConfig, scenes: dict[tuple[int, int], Scene], done: dict[tuple[int, ...], Any]
) -> list[dict[str, Any]]:
    """The table: one row per (number of poses, level, estimator), in a fixed order."""
    model: Model = 42 if config.model == 42 else 36
    rows = []
    for n_index, n_poses in enumerate(config.poses):
        for level in range(len(config.sigma_positions)):
            noise = config.noise(level)
            crb_tr, ols_tr = [], []
            for draw in range(config.draws):
                s = scenes[(n_index, draw)]
                R = quat_to_matrix(s.quaternions)
                crb_tr.append(np.trace(cramer_rao_bound(s.true, s.positions, R, noise, model)))
                ols_tr.append(np.trace(ols_covariance(s.true, s.positions, R, noise, model)))
            keys = [
                (n_index, level, d, t) for d in range(config.draws) for t in range(config.trials)
            ]
            records = [done[k] for k in keys]
            bound = math.sqrt(float(np.mean(crb_tr)) / model)
            for name in ESTIMATORS:
                err = np.array([r[name]["error"] for r in records])
                z = np.array([r[name]["z"] for r in records])
                rmse = math.sqrt(float(np.mean(err**2)))
                traces = crb_tr if name == "gls" else ols_tr
                predicted = math.sqrt(float(np.mean(traces)) / model)
                rows.append(
                    {
                        "n_poses": n_poses,
                        "sigma_position": noise.sigma_position,
                        "sigma_rotation": noise.sigma_rotation,
                        "sigma_encoder": noise.sigma_encoder,
                        "estimator": name,
                        "trials": len(records),
                        "rmse": rmse,
                        "bound_std": bound,
                        "ratio": rmse / bound,
                        "predicted_std": predicted,
                        "rmse_over_predicted": rmse / predicted,
                        "z_rms": math.sqrt(float(np.mean(z**2))),
                        "val_position_rms": math.sqrt(
                            float(np.mean([r[name]["val_position_ms"] for r in records]))
                        ),
                        "val_rotation_rms": math.sqrt(
                            float(np.mean([r[name]["val_rotation_ms"] for r in records]))
                        ),
                        "mean_iterations": float(np.mean([r[name]["iterations"] for r in records])),
                        "converged_fraction": float(
                            np.mean([r[name]["converged"] for r in records])
                        ),
                    }
                )
    return rows


def csv_text(rows: list[dict[str, Any]]) -> str:
    """The table as CSV (floats in repr precision)."""
    lines = [",".join(CSV_COLUMNS)]
    for row in rows:
        lines.append(
            ",".join(
                repr(row[c]) if isinstance(row[c], float) else str(row[c]) for c in CSV_COLUMNS
            )
        )
    return "\n".join(lines) + "\n"
