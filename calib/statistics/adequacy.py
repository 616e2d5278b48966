"""Model adequacy: are the fitted residuals as small as the noise model says they should be?

At the GLS solution the whitened residuals `w = L^-1 r` (L L^T = C, per pose) of a correct
model with a correct noise model are, to first order, the projection of white noise onto
the `m - p` dimensional residual space (m residuals, p effective parameters: the
identifiable directions, after gauge and rank restriction). So

    chi2 = |w|^2 ~ chi-square(m - p)

and the upper tail `P(chi-square(m - p) > chi2)` is the p-value of "the model and the noise
figures explain the data". The variance factor `chi2 / dof` estimates the ratio of the
actual to the assumed noise variance; its square root says how many times larger the
residuals are than the noise model. Only the upper tail fails the test: residuals smaller
than the noise model (a pessimistic noise figure) are not a model error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import chdtrc

from calib.errors import CalibError

# A false alarm once in a thousand adequate data sets: the test runs on every
# identification, so a frequent spurious warning would teach users to ignore it.
ALPHA = 1e-3


@dataclass(frozen=True)
class Adequacy:
    """The chi-square test of the fitted residuals against the noise model.

    Attributes:
        chi2: sum of the squared whitened residuals [dimensionless].
        dof: residual degrees of freedom, residual count minus effective parameters.
        p_value: upper-tail probability P(chi-square(dof) > chi2).
        variance_factor: chi2 / dof, the actual over the assumed noise variance.
        passed: p_value >= alpha.
        alpha: the significance level the test was run at.
    """

    chi2: float
    dof: int
    p_value: float
    variance_factor: float
    passed: bool
    alpha: float = ALPHA

    @property
    def residual_factor(self) -> float:
        """sqrt(variance_factor): how many times larger the residuals are than the noise model."""
        return math.sqrt(self.variance_factor)

    def describe(self) -> str:
        """One line for a summary, e.g. "model adequacy: chi-square 812 on 294 dof, ..."."""
        verdict = "passed" if self.passed else "FAILED"
        return (
            f"model adequacy: chi-square {self.chi2:.4g} on {self.dof} dof, "
            f"p = {_p_text(self.p_value)}: residuals {self.residual_factor:.3g}x the noise "
            f"model ({verdict} at alpha {self.alpha:g})"
        )

    def warning(self) -> str | None:
        """The one-line warning for stderr when the test fails, None when it passes."""
        if self.passed:
            return None
        return (
            f"warning: the residuals are {self.residual_factor:.3g}x larger than the noise model "
            f"(chi-square {self.chi2:.4g} on {self.dof} dof, p = {_p_text(self.p_value)}); "
            "try --method gls-robust (outlier poses), --model 48 (leg scales and offsets), "
            "--frame tracker (the tracker measures in its own frame), or give the real "
            "noise figures (or --noise estimate)"
        )

    def to_dict(self) -> dict[str, Any]:
        """The entry for the result JSON (all values finite)."""
        return {
            "chi2": self.chi2,
            "dof": self.dof,
            "p_value": self.p_value,
            "variance_factor": self.variance_factor,
            "residual_factor": self.residual_factor,
            "alpha": self.alpha,
            "passed": self.passed,
        }


def _p_text(p: float) -> str:
    # chdtrc underflows to exactly 0 below the smallest double: say so rather than "p = 0".
    return f"{p:.2g}" if p > 0 else "< 1e-300"


def adequacy_test(
    whitened: ArrayLike, n_parameters_effective: int, alpha: float = ALPHA
) -> Adequacy:
    """The chi-square adequacy test of whitened residuals at the fitted solution.

    Args:
        whitened: (n, 6) per-pose whitened residuals L_j^-1 r_j, or (m,) stacked
            [dimensionless]. Rows of rejected outliers must be left out by the caller.
        n_parameters_effective: identifiable parameter directions fitted (the rank of the
            whitened Jacobian after gauge fixing), not the length of theta.
        alpha: significance level; the test fails when p < alpha.

    Raises CalibError when the residuals are not finite, the shape is not (n, 6) or (m,),
    or there are no residual degrees of freedom (dof <= 0).
    """
    w = np.asarray(whitened, dtype=float)
    if w.ndim not in (1, 2) or (w.ndim == 2 and w.shape[1] != 6):
        raise CalibError(f"adequacy: whitened residuals must be (n, 6) or (m,), got {w.shape}")
    if isinstance(n_parameters_effective, bool) or not isinstance(n_parameters_effective, int):
        raise CalibError(
            f"adequacy: the effective parameter count must be an int, got "
            f"{n_parameters_effective!r}"
        )
    if n_parameters_effective < 0:
        raise CalibError(f"adequacy: negative parameter count {n_parameters_effective}")
    if not 0 < alpha < 1:
        raise CalibError(f"adequacy: alpha must lie in (0, 1), got {alpha!r}")
    if not np.all(np.isfinite(w)):
        raise CalibError("adequacy: the whitened residuals are not all finite")
    dof = int(w.size) - n_parameters_effective
    if dof <= 0:
        raise CalibError(
            f"adequacy: {w.size} residuals leave no degrees of freedom after "
            f"{n_parameters_effective} parameters; measure more poses to test the model"
        )
    return adequacy_from_chi2(float(np.sum(w**2)), dof, alpha)


def adequacy_from_chi2(chi2: float, dof: int, alpha: float = ALPHA) -> Adequacy:
    """The test from an accumulated chi-square and its degrees of freedom (dof > 0)."""
    if dof <= 0:
        raise CalibError(f"adequacy: {dof} degrees of freedom; measure more poses")
    p = float(chdtrc(dof, chi2))
    return Adequacy(
        chi2=chi2, dof=dof, p_value=p, variance_factor=chi2 / dof, passed=p >= alpha,
        alpha=float(alpha),
    )  # fmt: skip


# Residuals this far below the noise model (variance factor; residuals ~0.3x the noise)
# are not a pessimistic noise figure of a few tens of per cent: the noise figures are
# off by a large factor, or the rows are not measurements (a plan, simulated exact data).
TOO_SMALL_VARIANCE_FACTOR = 0.1


def too_small_warnings(fit: Adequacy | None, stated: bool) -> tuple[str, ...]:
    """One line when the residuals are far below a stated noise model (chi2 / dof < 0.1).

    `stated`: the noise figures were given (options or sidecar) and can weight the data;
    an assumed or estimated noise claims no level, so nothing is said then.
    """
    if fit is None or not stated or fit.variance_factor >= TOO_SMALL_VARIANCE_FACTOR:
        return ()
    return (
        f"the residuals are {fit.residual_factor:.2g}x the noise model (chi-square "
        f"{fit.chi2:.4g} on {fit.dof} dof): the noise figures are too large, or the data are "
        "not measurements (a plan, or simulated exact poses?); the std rest on those figures",
    )
