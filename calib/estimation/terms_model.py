"""The non-geometric terms (calib.mechanism.terms) as an extension of any observation model.

A base model (calib.estimation.observation) that takes an additive leg length e (n, 6)
[m], `L_i = L0_i + s_i q_i + e_i`, and gives the derivative of its residuals in the leg
lengths, dr/dL (n, d, 6), is extended by the term coefficients: e = sum_t c_ti z_tij and
the Jacobian gains the columns `dr/dc_ti = dr/dL_i z_ti` (pose data: dr/dL is the
identity, so leg i's row only; point data: through the forward kinematics). Unknowns:
[theta (model), coefficients (6 per term), the base model's other unknowns]. The
estimators, registration, noise estimate and bound of the one core take the extension
as they take its base.

The compliance covariate, the leg force f_ij, is recomputed at the poses of the current
estimate at every linearisation (for point data the poses follow the legs, so the forces
and the forward kinematics are iterated to their fixed point); its Jacobian column holds
f there (the neglected part, `c_i df_ij/d(theta, pose)`, is of relative size c f / L,
~1e-5 for 10 um of deflection on a 1 m leg): the iteration's fixed point is still the
exact least-squares solution, since the residuals are evaluated exactly.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Generic, Protocol, Self, TypeVar

import numpy as np
from numpy.typing import NDArray

from calib.estimation.observation import Linearised, ObservationModel
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.design import N_LEGS, Design
from calib.mechanism.terms import (
    Covariates,
    Load,
    TermCoefficients,
    TermSettings,
    pose_masses,
    term_covariates,
    term_parameter_names,
)

Array = NDArray[np.float64]


E = TypeVar("E")
N = TypeVar("N")
# Rounds of leg forces and forward kinematics for point data with compliance: each shrinks
# the force's error by ~c df/dx (1e-5), so two reach round-off; the rest are a margin.
_FORCE_ROUNDS = 6


@dataclass(frozen=True)
class TermModel:
    """The terms to identify and the settings their covariates need."""

    terms: tuple[str, ...]
    settings: TermSettings = field(default_factory=TermSettings)

    @property
    def size(self) -> int:
        """Coefficients: 6 per term."""
        return N_LEGS * len(self.terms)


class LegLengthModel(ObservationModel[E, N], Protocol[E, N]):
    """An observation model that takes an additive leg length (module docstring)."""

    @property
    def covariates(self) -> Covariates | None: ...
    @property
    def poses_follow_lengths(self) -> bool: ...

    def linearise(
        self, estimate: E, previous: Linearised | None = None, leg_offset: Array | None = None
    ) -> Linearised: ...
    def covariate_poses(self, estimate: E, lin: Linearised | None) -> tuple[Array, Array]: ...
    def load_forces(
        self, estimate: E, lin: Linearised | None, mass: Array, load: Load
    ) -> Array | None: ...
    def leg_jacobian(self, estimate: E, lin: Linearised) -> Array | None: ...
    def check_poses(self, extra: int = 0) -> None: ...
    def trends(
        self, estimate: E, alpha: float, leg_offset: Array | None = None
    ) -> tuple[str, ...]: ...


def term_lengths(Z: Array, coefficients: Array) -> Array:
    """The leg length the terms add (n, 6) [m]: sum_t c_ti Z_ti."""
    c = coefficients.reshape(Z.shape[2], N_LEGS)
    out: Array = np.einsum("nit,ti->ni", Z, c)
    return out


def term_jacobian(Z: Array) -> Array:
    """dL/dc (n, 6, 6 * terms): column 6t + i holds Z[:, i, t] on leg i's row."""
    n, _, nt = Z.shape
    J = np.zeros((n, N_LEGS, N_LEGS * nt))
    for t in range(nt):
        for i in range(N_LEGS):
            J[:, i, N_LEGS * t + i] = Z[:, i, t]
    return J


@dataclass(frozen=True, eq=False)
class TermEstimate(Generic[E]):
    """The base model's estimate and the term coefficients (6 per term) [SI]."""

    base: E
    coefficients: Array


@dataclass(frozen=True, eq=False)
class TermLinearisation:
    """The extended problem at one estimate: the base's at the term lengths, the
    covariates Z (n, 6, terms), dr/dL (n, d, 6; None: the identity) and the model size.
    The Jacobians are formed when asked (a step's cost needs the residuals only)."""

    base: Linearised
    covariates: Array
    leg_jacobian: Array | None
    model: int

    @property
    def residuals(self) -> Array:
        return self.base.residuals

    @property
    def cholesky(self) -> Array:
        return self.base.cholesky

    @property
    def whitened(self) -> Array:
        return self.base.whitened

    @cached_property
    def term_columns(self) -> Array:
        """dr/dc (n, d, 6 * terms)."""
        J = term_jacobian(self.covariates)
        return J if self.leg_jacobian is None else self.leg_jacobian @ J

    @cached_property
    def jacobian(self) -> Array:
        m, J = self.model, self.base.jacobian
        return np.concatenate([J[..., :m], self.term_columns, J[..., m:]], axis=-1)

    @cached_property
    def whitened_jacobian(self) -> Array:
        m, W = self.model, self.base.whitened_jacobian
        Wt = np.asarray(np.linalg.solve(self.cholesky, self.term_columns), dtype=np.float64)
        return np.concatenate([W[..., :m], Wt, W[..., m:]], axis=-1)


