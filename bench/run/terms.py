"""The hidden thermal growth and backlash in a run (bench.sim.terms): the calibration
campaign's drive commands and readings, and the identified terms set against the truth."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bench.run.campaign import AnyMeasurements
from bench.run.config import RunConfig
from bench.sim.session import Session
from bench.sim.terms import TermCampaign, campaign_terms
from calib.estimation.result import IdentificationResult
from calib.mechanism.terms import UNITS
from calib.observations.poses import Measurements

Array = NDArray[np.float64]
# Words of SeedSequence([seed, TERMS_STREAM]): the terms' own streams, so that every other
# stream of a run (bench.run.config.SEED_STREAMS, the planner's) stays as it was.
TERMS_STREAM = 19


def term_seeds(seed: int) -> tuple[int, int]:
    """Seeds of the hidden coefficients and of the temperature sensor's noise."""
    words = np.random.SeedSequence([seed, TERMS_STREAM]).generate_state(2)
    return int(words[0]), int(words[1])


def calibration_drive(
    config: RunConfig, session: Session, commands: Array
) -> tuple[TermCampaign | None, Array]:
    """The campaign's hidden terms (None without any) and the slide commands (n, 6) [m]
    that realise them for the nominal `commands`."""
    hidden = config.hidden_terms
    if not hidden.active and not (hidden.temperature_drift > 0 and config.terms):
        return None, commands
    scales = session.platform.true.leg_scales
    campaign = campaign_terms(hidden, commands, session.home_ctrl, scales, term_seeds(config.seed))
    return campaign, campaign.drive(commands)


def read_with_terms(campaign: TermCampaign | None, m: AnyMeasurements) -> AnyMeasurements:
    """The readings at the drives and the covariates recorded (`m` without terms; the
    configuration admits terms with the pose tracker only)."""
    if campaign is None or not isinstance(m, Measurements):
        return m
    return campaign.measured(m)


@dataclass(frozen=True)
class TermErrors:
    """Each hidden term's per-leg coefficients (6,) against the identified ones [SI]."""

    rows: tuple[tuple[str, Array, Array | None], ...]

    @classmethod
    def of(cls, campaign: TermCampaign | None, result: IdentificationResult) -> TermErrors | None:
        if campaign is None:
            return None
        found = {} if result.terms is None else dict(result.terms.values)
        names = sorted(set(campaign.coefficients) | set(found), key=list(UNITS).index)
        zero = np.zeros(6)
        return cls(tuple((t, campaign.coefficients.get(t, zero), found.get(t)) for t in names))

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
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict[str, object]:
        """The summary's entry: hidden and identified per term (lists of 6, SI)."""
        return {
            t: {"hidden": h.tolist(), "identified": None if f is None else f.tolist()}
            for t, h, f in self.rows
        }
