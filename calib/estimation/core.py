"""The one estimation core: Gauss-Newton GLS on any observation model, and its result.

Every instrument (calib.estimation.observation) is solved by the same loop: whitened
residuals and Jacobian at the current estimate (each pose's residual vector whitened by
its covariance, re-evaluated at the estimate), the Gauss-Newton step minimising
sum_j r_j^T C_j^-1 r_j in the gauge subspace U (the iterates then stay exactly in the
gauge of the nominal design), halved while it raises the cost. The covariance reported
is the inverse Fisher information at the solution, `U (U^T F U)^-1 U^T` with a gauge:
it attains the Cramer-Rao bound.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any, Generic, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError, ConvergenceError
from calib.estimation.least_squares import normal_equations_step, qr_step
from calib.estimation.observation import Linearised, ObservationModel, free_unknowns
from calib.estimation.paper import SolverOptions
from calib.estimation.result import IdentificationResult, IterationRecord, Status
from calib.statistics.adequacy import Adequacy, adequacy_test
from calib.statistics.rank import check_rank, gauge_fixed_covariance
from calib.warning_records import WarningRecord

Array = NDArray[np.float64]
E = TypeVar("E")
# Step halvings before giving up: 2^-30 of a Gauss-Newton step is round-off.
MAX_HALVINGS = 30


@dataclass(frozen=True, eq=False)
class Solution(Generic[E]):
    """Where Gauss-Newton ended: the estimate, how, the trace and the problem there."""

    estimate: E
    status: Status
    trace: tuple[IterationRecord, ...]
    lin: Linearised


@dataclass(frozen=True)
class Fit:
    """How a result was reached, for its assembly (finish).

    Attributes:
        method: the estimator's name ("gls", "gls-robust").
        status, trace: of the iterations.
        inliers: the rows the covariance and adequacy use (None: all).
        outliers: rows rejected (0-based). notes, warnings: added to the result's.
    """

    method: str
    status: Status
    trace: tuple[IterationRecord, ...]
    inliers: NDArray[np.intp] | None = None
    outliers: tuple[int, ...] = ()
    notes: tuple[str, ...] = ()
    warnings: tuple[WarningRecord, ...] = ()


class Whitened(Protocol):
    """A whitened system (a Linearised)."""

    @property
    def whitened(self) -> Array: ...
    @property
    def whitened_jacobian(self) -> Array: ...


def weighted_system(
    lin: Whitened, U: Array | None, P: int, rows: Array | None
) -> tuple[Array, Array]:
    """Whitened residuals (nd,) and the gauge-reduced Jacobian (nd, P or U's columns),
    times the pose weights `rows` (nd,) when given."""
    w = lin.whitened.reshape(-1)
    A = lin.whitened_jacobian.reshape(-1, P)
    if U is not None:
        A = A @ U
    if rows is None:
        return w, A
    return w * rows, A * rows[:, None]


def gauss_newton_step(
    w: Array, A: Array, U: Array | None, before_qr: Callable[[], object] | None = None
) -> tuple[Array, float]:
    """The Gauss-Newton step minimising |w + A step|^2, in the full parameters (through
    the gauge basis U when given), and its norm; A has full column rank (checked).

    The refined normal equations where they are safe (calib.estimation.least_squares),
    else QR after `before_qr` (the rank check: a normal-equations step certifies it).
    """
    step = normal_equations_step(A, w)
    if step is None:
        if before_qr is not None:
            before_qr()
        step = qr_step(A, w)
    if U is not None:
        step = U @ step
    return step, float(np.linalg.norm(step))


def gauss_newton(
    obs: ObservationModel[E, Any],
    start: E,
    options: SolverOptions,
    weights: Array | None = None,
    basis: Array | None = None,
) -> Solution[E]:
    """Iterate weighted GLS steps from `start`; optional per-pose weights (n,) in [0, 1].

    `start` must satisfy the reference's gauge (the nominal does, and so does every
    estimate this returns). `basis` (P, p) replaces the gauge basis (registration: only
    the instrument's columns move). Checks identifiability on the first linearisation,
    naming the lost directions.
    """
    U = obs.gauge_basis() if basis is None else basis
    P = len(obs.names)
    lin = obs.linearise(start)
    rows = None if weights is None else np.repeat(np.sqrt(weights), lin.residuals.shape[1])
    estimate = start
    trace: list[IterationRecord] = []
    status = Status.MAX_ITERATIONS
    previous = np.inf
    for it in range(1, options.max_iter + 1):
        w, A = weighted_system(lin, U, P, rows)
        # The first system is checked for rank unless the normal equations certify it
        # (cond(A) <= ~1e7, three orders inside the rank tolerance's 1e10).
        check = partial(check_rank, A, obs.names, obs.what, U) if it == 1 else None
        step, step_norm = gauss_newton_step(w, A, U, check)
        if not np.isfinite(step_norm):
            raise ConvergenceError(
                f"identification diverged at iteration {it}: the step is not finite"
            )
        cost = float(w @ w)
        trace.append(
            IterationRecord(it, float(np.sqrt(np.mean(lin.residuals**2))), step_norm, cost)
        )
        estimate, lin = _accepted_step(obs, estimate, lin, step, cost, rows, options, it)
        if options.stop(step_norm, previous):
            status = Status.CONVERGED
            break
        previous = step_norm
    return Solution(estimate, status, tuple(trace), lin)


def _accepted_step(
    obs: ObservationModel[E, Any],
    estimate: E,
    current: Linearised,
    step: Array,
    cost: float,
    rows: Array | None,
    options: SolverOptions,
    iteration: int,
) -> tuple[E, Linearised]:
    """The full step, or the largest halving of it that does not raise the cost.

    The cost is the one the step minimises: residuals whitened by the current covariance
    (the iteration re-evaluates the covariance after the step). Gauss-Newton takes full
    steps on data that fit; halving only engages when the data are far from the model
    (swapped columns, a wrong nominal), where a full step could leave the domain of the
    design (a negative leg offset, a degenerate pose).
    """
    t = 1.0
    last = ""
    for _ in range(MAX_HALVINGS):
        try:
            trial = obs.update(estimate, t * step)
            lin = obs.linearise(trial, current)
            w = np.linalg.solve(current.cholesky, lin.residuals[..., None])[..., 0].reshape(-1)
            if rows is not None:
                w = w * rows
            new_cost = float(w @ w)
        except CalibError as exc:
            last, new_cost = f" ({exc})", np.inf
        # Near the solution round-off makes the cost wobble at the 1e-12 level.
        small = t * float(np.linalg.norm(step)) <= options.xtol
        if np.isfinite(new_cost) and (new_cost <= cost * (1.0 + 1e-9) or small):
            return trial, lin
        t *= 0.5
    raise ConvergenceError(
        f"identification diverged at iteration {iteration}: no fraction of the step reduces "
        f"the residuals{last}; {obs.divergence_hint()}"
    )


def register(obs: ObservationModel[E, Any], start: E, options: SolverOptions) -> Solution[E]:
    """Registration: Gauss-Newton on the instrument's frame columns only, the geometry
    (and any other unknown) held at `start`'s; ConvergenceError naming the likely causes
    when no step reduces the residuals."""
    columns = obs.frame_columns()
    if columns is None:
        raise CalibError(f"{obs.source}: registration needs data in the tracker's frame")
    try:
        return gauss_newton(obs, start, options, basis=np.eye(len(obs.names))[:, columns])
    except ConvergenceError as exc:
        raise ConvergenceError(
            f"{obs.source}: registration diverged ({exc}); swapped or mislabelled encoder "
            "columns, or a wrong geometry?"
        ) from None


def solve(
    obs: ObservationModel[E, Any],
    options: SolverOptions,
    weights: Array | None = None,
    start: E | None = None,
) -> Solution[E]:
    """GLS from `start` (default the model's own start), in the gauge of the reference."""
    found = gauss_newton(obs, obs.start() if start is None else start, options, weights)
    return regauged(obs, found)


def regauged(obs: ObservationModel[E, Any], found: Solution[E]) -> Solution[E]:
    """The solution moved exactly into the reference's gauge (round-off away from the steps')."""
    estimate, lin = obs.regauge(found.estimate, found.lin)
    return Solution(estimate, found.status, found.trace, lin)


def finish(
    obs: ObservationModel[E, Any], estimate: E, fit: Fit, lin: Linearised | None = None
) -> IdentificationResult[Any]:
    """The result at `estimate` (`lin`: the problem there, when at hand): covariance =
    inverse Fisher information over the inlier rows, gauge-fixed with a gauge."""
    lin = obs.linearise(estimate) if lin is None else lin
    keep = np.arange(len(obs)) if fit.inliers is None else fit.inliers
    cov, s = covariance_at(obs, lin, keep)
    unknowns = free_unknowns(obs)
    w = lin.whitened[keep].reshape(-1)
    adequacy = adequacy_test(w, unknowns) if w.size > unknowns else None
    rms = float(np.sqrt(np.mean(lin.residuals[keep] ** 2)))
    return assemble(obs, estimate, fit, Assembly(cov, s, lin.residuals, rms, adequacy))


def covariance_at(
    obs: ObservationModel[E, Any], lin: Linearised, rows: NDArray[np.intp] | None = None
) -> tuple[Array, Array]:
    """The covariance (P, P) of the unknowns from the poses `rows` (None: all) of `lin`
    (the problem at an estimate): the inverse Fisher information, `U (U^T F U)^-1 U^T`
    with the model's gauge; and the whitened Jacobian's singular values.
    IdentifiabilityError names the directions the poses do not determine."""
    W = lin.whitened_jacobian if rows is None else lin.whitened_jacobian[rows]
    A = W.reshape(-1, len(obs.names))
    return gauge_fixed_covariance(A, obs.names, obs.source, obs.gauge_basis())


@dataclass(frozen=True, eq=False)
class Assembly:
    """What a solution's result holds beyond its Fit.

    Attributes:
        covariance: (P, P) of the unknowns (gauge-fixed). singular: the whitened
        Jacobian's singular values (the condition number). residuals: (n, d) [m].
        residual_rms: over the inlier rows [m]. adequacy: the test, None without dof.
    """

    covariance: Array
    singular: Array
    residuals: Array
    residual_rms: float
    adequacy: Adequacy | None


def assemble(
    obs: ObservationModel[E, Any], estimate: E, fit: Fit, found: Assembly
) -> IdentificationResult[Any]:
    """The IdentificationResult of any observation model (dense or chunked solutions);
    the model's result_fields may give parameter_std (theta's by default)."""
    model, cov, s, adequacy = obs.model, found.covariance, found.singular, found.adequacy
    fields = obs.result_fields(estimate, cov)
    std = fields.pop("parameter_std", None)
    return IdentificationResult(
        model=model,
        method=fit.method,
        status=fit.status,
        iterations=len(fit.trace),
        residual_rms=found.residual_rms,
        parameter_std=np.sqrt(np.diag(cov[:model, :model])) if std is None else std,
        covariance=cov[:model, :model],
        condition_number=float(s.max() / s.min()),
        residuals=found.residuals,
        trace=fit.trace,
        outliers=fit.outliers,
        notes=(
            obs.weighting_note(),
            "model adequacy: no residual degrees of freedom"
            if adequacy is None
            else adequacy.describe(),
            *fit.notes,
        ),
        adequacy=adequacy,
        warnings=fit.warnings,
        **fields,
    )


def unconverged(result: IdentificationResult) -> str | None:
    """Why `result` is no solution, for a one-line error (None when it converged)."""
    if result.status == Status.CONVERGED:
        return None
    return (
        f"{result.method} identification did not converge in {result.iterations} "
        f"iterations (last step {result.trace[-1].step_norm:.3g}, condition number "
        f"{result.condition_number:.3g})"
    )


def identify(
    obs: ObservationModel[E, Any], options: SolverOptions, weights: Array | None = None
) -> IdentificationResult[Any]:
    """GLS from the model's start to the result in the gauge (method "gls")."""
    found = solve(obs, options, weights)
    return finish(obs, found.estimate, Fit("gls", found.status, found.trace), found.lin)
