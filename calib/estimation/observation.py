"""What a measurement is, to the estimators: the observation model.

An instrument (a pose tracker, a point tracker, later others) is described by what the
one estimation pipeline (calib.estimation.core, robust, honest, registration, validation,
calib.statistics.noise_estimate and fisher) needs of it at the current estimate:

- the residuals (n, d) [m], their Jacobian (n, d, P) in the unknowns (the geometry theta,
  then the instrument's nuisance unknowns), the lower Cholesky factors of their
  per-pose covariance (n, d, d) and the whitened residuals and Jacobian (`Linearised`);
- the start estimate, the update of an estimate by a step (P,), the gauge basis
  (P, p) of the steps that keep the nominal's gauge (None: no gauge), the estimate moved
  into that gauge and the result's instrument fields there;
- the names of the unknowns, the columns of the instrument's frame (what registration
  fits), the distinct poses it needs, the variance components of its noise, the per-leg
  trend test of its residuals.

Implementations: calib.estimation.pose_model.PoseObservations (full poses, the
inverse-kinematic residual of calib.estimation.problem) and
calib.estimation.point_problem.PointObservations (reflector points, the forward problem).
Their kinematic dependence is narrow: the leg residuals and their derivatives in the pose
and in theta (calib.mechanism.ik), and the forward kinematics.
"""

from __future__ import annotations

from typing import Any, Protocol, Self, TypeVar

import numpy as np
from numpy.typing import NDArray

from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.design import Design

Array = NDArray[np.float64]
E = TypeVar("E")
N = TypeVar("N")


class Linearised(Protocol):
    """An observation model at one estimate (module docstring)."""

    @property
    def residuals(self) -> Array: ...
    @property
    def jacobian(self) -> Array: ...
    @property
    def cholesky(self) -> Array: ...
    @property
    def whitened(self) -> Array: ...
    @property
    def whitened_jacobian(self) -> Array: ...


class ObservationModel(Protocol[E, N]):
    """One campaign of one instrument under one noise model, for the estimators.

    E is the estimate (geometry and the instrument's unknowns), N the noise model.
    Attributes: reference (the nominal design whose gauge is kept: a UPS Design, or the
    nominal chains of any kind), model (36/42/48, 54/60, 66),
    noise (what the residuals are weighted by), source (names the data in errors).
    """

    @property
    def reference(self) -> Design | ChainSet: ...
    @property
    def model(self) -> int: ...
    @property
    def noise(self) -> N: ...
    @property
    def source(self) -> str: ...

    def __len__(self) -> int: ...

    @property
    def names(self) -> tuple[str, ...]:
        """The unknowns' names, theta's first (P)."""
        ...

    @property
    def what(self) -> str:
        """The data named in identifiability errors."""
        ...

    @property
    def instrument_unknowns(self) -> int:
        """Columns after theta (frames, targets): P - model."""
        ...

    def frame_columns(self) -> slice | None:
        """The columns of the instrument's frame (what registration fits with the geometry
        fixed), None when the data are in the base frame."""
        ...

    def linearise(self, estimate: E, previous: Linearised | None = None) -> Linearised:
        """The problem at `estimate`; `previous` (at a nearby estimate) may warm-start it."""
        ...

    def update(self, estimate: E, step: Array) -> E:
        """The estimate after an increment (P,)."""
        ...

    def gauge_basis(self) -> Array | None:
        """(P, p) steps that keep the reference's gauge, None when every direction is free."""
        ...

    def regauge(self, estimate: E, previous: Linearised | None = None) -> tuple[E, Linearised]:
        """The estimate in the reference's gauge (exact) and the problem there."""
        ...

    def start(self) -> E:
        """The start estimate from the data and the reference alone."""
        ...

    def result_fields(self, estimate: E, covariance: Array) -> dict[str, Any]:
        """The IdentificationResult fields of the estimate (the design, and the
        instrument's unknowns: frames, their covariance, targets and their std) from the
        full (P, P) covariance."""
        ...

    def weighting_note(self) -> str:
        """The result's first note: the data and the noise they are weighted by."""
        ...

    def divergence_hint(self) -> str:
        """What a step that reduces nothing says about the data."""
        ...

    def check_poses(self) -> None:
        """IdentifiabilityError when the data have too few distinct poses for the model."""
        ...

    def subset(self, rows: NDArray[np.intp]) -> Self:
        """The same model on the poses `rows`."""
        ...

    def with_noise(self, noise: N) -> Self:
        """The same model weighted by another noise."""
        ...

    def cofactors(self, lin: Linearised) -> Array:
        """(k, n, d, d) Q with C_j = sum_k sigma_k^2 Q_kj: the noise's variance components."""
        ...

    def noise_from_sigmas(self, sigma: Array) -> N:
        """The noise of the component sigmas (k,) (CalibError when it cannot weight)."""
        ...

    def trend_test(self) -> bool:
        """Whether these data can carry the per-leg trend test at all."""
        ...

    def trends(self, estimate: E, alpha: float) -> tuple[str, ...]:
        """Per-leg messages where the residuals follow the displacement or carry an offset."""
        ...


def free_unknowns(obs: ObservationModel[Any, Any]) -> int:
    """The identifiable unknowns: P less the gauge directions."""
    U = obs.gauge_basis()
    return obs.model + obs.instrument_unknowns if U is None else U.shape[1]


def mahalanobis2(lin: Linearised) -> Array:
    """Squared Mahalanobis norms d_j^2 (n,) of the pose residuals."""
    out: Array = np.sum(lin.whitened**2, axis=1)
    return out
