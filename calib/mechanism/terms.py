"""Non-geometric terms of the leg-length model (DESIGN.md, "Non-geometric terms").

    L_i = L0_i + s_i q_i + k_i (T_i - T_ref) + h_i d_i + c_i f_i

- thermal: k_i [m/K], T_i the temperature at the pose [deg C], T_ref the reference;
- backlash: h_i [m], d_i = +1 (leg last moved outward) or -1 (inward);
- compliance: c_i [m/N], f_i the axial tension of leg i [N] holding the load in static
  equilibrium at the pose, computed with the current geometry.

Every term is linear in its six coefficients: the term's covariate z_ti (n, 6) times the
coefficient is added to the leg length, so the residual gains `sum_t c_ti z_tij` and the
Jacobian the columns `dr_ij / dc_ti = z_tij`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import CalibError, InputError, WorkspaceError
from calib.mechanism.design import N_LEGS, Design
from calib.mechanism.fk_newton import (
    evaluate,
    jacobian,
    joint_matrix,
    pivot_order,
    solve_batched,
)

Array = NDArray[np.float64]
TERMS: tuple[str, ...] = ("thermal", "backlash", "compliance")
# Result JSON keys of the coefficients, by term.
RESULT_KEYS: dict[str, str] = {
    "thermal": "leg_thermal",
    "backlash": "leg_backlash",
    "compliance": "leg_compliance",
}
UNITS: dict[str, str] = {"thermal": "m/K", "backlash": "m", "compliance": "m/N"}
DEFAULT_TEMPERATURE_REF = 20.0  # [deg C]
DEFAULT_GRAVITY = (0.0, 0.0, -9.81)  # [m/s^2], base frame
# Leg lengths the force computation compares with (fk_newton.evaluate's target): none.
_NO_TARGET = np.zeros((1, 1))
# Nominal-JSON fields of the terms (accepted next to the geometry fields).
TERM_FIELDS = frozenset({"temperature_ref", "load"})


def parse_terms(text: str | Sequence[str] | None) -> tuple[str, ...]:
    """The terms named by `text` ("thermal,backlash" or a sequence), in the canonical order."""
    if text is None:
        return ()
    names = [t.strip() for t in text.split(",")] if isinstance(text, str) else list(text)
    names = [t for t in names if t]
    unknown = [t for t in names if t not in TERMS]
    if unknown:
        raise CalibError(
            f"terms: unknown term(s) {', '.join(unknown)}; choose from {', '.join(TERMS)}"
        )
    return tuple(t for t in TERMS if t in names)


def term_parameter_names(terms: tuple[str, ...]) -> tuple[str, ...]:
    """Names of the term coefficients in parameter order, e.g. 'k_1', 'h_3', 'c_6'."""
    letter = {"thermal": "k", "backlash": "h", "compliance": "c"}
    return tuple(f"{letter[t]}_{i}" for t in terms for i in range(1, N_LEGS + 1))


@dataclass(frozen=True)
class Load:
    """The payload the legs hold: mass [kg], centre of mass (3,) in the platform frame [m],
    gravity (3,) in the base frame [m/s^2]."""

    mass: float
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gravity: tuple[float, float, float] = DEFAULT_GRAVITY


@dataclass(frozen=True)
class TermSettings:
    """What the nominal JSON says about the terms: T_ref [deg C] and the load (or None)."""

    temperature_ref: float = DEFAULT_TEMPERATURE_REF
    load: Load | None = None

    def to_dict(self) -> dict[str, Any]:
        """The nominal-JSON fields of these settings."""
        out: dict[str, Any] = {"temperature_ref": self.temperature_ref}
        if self.load is not None:
            out["load"] = {
                "mass": self.load.mass,
                "com": list(self.load.com),
                "gravity": list(self.load.gravity),
            }
        return out


def _number(source: str, name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InputError(f"{source}: field {name}: expected a finite number, got {value!r}")
    return float(value)


def _vector(source: str, name: str, value: Any) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3:
        raise InputError(f"{source}: field {name}: expected [x, y, z], got {value!r}")
    x, y, z = (_number(source, f"{name}[{k}]", v) for k, v in enumerate(value))
    return (x, y, z)


def settings_from_dict(data: Mapping[str, Any], source: str) -> TermSettings:
    """The term settings of a nominal (or result) JSON object; errors name `source`."""
    t_ref = _number(source, "temperature_ref", data.get("temperature_ref", 20.0))
    raw = data.get("load")
    if raw is None:
        return TermSettings(t_ref)
    if not isinstance(raw, dict) or "mass" not in raw:
        raise InputError(f'{source}: field load: expected {{"mass": kg, "com": [x, y, z]}}')
    unknown = sorted(set(raw) - {"mass", "com", "gravity"})
    if unknown:
        raise InputError(f"{source}: field load: unknown field(s) {', '.join(unknown)}")
    mass = _number(source, "load.mass", raw["mass"])
    if mass < 0:
        raise InputError(f"{source}: field load.mass: negative mass {mass!r} kg")
    com = _vector(source, "load.com", raw.get("com", [0.0, 0.0, 0.0]))
    gravity = _vector(source, "load.gravity", raw.get("gravity", list(DEFAULT_GRAVITY)))
    return TermSettings(t_ref, Load(mass, com, gravity))


@dataclass(frozen=True, eq=False)
class Covariates:
    """What a campaign recorded besides poses and encoders (CSV columns), per pose.

    Attributes:
        temperature: (n, 6) T_i [deg C] (one sensor `temp` repeated over the legs), or None.
        direction: (n, 6) d_i, +1 outward, -1 inward (`dir1..dir6`), or None.
        mass: (n,) payload mass [kg] (`mass`), or None.
        temperature_columns: the CSV column(s) the temperature came from.
    """

    temperature: Array | None = None
    direction: Array | None = None
    mass: Array | None = None
    temperature_columns: str = "temp"

    def subset(self, rows: ArrayLike) -> Covariates:
        """The covariates at the given row indices (or boolean mask)."""
        idx = np.asarray(rows)
        return Covariates(
            None if self.temperature is None else self.temperature[idx],
            None if self.direction is None else self.direction[idx],
            None if self.mass is None else self.mass[idx],
            self.temperature_columns,
        )

    @property
    def empty(self) -> bool:
        """True when no covariate was recorded."""
        return self.temperature is None and self.direction is None and self.mass is None


@dataclass(frozen=True, eq=False)
class TermCoefficients:
    """Identified (or hidden) term coefficients: (6,) per term present [SI]."""

    terms: tuple[str, ...]
    values: Mapping[str, Array] = field(default_factory=dict)

    def vector(self) -> Array:
        """The coefficients in parameter order (6 per term)."""
        if not self.terms:
            return np.zeros(0)
        return np.concatenate([np.asarray(self.values[t], dtype=float) for t in self.terms])

    @staticmethod
    def from_vector(terms: tuple[str, ...], x: ArrayLike) -> TermCoefficients:
        """Coefficients from a vector (6 per term, parameter order)."""
        v = np.asarray(x, dtype=float)
        return TermCoefficients(
            terms, {t: v[N_LEGS * k : N_LEGS * (k + 1)].copy() for k, t in enumerate(terms)}
        )

    def to_dict(self) -> dict[str, Any]:
        """The result JSON keys: `terms` and `leg_<term>` lists."""
        out: dict[str, Any] = {"terms": list(self.terms)}
        for t in self.terms:
            out[RESULT_KEYS[t]] = [float(v) for v in self.values[t]]
        return out


def leg_forces(design: Design, p: Array, R: Array, mass: Array, load: Load) -> Array:
    """Axial leg tensions f (n, 6) [N] holding the load in static equilibrium.

    sum_i f_i u_i = m g and sum_i f_i (R a_i) x u_i = (R r) x m g (moments about p), i.e.
    J_x^T f = w with J_x rows [u_i, (R a_i) x u_i]; p (n, 3), R (n, 3, 3), mass (n,) [kg].
    The systems of all poses are built and solved together in the poses-last layout of
    calib.mechanism.fk_newton (evaluate, jacobian, solve_batched): a fraction of the time
    of numpy's per-matrix solve.
    WorkspaceError when J_x is singular at a pose (no static equilibrium).
    """
    n = p.shape[0]
    Rt = np.ascontiguousarray(np.moveaxis(R, 0, -1))  # (3, 3, n)
    legs = evaluate(joint_matrix(design.platform_joints), design.base_joints, p.T, Rt, _NO_TARGET)
    M = np.empty((N_LEGS, N_LEGS + 1, n))  # [J_x^T | w] (6, 7, n)
    M[:, :N_LEGS] = jacobian(legs).transpose(1, 0, 2)
    g = np.asarray(load.gravity)
    weight = M[:3, N_LEGS]
    np.multiply(g[:, None], mass[None], out=weight)
    lever = np.einsum("k,cks->cs", np.asarray(load.com), Rt)  # R r (3, n)
    M[3, N_LEGS] = lever[1] * weight[2] - lever[2] * weight[1]
    M[4, N_LEGS] = lever[2] * weight[0] - lever[0] * weight[2]
    M[5, N_LEGS] = lever[0] * weight[1] - lever[1] * weight[0]
    # Equations in the pivot order of the first pose: few row exchanges for the others.
    out: Array = solve_batched(M[pivot_order(M[:, :N_LEGS, 0])])[:, 0].T
    if not np.all(np.isfinite(out)):
        row = int(np.argmin(np.all(np.isfinite(out), axis=1)))
        raise WorkspaceError(
            f"leg forces: the legs cannot hold the load at pose {row + 1} (J_x singular)"
        )
    return out


def pose_masses(covariates: Covariates | None, settings: TermSettings, n: int) -> Array | None:
    """(n,) payload mass per pose: the `mass` column, else the nominal's load, else None."""
    if covariates is not None and covariates.mass is not None:
        return covariates.mass
    if settings.load is not None:
        return np.full(n, settings.load.mass)
    return None


