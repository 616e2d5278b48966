"""What `calib identify` does with pose data of a PUS or RSS machine.

The same steps as calib.estimation.procedure for UPS, on the chain observation model
(calib.estimation.chain_model) through the one core: the model checked against the
nominal's architecture, distinct poses, readings outside the stroke, the noise (given,
from the sidecar, assumed, or estimated by REML of the model's components), GLS or
gls-robust or the paper's per-chain method (base frame; calib.estimation.chain_paper), then
the honest-uncertainty step (adequacy, variance factor, trends).
Poses in the base frame (no gauge: every chain's block is identifiable, DESIGN.md) or a
target's in the tracker's frame (both frames identified too, in the gauge of
calib.estimation.chain_gauge).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from calib.errors import CalibError, ConvergenceError, InputError
from calib.estimation.chain_model import ChainEstimate, ChainObservations
from calib.estimation.chain_paper import identify_chains_paper
from calib.estimation.core import identify, unconverged
from calib.estimation.honest import honest_step
from calib.estimation.methods import ASSUMED_NOISE
from calib.estimation.noise_source import NoiseChoice, choice_kind
from calib.estimation.paper import SolverOptions, check_distinct_poses
from calib.estimation.result import IdentificationResult
from calib.estimation.robust import RobustOptions, robust_fit
from calib.files.textfile import csv_line
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.chains.pus_design import PusDesign
from calib.mechanism.chains.rss_design import RssDesign
from calib.mechanism.design import N_LEGS
from calib.observations.noise import PoseNoise
from calib.observations.plausibility import (
    PLAUSIBLE_LENGTH_MISMATCH,
    duplicate_warnings,
    exact_fit_warning,
    stroke_warnings,
)
from calib.observations.poses import Measurements
from calib.statistics.adequacy import adequacy_test
from calib.statistics.noise_estimate import (
    COMPONENTS,
    START,
    UNITS,
    ComponentEstimate,
    estimate_model_noise,
)
from calib.warning_records import WarningCode, records

ChainDesign = PusDesign | RssDesign
# The parameter models of each chain architecture (DESIGN.md "Other architectures").
CHAIN_MODELS = {"PUS": (54, 60), "RSS": (66,)}
ACTUATOR_UNITS = {"PUS": "m", "RSS": "rad"}
CHAIN_METHODS = ("gls", "gls-robust", "paper")


def architecture_name(design: ChainDesign) -> str:
    """'PUS' or 'RSS'."""
    return "PUS" if isinstance(design, PusDesign) else "RSS"


def nominal_chains(nominal: ChainDesign, model: int, source: str = "nominal") -> ChainSet:
    """The nominal's chains with `model`; CalibError naming both when they do not fit."""
    kind = architecture_name(nominal)
    allowed = CHAIN_MODELS[kind]
    if model not in allowed:
        raise CalibError(
            f"model: {model} does not fit the nominal's architecture {kind} ({source}); "
            f"{kind} takes --model {' or '.join(map(str, allowed))}"
        )
    return chains_of(nominal, model)


def identify_chain_measurements(
    nominal: ChainDesign,
    measurements: Measurements,
    model: int,
    method: str,
    noise: NoiseChoice[PoseNoise],
    source: str = "measurements",
    frame: str = "base",
    nominal_source: str = "nominal",
) -> IdentificationResult[Any]:
    """Guard the data, identify by `method` (CHAIN_METHODS), report honestly (module doc);
    `nominal_source` names the nominal's file in the model's error."""
    chains = nominal_chains(nominal, model, nominal_source)
    kind = chains.architecture
    if method not in CHAIN_METHODS:
        raise CalibError(
            f"method: {method} is not supported for {kind} machines yet; choose from "
            + ", ".join(CHAIN_METHODS)
        )
    if method == "paper" and frame != "base":
        raise CalibError(
            f"method: paper on a {kind} machine takes poses in the base frame (--frame base); "
            "in the tracker frame use gls or gls-robust"
        )
    check_distinct_poses(measurements, model // N_LEGS, source)
    if frame == "base":
        check_chains_consistent(chains, measurements, source)
    weights, notes = noise.noise, [noise.origin]
    obs = ChainObservations(chains, measurements, weights, frame == "tracker", source)
    if noise.estimate:
        start = np.array([START.sigma_position, START.sigma_rotation, START.sigma_encoder])
        units = UNITS if kind == "PUS" else (*UNITS[:2], ("urad", 1e6))
        found = ComponentEstimate(
            *estimate_model_noise(obs.with_noise(START), start), COMPONENTS, units
        )
        weights, notes = found.noise, [found.describe()]
        obs = obs.with_noise(weights)
    result = _identified(obs, method, source)
    if result.adequacy is None and method == "paper":  # the test at its own solution
        w = obs.linearise(ChainEstimate(chains_of(result.design, model))).whitened
        result = dataclasses.replace(
            result, adequacy=adequacy_test(w, model) if w.size > model else None
        )
    outside = stroke_warnings(nominal, measurements.encoders, ACTUATOR_UNITS[kind])
    warnings = list(records(WarningCode.STROKE, outside))
    warnings += records(WarningCode.DUPLICATE_ROWS, duplicate_warnings(measurements))
    warnings += result.warnings
    result, more, warnings = honest_step(
        obs, ChainEstimate(chains_of(result.design, model), result.frames),
        dataclasses.replace(result, warnings=tuple(warnings)), method, frame, noise,
        ASSUMED_NOISE, (), exact_fit_warning(len(measurements), model),
    )  # fmt: skip
    return dataclasses.replace(
        result,
        notes=tuple(notes + more) + result.notes if method != "paper" else result.notes,
        warnings=tuple(warnings),
        noise_origin=choice_kind(noise),
    )


def check_chains_consistent(chains: ChainSet, m: Measurements, source: str) -> None:
    """InputError naming the first line and leg whose rod, at the measured pose and
    actuator reading, is further than PLAUSIBLE_LENGTH_MISMATCH of its length from
    closing the loop: a wrong unit (mm, degrees), column order, file or nominal, not a
    geometric error (real ones are a few per mille of a rod)."""
    rods = chains.rod_lengths(m.encoders)
    mismatch = np.abs(chains.residuals(m.positions, m.rotations, m.encoders)) / rods
    bad = np.argwhere(mismatch > PLAUSIBLE_LENGTH_MISMATCH)
    if bad.size:
        row, leg = int(bad[0, 0]), int(bad[0, 1])
        unit = ACTUATOR_UNITS[chains.architecture]
        raise InputError(
            f"{source}: line {csv_line(row)}, column q{leg + 1}: the rod of leg {leg + 1} "
            f"misses its platform joint by {mismatch[row, leg]:.0%} of its length at the "
            f"measured pose ({bad.shape[0]} of {m.encoders.size} readings off by more than "
            f"{PLAUSIBLE_LENGTH_MISMATCH:.0%}): actuators in {unit}? wrong column order, "
            "file or nominal, or poses in the tracker's frame (--frame tracker)?"
        )


def _identified(obs: ChainObservations, method: str, source: str) -> IdentificationResult[Any]:
    """The converged result of `method`, or ConvergenceError naming the file."""
    try:
        if method == "gls":
            result = identify(obs, SolverOptions())
        elif method == "paper":
            result = identify_chains_paper(obs.reference, obs.measurements)
        else:
            result = robust_fit(obs, SolverOptions(), RobustOptions())
        why = unconverged(result)
        if why is None:
            return result
    except ConvergenceError as exc:
        why = str(exc)
    raise ConvergenceError(f"{source}: {why}; no result written") from None
