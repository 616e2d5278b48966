"""`calib plan` on a PUS or RSS nominal: D-optimal poses from the chain observation model.

The candidates and information blocks of calib.planning.chain_information (a pose
tracker in the base frame), the exchange of calib.planning.exchange on the D criterion,
compared with random sets of the same size from the same candidates. The plan CSV holds
the poses and the nominal's actuator commands q1..q6 (m for PUS carriages, rad for RSS
motors); `--evaluate` scores a plan or measurement CSV's poses (base frame) the same way.
The translation box defaults to bench measure's, +-10 % of the platform radius.
"""

from __future__ import annotations

import argparse
import math
from typing import Any, TextIO

import numpy as np

from calib.errors import InputError
from calib.estimation.chain_procedure import ACTUATOR_UNITS, nominal_chains
from calib.files.chain_json import chain_design_from_dict
from calib.files.plan_csv import METADATA_KEY
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.rotations import quat_to_matrix
from calib.observations.noise import PoseNoise
from calib.observations.poses import read_csv, to_csv_text, write_campaign
from calib.planning.candidates import PoseSet
from calib.planning.chain_information import (
    chain_candidates,
    chain_information_blocks,
    chain_measurements,
)
from calib.planning.exchange import ExchangeOptions, criterion_value, exchange_design

Array = np.ndarray
DEFAULT_MODELS = {"PUS": 54, "RSS": 66}
_REACH = 0.1  # of the platform radius: bench measure's box


def plan_chain_nominal(
    args: argparse.Namespace, data: Any, noise: Any, paths: list[Any], out: TextIO
) -> None:
    """Plan or evaluate for the PUS or RSS nominal `data` (module doc); InputError on
    options that do not apply, before any work."""
    design = chain_design_from_dict(data, str(args.nominal))
    chains = _chains(args, design)
    if not isinstance(noise, PoseNoise):
        raise InputError("--tracker points: a PUS or RSS nominal plans for a pose tracker only")
    noise.require_weighting()
    least = math.ceil(chains.model / 6)
    for k in args.poses or ():
        if k < least or k > args.candidates:
            raise InputError(
                f"--poses {k}: needs {least} to {args.candidates} poses (model {chains.model}, "
                f"6 residuals per pose; --candidates {args.candidates})"
            )
    rng = np.random.default_rng(args.seed)
    radius = float(np.max(np.linalg.norm(chains.platform_joints, axis=1)))
    translation = _REACH * radius if args.translation is None else args.translation
    box = f"+-{translation:g} m, +-{args.rotation:g} rad about home"
    candidates = chain_candidates(chains, args.candidates, translation, args.rotation, rng)
    B = chain_information_blocks(chains, candidates, noise)
    unit = ACTUATOR_UNITS[chains.architecture]
    out.write(
        f"nominal {args.nominal}: {chains.architecture}, model {chains.model}, frame base, "
        f"pose tracker, criterion D, seed {args.seed}\n{len(candidates)} candidates in the box "
        f"{box}; noise: position {noise.sigma_position:g} m, orientation "
        f"{noise.sigma_rotation:g} rad, encoders {noise.sigma_encoder:g} {unit}; "
        f"{args.random_sets} random sets per size\n"
    )
    if args.evaluate is not None:
        _evaluate(args, chains, noise, B, rng, out)
        return
    options = ExchangeOptions(restarts=args.restarts)
    plans = [exchange_design(B, k, "d", rng, options) for k in args.poses]
    for k, plan, path in zip(args.poses, plans, paths, strict=True):
        median = float(np.median(_random_criteria(B, k, args.random_sets, rng)))
        out.write(
            f"{k} poses: D criterion {plan.criterion:.4g} (random sets' median {median:.4g}, "
            f"{median / plan.criterion:.3g}x)\n"
        )
        poses = candidates.subset(plan.indices)
        meta = {
            METADATA_KEY: {
                "architecture": chains.architecture, "model": chains.model, "seed": args.seed,
                "poses": k, "criterion": "d", "box": {"translation": translation,
                "rotation": args.rotation}, "candidates": len(candidates),
                "exchange_criterion": plan.criterion, "random_median": median,
            }
        }  # fmt: skip
        write_campaign(path, to_csv_text(chain_measurements(chains, poses)), meta)
        out.write(f"wrote {path} (q in {unit})\n")


def _chains(args: argparse.Namespace, design: Any) -> ChainSet:
    if args.frame != "base" or args.criterion != "d" or args.terms:
        raise InputError(
            "--frame tracker, --criterion a and --terms: not planned for a PUS or RSS "
            "nominal yet (base frame, criterion d)"
        )
    kind = "PUS" if type(design).__name__ == "PusDesign" else "RSS"
    model = DEFAULT_MODELS[kind] if args.model is None else args.model
    return nominal_chains(design, model, str(args.nominal))


def _random_criteria(B: Array, size: int, count: int, rng: np.random.Generator) -> Array:
    """The D criterion of `count` random `size`-pose sets of the candidates."""
    n = B.shape[0]
    return np.array(
        [criterion_value(B, np.sort(rng.choice(n, size, replace=False)), "d") for _ in range(count)]
    )


def _evaluate(
    args: argparse.Namespace,
    chains: ChainSet,
    noise: PoseNoise,
    B: Array,
    rng: np.random.Generator,
    out: TextIO,
) -> None:
    m = read_csv(args.evaluate, metadata=False)
    poses = PoseSet(m.positions, quat_to_matrix(m.quaternions))
    size = len(poses)
    if size < math.ceil(chains.model / 6):
        raise InputError(
            f"{args.evaluate}: {size} poses cannot determine the {chains.model} parameters"
        )
    mine = chain_information_blocks(chains, poses, noise)
    value = criterion_value(mine, np.arange(size), "d")
    line = f"evaluate {args.evaluate}: {size} poses, D criterion {value:.4g}"
    if size <= B.shape[0]:
        median = float(np.median(_random_criteria(B, size, args.random_sets, rng)))
        line += f" (random sets of the candidates: median {median:.4g}, {median / value:.3g}x)"
    out.write(line + "\n")