def covariate_matrix(
    terms: tuple[str, ...],
    covariates: Covariates | None,
    settings: TermSettings,
    design: Design,
    p: Array,
    R: Array,
) -> Array:
    """Z (n, 6, len(terms)): each term's covariate per leg at poses (p, R) in the base frame.

    Thermal T_i - T_ref [K], backlash d_i [-], compliance f_i [N] with the current geometry.
    """
    n = p.shape[0]
    mass = pose_masses(covariates, settings, n) if "compliance" in terms else None
    forces = None if mass is None else leg_forces(design, p, R, mass, settings.load or Load(0.0))
    return term_covariates(terms, covariates, settings, n, forces)


def term_covariates(
    terms: tuple[str, ...],
    covariates: Covariates | None,
    settings: TermSettings,
    n: int,
    forces: Array | None = None,
) -> Array:
    """Z (n, 6, len(terms)) of n poses (covariate_matrix), the leg forces (n, 6) [N] of
    the load given (None: not known, no compliance)."""
    Z = np.zeros((n, N_LEGS, len(terms)))
    for k, term in enumerate(terms):
        temperature = None if covariates is None else covariates.temperature
        direction = None if covariates is None else covariates.direction
        if term == "thermal" and temperature is not None:
            Z[..., k] = temperature - settings.temperature_ref
        elif term == "backlash" and direction is not None:
            Z[..., k] = direction
        elif term == "compliance" and forces is not None:
            Z[..., k] = forces
        else:  # check_covariates refuses such data first, naming the column
            raise InputError(f"term {term}: its covariate is not measured")
    return Z