@dataclass(frozen=True, eq=False)
class TermObservations(Generic[E, N]):
    """A base observation model extended by the terms `tm` (module docstring)."""

    base: LegLengthModel[E, N]
    tm: TermModel

    @property
    def reference(self) -> Design | ChainSet:
        return self.base.reference

    @property
    def model(self) -> int:
        return self.base.model

    @property
    def noise(self) -> N:
        return self.base.noise

    @property
    def source(self) -> str:
        return self.base.source

    @property
    def what(self) -> str:
        return self.base.what

    def __len__(self) -> int:
        return len(self.base)

    @property
    def names(self) -> tuple[str, ...]:
        names, m = self.base.names, self.model
        return names[:m] + term_parameter_names(self.tm.terms) + names[m:]

    @property
    def instrument_unknowns(self) -> int:
        return self.base.instrument_unknowns + self.tm.size

    def frame_columns(self) -> slice | None:
        columns = self.base.frame_columns()
        k = self.tm.size
        return None if columns is None else slice(columns.start + k, columns.stop + k)

    def covariates_at(self, estimate: E, lin: Linearised | None) -> Array:
        """Z (n, 6, terms) at the poses of `estimate` (`lin`: the base problem there)."""
        n, tm, covariates = len(self.base), self.tm, self.base.covariates
        forces = None
        # Only the leg forces depend on the pose; the base model gives them (its statics).
        mass = pose_masses(covariates, tm.settings, n) if "compliance" in tm.terms else None
        if mass is not None:
            forces = self.base.load_forces(estimate, lin, mass, tm.settings.load or Load(0.0))
        return term_covariates(tm.terms, covariates, tm.settings, n, forces)

    def _linearise(self, estimate: TermEstimate[E], warm: Linearised | None) -> TermLinearisation:
        base, c = estimate.base, estimate.coefficients
        follow = self.base.poses_follow_lengths and "compliance" in self.tm.terms
        Z = self.covariates_at(base, warm if follow else None)
        lin = self.base.linearise(base, warm, term_lengths(Z, c))
        for _ in range(_FORCE_ROUNDS if follow else 0):
            moved = self.covariates_at(base, lin)
            change = float(np.max(np.abs(term_lengths(moved - Z, c)), initial=0.0))
            Z = moved
            lin = self.base.linearise(base, lin, term_lengths(Z, c))
            if change <= 1e-15:
                break
        return TermLinearisation(lin, Z, self.base.leg_jacobian(base, lin), self.model)

    def linearise(
        self, estimate: TermEstimate[E], previous: Linearised | None = None
    ) -> TermLinearisation:
        warm = previous.base if isinstance(previous, TermLinearisation) else previous
        return self._linearise(estimate, warm)

    def update(self, estimate: TermEstimate[E], step: Array) -> TermEstimate[E]:
        m, k = self.model, self.tm.size
        base_step = np.concatenate([step[:m], step[m + k :]])
        return TermEstimate(
            self.base.update(estimate.base, base_step), estimate.coefficients + step[m : m + k]
        )

    @cached_property
    def _basis(self) -> Array | None:
        U = self.base.gauge_basis()
        if U is None:
            return None
        # Leg lengths do not move with the gauge: the coefficients are free directions.
        m, k, p = self.model, self.tm.size, U.shape[1]
        out = np.zeros((U.shape[0] + k, p + k))
        out[:m, :p] = U[:m]
        out[m + k :, :p] = U[m:]
        out[m : m + k, p:] = np.eye(k)
        return out

    def gauge_basis(self) -> Array | None:
        return self._basis

    def regauge(
        self, estimate: TermEstimate[E], previous: Linearised | None = None
    ) -> tuple[TermEstimate[E], TermLinearisation]:
        warm = previous.base if isinstance(previous, TermLinearisation) else previous
        moved, lin = self.base.regauge(estimate.base, warm)
        found = TermEstimate(moved, estimate.coefficients)
        return found, self._linearise(found, lin)

    def start(self) -> TermEstimate[E]:
        return TermEstimate(self.base.start(), np.zeros(self.tm.size))

    def result_fields(self, estimate: TermEstimate[E], covariance: Array) -> dict[str, Any]:
        """The base's fields (from its rows of the covariance), parameter_std over theta
        and the coefficients, the coefficients and their settings."""
        m, k = self.model, self.tm.size
        rows = np.r_[0:m, m + k : covariance.shape[0]]
        fields = self.base.result_fields(estimate.base, covariance[np.ix_(rows, rows)])
        fields["parameter_std"] = np.sqrt(np.diag(covariance[: m + k, : m + k]))
        fields["terms"] = TermCoefficients.from_vector(self.tm.terms, estimate.coefficients)
        fields["term_settings"] = self.tm.settings
        return fields

    def weighting_note(self) -> str:
        return f"{self.base.weighting_note()}; terms modelled: {', '.join(self.tm.terms)}"

    def divergence_hint(self) -> str:
        return self.base.divergence_hint() + " (and the terms)"

    def check_poses(self) -> None:
        self.base.check_poses(len(self.tm.terms))

    def subset(self, rows: NDArray[np.intp]) -> Self:
        return dataclasses.replace(self, base=self.base.subset(rows))

    def with_noise(self, noise: N) -> Self:
        return dataclasses.replace(self, base=self.base.with_noise(noise))

    def cofactors(self, lin: Linearised) -> Array:
        return self.base.cofactors(lin.base if isinstance(lin, TermLinearisation) else lin)

    def noise_from_sigmas(self, sigma: Array) -> N:
        return self.base.noise_from_sigmas(sigma)

    def trend_test(self) -> bool:
        return self.base.trend_test()

    def trends(self, estimate: TermEstimate[E], alpha: float) -> tuple[str, ...]:
        if not self.trend_test():
            return ()
        Z = self.linearise(estimate).covariates
        return self.base.trends(estimate.base, alpha, term_lengths(Z, estimate.coefficients))
