"""The hidden non-geometric terms in a run: thermal growth and backlash on the drives
(bench.sim.terms), leg compliance by the springs of mjcf.compliance under a payload; the
calibration campaign's drive commands and readings, and the identified terms set against
the truth.

The payload, its levels and the springs are bench.sim.load's. What the settled legs
deflect beyond c_i f_i (the loops' softness, the settle tolerance) is the bench's own
unmodelled deflection, reported.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bench.run.campaign import AnyMeasurements
from bench.run.config import RunConfig
from bench.sim.real import RealPlatform
from bench.sim.session import Session, Settled
from bench.sim.terms import TermCampaign, campaign_terms
from calib.estimation.result import IdentificationResult
from calib.mechanism.design import Design
from calib.mechanism.ik import leg_lengths
from calib.mechanism.rotations import quat_to_matrix
from calib.mechanism.terms import UNITS, Load, leg_forces
from calib.observations.poses import Measurements
from mjcf.options import ModelOptions

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]
# Words of SeedSequence([seed, TERMS_STREAM]): the terms' own streams, so that every other
# stream of a run (bench.run.config.SEED_STREAMS, the planner's) stays as it was.
TERMS_STREAM = 19


def term_seeds(seed: int) -> tuple[int, int]:
    """Seeds of the hidden coefficients and of the temperature sensor's noise."""
    words = np.random.SeedSequence([seed, TERMS_STREAM]).generate_state(2)
    return int(words[0]), int(words[1])


def hidden_compliance(config: RunConfig) -> Array | None:
    """The legs' hidden compliance (6,) [m/N] (None without springs), its own stream."""
    if not config.loading.active:
        return None
    return config.loading.compliance(np.random.default_rng([term_seeds(config.seed)[0], 1]))


def run_options(config: RunConfig, design: Design) -> ModelOptions:
    """The simulated machine's options: gravity, and with a payload the springs, the
    payload and the drives tuned for it (bench.sim.load)."""
    c = hidden_compliance(config)
    if c is None:
        return ModelOptions(gravity=config.gravity)
    return config.loading.options(design, c, config.gravity)


def compensated(
    config: RunConfig, result: IdentificationResult, commands: Array, p: Array, R: Array
) -> Array:
    """The identified model's commands (n, 6) [m] for poses (n, 3), (n, 3, 3), shortened by
    its identified compliance under each pose's payload (as a calibrated controller does)."""
    mass = config.loading.pose_mass(p.shape[0])
    terms = {} if result.terms is None else dict(result.terms.values)
    if mass is None or "compliance" not in terms:
        return commands
    design = result.design
    load = config.term_settings.load or Load(0.0)
    f = leg_forces(design, p, R, mass, load)
    out: Array = commands - terms["compliance"][None] * f / design.leg_scales[None]
    return out


def calibration_drive(
    config: RunConfig, session: Session, commands: Array
) -> tuple[TermCampaign | None, Array]:
    """The campaign's hidden terms (None without any) and the slide commands (n, 6) [m]
    that realise them for the nominal `commands`."""
    hidden = config.hidden_terms
    loaded = config.payload > 0
    if not (hidden.active or loaded) and not (hidden.temperature_drift > 0 and config.terms):
        return None, commands
    scales = session.platform.true.leg_scales
    campaign = campaign_terms(hidden, commands, session.home_ctrl, scales, term_seeds(config.seed))
    c = hidden_compliance(config)
    if c is not None:
        campaign = dataclasses.replace(
            campaign,
            coefficients={**campaign.coefficients, "compliance": c},
            mass=config.loading.pose_mass(commands.shape[0]),
        )
    return campaign, campaign.drive(commands)


def read_with_terms(campaign: TermCampaign | None, m: AnyMeasurements) -> AnyMeasurements:
    """The readings at the drives and the covariates recorded (`m` without terms; the
    configuration admits terms with the pose tracker only)."""
    if campaign is None or not isinstance(m, Measurements):
        return m
    return campaign.measured(m)


def unmodelled_deflection(
    campaign: TermCampaign, design: Design, settled: Settled, load: Load
) -> float:
    """Max |L_i - (L0_i + s_i q_i + c_i f_i)| [m] over the settled poses: how far the
    true `design`'s legs stand from the compliance model (the drives' readings q include
    the thermal and backlash extension the drives were commanded)."""
    c = campaign.coefficients["compliance"]
    R = quat_to_matrix(settled.quaternions)
    mass = np.zeros(len(R)) if campaign.mass is None else campaign.mass
    f = leg_forces(design, settled.positions, R, mass, load)
    L = leg_lengths(design, settled.positions, R)
    model = design.leg_offsets + design.leg_scales * settled.encoders + c * f
    return float(np.max(np.abs(L - model)))


@dataclass(frozen=True)
class TermErrors:
    """Each hidden term's per-leg coefficients (6,) against the identified ones [SI]; with
    a payload the bench's own unmodelled deflection [m] (unmodelled_deflection)."""

    rows: tuple[tuple[str, Array, Array | None], ...]
    unmodelled: float | None = None

    @classmethod
    def of(
        cls,
        campaign: TermCampaign | None,
        result: IdentificationResult,
        unmodelled: float | None = None,
    ) -> TermErrors | None:
        if campaign is None:
            return None
        found = {} if result.terms is None else dict(result.terms.values)
        names = sorted(set(campaign.coefficients) | set(found), key=list(UNITS).index)
        zero = np.zeros(6)
        rows = tuple((t, campaign.coefficients.get(t, zero), found.get(t)) for t in names)
        return cls(rows, unmodelled)

    def table(self) -> str:
        """Per term: hidden, identified and their difference, leg by leg."""
        lines = ["non-geometric terms (hidden vs identified):"]
        for term, hidden, found in self.rows:
            unit = UNITS[term]
            lines.append(f"  {term} [{unit}]  hidden: " + " ".join(f"{v:.4g}" for v in hidden))
            if found is None:
                lines.append(
                    "    not modelled (--terms): absorbed by the geometry or the residuals"
                )
                continue
            lines.append("    identified:  " + " ".join(f"{v:.4g}" for v in found))
            lines.append(f"    max |error|: {float(np.max(np.abs(found - hidden))):.3g} {unit}")
        if self.unmodelled is not None:
            lines.append(
                "  the bench's own leg deflection beyond c_i f_i under the load (loop "
                f"softness, settling): max {self.unmodelled:.3g} m"
            )
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict[str, object]:
        """The summary's entry: hidden and identified per term (lists of 6, SI), and the
        bench's unmodelled deflection [m] with a payload."""
        out: dict[str, object] = {
            t: {"hidden": h.tolist(), "identified": None if f is None else f.tolist()}
            for t, h, f in self.rows
        }
        if self.unmodelled is not None:
            out["unmodelled_deflection"] = self.unmodelled
        return out


def term_errors(
    config: RunConfig,
    platform: RealPlatform,
    hidden: TermCampaign | None,
    calibration: Settled,
    result: IdentificationResult,
) -> TermErrors | None:
    """The hidden terms against the identified, with a payload the bench's own deflection
    beyond the compliance model at the calibration poses."""
    unmodelled = None
    if hidden is not None and "compliance" in hidden.coefficients:
        load = config.term_settings.load
        if load is not None:
            unmodelled = unmodelled_deflection(hidden, platform.true, calibration, load)
    return TermErrors.of(hidden, result, unmodelled)