def check_covariates(
    terms: tuple[str, ...],
    covariates: Covariates | None,
    settings: TermSettings,
    source: str,
    forces: Array | None = None,
    varying: bool = True,
) -> None:
    """CalibError naming the column and what to measure, unless every term's covariate is
    present and (with `varying`, for identifying it) varies on every leg; a campaign the
    identified terms are applied to needs the columns only."""
    cov = covariates or Covariates()
    for term in terms:
        if term == "thermal":
            if cov.temperature is None:
                raise CalibError(
                    f"{source}: --terms thermal needs a column temp (or temp1..temp6): "
                    "record the leg temperature [deg C] at every pose"
                )
            spread = np.ptp(cov.temperature, axis=0)
            if varying and not np.all(spread > 0):
                leg = int(np.argmin(spread > 0)) + 1
                col = "temp" if cov.temperature_columns == "temp" else f"temp{leg}"
                raise CalibError(
                    f"{source}: --terms thermal: column {col} does not vary (one temperature): "
                    "the thermal growth needs poses measured at different temperatures "
                    "(record the campaign through a warm-up)"
                )
        elif term == "backlash":
            if cov.direction is None:
                raise CalibError(
                    f"{source}: --terms backlash needs columns dir1..dir6: record each leg's "
                    "direction of approach (+1 outward, -1 inward) at every pose"
                )
            for i in range(N_LEGS if varying else 0):
                if not (np.any(cov.direction[:, i] > 0) and np.any(cov.direction[:, i] < 0)):
                    raise CalibError(
                        f"{source}: --terms backlash: column dir{i + 1} has one direction "
                        f"only: approach leg {i + 1} from both sides (outward and inward)"
                    )
        elif term == "compliance":
            if cov.mass is None and settings.load is None:
                raise CalibError(
                    f"{source}: --terms compliance needs the load: a column mass [kg] or "
                    'the nominal\'s "load": {"mass": kg, "com": [x, y, z]}'
                )
            if forces is not None and varying:
                spread = np.ptp(forces, axis=0)
                scale = float(np.max(np.abs(forces))) if forces.size else 0.0
                flat = spread <= 1e-9 * max(scale, 1e-300)
                if np.any(flat) or scale == 0.0:
                    leg = int(np.argmax(flat)) + 1
                    raise CalibError(
                        f"{source}: --terms compliance: the force of leg {leg} does not vary "
                        "from pose to pose (column mass or the nominal's load): measure with "
                        "different payloads or poses that load the legs differently"
                    )


def coefficients_from_dict(data: Mapping[str, Any]) -> TermCoefficients | None:
    """The identified terms of a result JSON object (checked by calib.files.result_check),
    or None when it models none."""
    if "terms" not in data:
        return None
    terms = parse_terms(list(data["terms"]))
    return TermCoefficients(terms, {t: np.array(data[RESULT_KEYS[t]], dtype=float) for t in terms})
