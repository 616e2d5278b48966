"""Statistical bands for the Monte Carlo checks of the sweeps."""

from __future__ import annotations

import numpy as np


def mean_square_band(cov: np.ndarray, trials: int) -> float:
    """Four standard deviations of mean(|e|^2) / E|e|^2 over `trials` draws e ~ N(0, cov).

    |e|^2 has mean tr(cov) and variance 2 tr(cov^2), so its trial mean has relative std
    sqrt(2 tr(cov^2) / trials) / tr(cov).
    """
    return float(4 * np.sqrt(2 * np.trace(cov @ cov) / trials) / np.trace(cov))
