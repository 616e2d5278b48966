"""The chain set of a design of any architecture, with its parameter model."""

from __future__ import annotations

from calib.errors import DesignError
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.pus_design import PusDesign
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.chains.rss_design import RssDesign
from calib.mechanism.chains.ups import UpsChains
from calib.mechanism.design import Design, as_model

# The smallest model of each architecture: joints and rod (leg) lengths, no drive scales.
DEFAULT_MODELS = {"UPS": 36, "PUS": 54, "RSS": 66}
# What each architecture's actuators read (DESIGN.md "Other architectures"), and the unit
# reports give an actuator figure in (its sigma, an error): micro of the SI unit.
ACTUATOR_UNITS = {"UPS": "m", "PUS": "m", "RSS": "rad"}
_REPORTED = {"m": "um", "rad": "urad"}


def reported_actuator_unit(architecture: str) -> str:
    """ "um" for actuators read in m (UPS legs, PUS carriages), "urad" in rad (RSS motors)."""
    return _REPORTED[ACTUATOR_UNITS[architecture]]


def chains_of(design: Design | PusDesign | RssDesign, model: int | None = None) -> ChainSet:
    """UPS (36, 42, 48), PUS (54, 60) or RSS (66) chains of `design`; None: the smallest."""
    if isinstance(design, Design):
        return UpsChains(design, as_model(36 if model is None else model))
    if isinstance(design, PusDesign):
        return PusChains(design, 54 if model is None else model)
    if isinstance(design, RssDesign):
        return RssChains(design, 66 if model is None else model)
    raise DesignError(f"not a design: {type(design).__name__}")
