"""The Gauss-Newton step's solver: refined normal equations as accurate as QR where the
conditioning allows them, QR where it does not."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import IdentifiabilityError
from calib.estimation.core import gauss_newton_step
from calib.estimation.least_squares import normal_equations_step, qr_step
from calib.statistics.rank import check_rank

EPS = float(np.finfo(float).eps)
NAMES = tuple(f"x{k}" for k in range(66))


def _system(cond: float, residual: float, seed: int) -> tuple[np.ndarray, np.ndarray, float]:
    """A (600, 66) with condition number `cond`, w = -A x + a residual orthogonal to A's
    range of relative size `residual`, and the perturbation bound of the least-squares
    solution eps (cond + cond^2 |r| / (|A| |x|)) (Golub and Van Loan 5.3.8)."""
    rng = np.random.default_rng(seed)
    m, k = 600, 66
    Q, _ = np.linalg.qr(rng.normal(size=(m, k + 1)))
    V, _ = np.linalg.qr(rng.normal(size=(k, k)))
    s = np.geomspace(1.0, 1.0 / cond, k)
    A = (Q[:, :k] * s) @ V.T
    x = rng.normal(size=k)
    r = Q[:, k] * residual * np.linalg.norm(A @ x)
    bound = EPS * (cond + cond**2 * np.linalg.norm(r) / (s[0] * np.linalg.norm(x)))
    return A, -(A @ x) + r, bound


@pytest.mark.parametrize(("cond", "residual"), [(1e2, 1e-3), (1e4, 1e-3), (1e5, 0.0)])
def test_normal_equations_step_is_as_accurate_as_lstsq(cond: float, residual: float) -> None:
    A, w, bound = _system(cond, residual, 3)
    reference = np.linalg.lstsq(A, -w, rcond=None)[0]
    step = normal_equations_step(A, w)
    assert step is not None
    # Both solutions sit within the perturbation bound of the exact one (times 10 for
    # the dimension-dependent constants).
    error = np.linalg.norm(step - reference) / np.linalg.norm(reference)
    assert error <= 10 * bound, (error, bound)


def test_ill_conditioned_systems_take_the_qr_step_after_the_rank_check() -> None:
    A, w, _ = _system(1e8, 1e-3, 4)
    assert normal_equations_step(A, w) is None
    checked: list[bool] = []
    step, norm = gauss_newton_step(w, A, None, lambda: checked.append(True))
    assert checked == [True]
    np.testing.assert_array_equal(step, qr_step(A, w))
    assert norm == np.linalg.norm(step)


def test_a_certified_step_skips_the_rank_check() -> None:
    A, w, _ = _system(1e4, 1e-3, 6)
    checked: list[bool] = []
    step, _ = gauss_newton_step(w, A, None, lambda: checked.append(True))
    assert not checked
    np.testing.assert_array_equal(step, normal_equations_step(A, w))


def test_rank_deficient_systems_are_not_certified() -> None:
    """A zero column makes A^T A singular: the Cholesky fails (or its condition is
    infinite), so the caller's rank check runs before any QR step."""
    A, w, _ = _system(1e2, 0.0, 5)
    A[:, 7] = 0.0
    assert normal_equations_step(A, w) is None
    with pytest.raises(IdentifiabilityError, match="1 unidentifiable parameter direction"):
        gauss_newton_step(w, A, None, lambda: check_rank(A, NAMES, "test"))
