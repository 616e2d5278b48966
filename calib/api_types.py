"""The types of calib's public API (calib.api): what a user hands in and gets back.

The choices are enums, checked once at the API's boundary (`as_frame`, `as_method`,
`as_parameter_model`, `as_tracker`: a plain string or int is accepted and turned into the enum, a
wrong one is an InputError naming the argument); the files read are small frozen records
that remember where they came from, so every message names the file.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from enum import IntEnum, StrEnum
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from calib.errors import InputError
from calib.estimation.result import IdentificationResult
from calib.files.atomic import atomic_write_text
from calib.mechanism import design as geometry
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.chains.pus_design import PusDesign, pus_design
from calib.mechanism.chains.rss_design import RssDesign, rss_design
from calib.mechanism.terms import TermCoefficients, TermSettings
from calib.observations.noise import sigma_value
from calib.observations.points import PointMeasurements
from calib.observations.poses import Measurements
from calib.observations.tracker import Tracker as Tracker  # defined with the other kinds
from calib.warning_records import WarningRecord

Array = NDArray[np.float64]


class Frame(StrEnum):
    """The frame a tracker measures in: the base frame, or its own (frames identified too)."""

    BASE = "base"
    TRACKER = "tracker"


class Method(StrEnum):
    """The estimators (calib.estimation.methods)."""

    GLS = "gls"
    GLS_ROBUST = "gls-robust"
    PAPER = "paper"


class ParameterModel(IntEnum):
    """The parameters identified: UPS joints (36), + leg offsets (42), + leg scales (48);
    PUS joints, rail directions and rod lengths (54), + drive scales (60); RSS (66)."""

    JOINTS = 36
    OFFSETS = 42
    SCALES = 48
    PUS = 54
    PUS_SCALES = 60
    RSS = 66

    @property
    def literal(self) -> geometry.Model:
        """The value as the UPS kinematics modules type it (InputError for a chain model)."""
        if self > 48:
            raise InputError(f"model: {int(self)} is a PUS or RSS model, not a UPS one")
        return geometry.as_model(int(self))

    @property
    def names(self) -> tuple[str, ...]:
        """The parameter names in theta order ('a1x', ..., 'L0_1', ..., 's_6'; chains:
        calib.mechanism.chains' names, e.g. 'e3t1')."""
        if self > 48:
            design = pus_design() if self < 66 else rss_design()
            return chains_of(design, int(self)).parameter_names()
        return geometry.parameter_names(self.literal)


E = TypeVar("E", Frame, Tracker, Method)


def _choice(kind: type[E], what: str, value: str) -> E:
    try:
        return kind(value)
    except ValueError:
        allowed = ", ".join(repr(v.value) for v in kind)
        raise InputError(f"{what}: expected one of {allowed}, got {value!r}") from None


def as_frame(value: Frame | str) -> Frame:
    """`value` as a Frame ('base' or 'tracker'); InputError otherwise."""
    return _choice(Frame, "frame", value)


def as_tracker(value: Tracker | str) -> Tracker:
    """`value` as a Tracker ('pose' or 'points'); InputError otherwise."""
    return _choice(Tracker, "tracker", value)


def as_method(value: Method | str) -> Method:
    """`value` as a Method ('gls', 'gls-robust' or 'paper'); InputError otherwise."""
    return _choice(Method, "method", value)


def as_parameter_model(value: ParameterModel | int) -> ParameterModel:
    """`value` as a ParameterModel (36, 42, 48, 54, 60, 66); InputError otherwise."""
    if isinstance(value, bool) or not isinstance(value, int) or value not in set(ParameterModel):
        raise InputError(
            f"model: expected 36, 42, 48 (UPS), 54, 60 (PUS) or 66 (RSS), got {value!r}"
        )
    return ParameterModel(value)


@dataclass(frozen=True)
class Noise:
    """The noise to weight by, as `calib identify`'s options give it.

    A sigma left None comes from the measurement file's sidecar, else from the assumed
    tracker (the std are then scaled by the a-posteriori variance factor); `estimate`
    estimates all of them from the residuals (REML variance components; no sigma given).

    Attributes:
        position: tracker position sigma per coordinate [m] (a point tracker's per point
            coordinate). rotation: tracker orientation sigma [rad] (pose trackers only).
        encoder: encoder sigma per leg [m]. estimate: estimate the sigmas instead.
    """

    position: float | None = None
    rotation: float | None = None
    encoder: float | None = None
    estimate: bool = False

    def __post_init__(self) -> None:
        for name in ("position", "rotation", "encoder"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, sigma_value(f"noise {name}", value))

    @property
    def sigmas(self) -> tuple[float | None, float | None, float | None]:
        """(position, rotation, encoder), None where not given."""
        return self.position, self.rotation, self.encoder

    @property
    def complete(self) -> bool:
        """Every sigma given: no sidecar needed."""
        return all(v is not None for v in self.sigmas)


UpsDesign = geometry.Design


@dataclass(frozen=True, eq=False)
class Design:
    """A geometry file read: the hexapod's kinematic geometry and, for a point tracker, the
    targets on its platform.

    Attributes:
        geometry: the joints, leg offsets and scales, stroke (calib.mechanism.design.Design),
            or a PUS or RSS machine's (calib.mechanism.chains).
        targets: (m, 3) target points in the platform frame [m], or None.
        source: the file it was read from (messages name it).
        settings: the non-geometric terms' reference temperature and load (nominal JSON
            "temperature_ref", "load"; calib.mechanism.terms).
        terms: the identified term coefficients of a result, or None.
    """

    geometry: geometry.Design | PusDesign | RssDesign
    targets: Array | None = None
    source: str = "design"
    settings: TermSettings = field(default_factory=TermSettings)
    terms: TermCoefficients | None = None

    def __post_init__(self) -> None:
        if self.targets is None:
            return
        targets = np.array(self.targets, dtype=float)
        if targets.ndim != 2 or targets.shape[1] != 3 or not len(targets):
            raise InputError(f"{self.source}: targets: expected shape (m, 3), got {targets.shape}")
        if not np.all(np.isfinite(targets)):
            raise InputError(f"{self.source}: targets: non-finite value")
        targets.setflags(write=False)
        object.__setattr__(self, "targets", targets)

    def ups_geometry(self, what: str) -> UpsDesign:
        """The UPS geometry, or InputError naming the file, its architecture and `what`
        (the command) that takes UPS geometry only so far."""
        if isinstance(self.geometry, geometry.Design):
            return self.geometry
        kind = "PUS" if isinstance(self.geometry, PusDesign) else "RSS"
        raise InputError(
            f"{self.source}: architecture {kind}: {what} takes UPS geometry only so far"
        )

    def require_targets(self, why: str) -> Array:
        """The targets, or InputError naming the file and `why` they are needed."""
        if self.targets is None:
            raise InputError(
                f"{self.source}: no field targets: {why} (platform frame, m), one [x, y, z] "
                "per measured target"
            )
        return self.targets


@dataclass(frozen=True, eq=False)
class Data:
    """A measurement file read (pose or point data, by its header) with its sidecar.

    Attributes:
        values: the poses (calib.observations.poses.Measurements) or points
            (calib.observations.points.PointMeasurements), metadata from the sidecar.
        source: the CSV it was read from (messages and reports name it).
    """

    values: Measurements | PointMeasurements
    source: str = "measurements"

    @property
    def tracker(self) -> Tracker:
        return Tracker.POINTS if isinstance(self.values, PointMeasurements) else Tracker.POSE

    def __len__(self) -> int:
        return len(self.values)


def as_design(value: Design | geometry.Design | PusDesign | RssDesign) -> Design:
    """`value` as a Design (a bare geometry of any architecture has no targets)."""
    if isinstance(value, Design):
        return value
    if isinstance(value, geometry.Design | PusDesign | RssDesign):
        return Design(value)
    raise InputError(
        f"design: expected calib.Design or calib.mechanism.design.Design, got {value!r}"
    )


def as_data(value: Data | Measurements | PointMeasurements) -> Data:
    """`value` as Data (measurements built in memory are named "measurements")."""
    if isinstance(value, Data):
        return value
    if isinstance(value, Measurements | PointMeasurements):
        return Data(value)
    raise InputError(
        f"measurements: expected calib.Data (read_measurements) or measurements, got {value!r}"
    )


def json_text(content: dict[str, Any]) -> str:
    """The text calib's command lines write for a JSON object (strict: no NaN)."""
    return json.dumps(content, indent=2, allow_nan=False) + "\n"


@dataclass(frozen=True, eq=False)
class Result:
    """An identification (or registration) result: the result JSON and what it rests on.

    Attributes:
        content: the result JSON object (DESIGN.md), as `to_json` writes it.
        design: the identified geometry (and targets).
        warnings: what the user must see (calib.warning_records), also in content (a
            result read from a file has only the messages, in content["warnings"]).
        summary: what `calib identify` or `calib register` prints (lines).
        identification: the full estimate (covariances, residuals, trace) when identified
            in this process; None for a result read from a file.
        notes: what the user should know of the inputs taken (e.g. the noise weighed by
            was the result's own); the command line prints them as `note:` lines.
    """

    content: dict[str, Any]
    design: Design
    warnings: tuple[WarningRecord, ...] = ()
    summary: str = ""
    identification: IdentificationResult | None = field(default=None)
    notes: tuple[str, ...] = ()

    def to_json(self, path: str | Path) -> None:
        """Write the result JSON atomically: the bytes the command line writes."""
        atomic_write_text(path, json_text(self.content))


@dataclass(frozen=True, eq=False)
class Report:
    """A validation on held-out poses (`calib validate`).

    Attributes:
        content: the validation JSON object, as `to_json` writes it.
        warnings: what the user must see (calib.warning_records), also in content.
        summary: the before/after table and the adequacy line `calib validate` prints.
        notes: what the user should know of the inputs taken (`note:` lines).
    """

    content: dict[str, Any]
    warnings: tuple[WarningRecord, ...] = ()
    summary: str = ""
    notes: tuple[str, ...] = ()

    def to_json(self, path: str | Path) -> None:
        """Write the validation JSON atomically: the bytes `calib validate --out` writes."""
        atomic_write_text(path, json_text(self.content))
