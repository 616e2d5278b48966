"""What a sweep on a PUS or RSS machine takes (bench.sweep.config dispatches here once).

The chain sweep identifies the chain set's model (54 or 60 for PUS, 66 for RSS) from a
pose tracker, in the base frame (GLS and the paper's per-chain method) or in the
tracker's frame (GLS; the paper's method takes base-frame poses on chain machines). The
options of UPS-only features (point trackers, the non-geometric terms, loads, leg-offset
errors) are refused by name, one line each.
"""

from __future__ import annotations

from typing import Any, Protocol

from bench.sim.chain_parameters import Chains, nominal_chains
from bench.sim.chain_real import ChainErrors
from calib.errors import InputError
from calib.estimation.chain_procedure import CHAIN_MODELS
from calib.mechanism.design import check_model

ARCHITECTURES: tuple[str, ...] = ("UPS", "PUS", "RSS")
# (field, option, the value that means "not asked for"): UPS-only so far.
_UPS_ONLY: tuple[tuple[str, str, Any], ...] = (
    ("tracker", "--tracker", "pose"),
    ("terms", "--terms", ""),
    ("thermal", "--thermal", 0.0),
    ("backlash", "--backlash", 0.0),
    ("temperature_drift", "--temperature-drift", 0.0),
    ("payload", "--payload", 0.0),
    ("leg_stiffness", "--leg-stiffness", 0.0),
    ("offset_sigma", "--offset-error", 0.0),
)


class ChainSweep(Protocol):
    """The fields of a bench.sweep.config.SweepConfig this module reads."""

    @property
    def architecture(self) -> str: ...
    @property
    def model(self) -> int: ...
    @property
    def frame(self) -> str: ...
    @property
    def joint_sigma(self) -> float: ...
    @property
    def scale_sigma(self) -> float: ...


def check_architecture(name: str) -> str:
    """`name` as ARCHITECTURES spells it (upper case); InputError naming the option."""
    kind = str(name).upper()
    if kind not in ARCHITECTURES:
        raise InputError(f"--architecture: expected ups, pus or rss, got {name!r}")
    return kind


def check_ups_model(model: int) -> None:
    """InputError when a UPS sweep is given a chain model (or any other number)."""
    if model in (m for models in CHAIN_MODELS.values() for m in models):
        raise InputError(
            f"--model: {model} is a PUS or RSS model; --architecture ups takes 36, 42 or 48"
        )
    check_model(model)


def check_chain_sweep(config: ChainSweep) -> None:
    """InputError naming the first option a chain sweep does not take (module doc)."""
    kind, label = config.architecture, config.architecture.lower()
    allowed = CHAIN_MODELS[kind]
    if config.model not in allowed:
        raise InputError(
            f"--model: {config.model} is not a model of {kind} chains; --architecture "
            f"{label} takes --model {' or '.join(map(str, allowed))}"
        )
    for name, option, idle in _UPS_ONLY:
        if getattr(config, name) != idle:
            raise InputError(f"{option}: not supported with --architecture {label} yet")
    if config.scale_sigma > 0 and config.model != 60:
        raise InputError(
            f"--scale-error: the {config.model}-parameter {kind} model has no drive scales; "
            + ("use --model 60" if kind == "PUS" else "RSS motors are read in rad, unscaled")
        )
    chain_errors(config)


def nominal(config: ChainSweep) -> Chains:
    """The nominal chains of the sweep's architecture and model."""
    return nominal_chains(config.architecture, config.model)


def chain_errors(config: ChainSweep) -> ChainErrors:
    """The hidden-error model of every draw (bench.sim.chain_real)."""
    return ChainErrors(joint_sigma=config.joint_sigma, scale_sigma=config.scale_sigma)


def minimum_chain_poses(config: ChainSweep) -> int:
    """One pose more than a chain's parameters (9 or 10 for PUS, 11 for RSS)."""
    return len(nominal(config).chain_indices(0)) + 1


def chain_estimators(config: ChainSweep) -> tuple[str, ...]:
    """The paper's method against GLS in the base frame; GLS alone in the tracker frame."""
    return ("paper", "gls") if config.frame == "base" else ("gls",)
