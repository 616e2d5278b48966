"""The paper's per-chain method in the tracker's frame: alternate registration and chains.

The per-chain split needs platform poses in the base frame, and in the tracker's frame
those depend on the two measuring frames that all chains share. Block coordinate
descent restores the split: register the frames with the geometry fixed, convert the
measured poses into the base frame, solve the six chains (the paper's method), move the
result into the gauge; repeat until the geometry changes by less than the tolerance.
The reported parameter std are the per-chain ones with the frames taken as known, so
they are optimistic; the GLS method identifies both jointly (see calib.estimation.paper).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from calib.estimation.gauge import design_in_gauge, frames_in_gauge, gauge_transforms
from calib.estimation.paper import SolverOptions, check_distinct_poses, identify_chains
from calib.estimation.pose_model import register_frames
from calib.estimation.result import IdentificationResult, IterationRecord, Status
from calib.mechanism.design import Design, Model, chain_size, check_model
from calib.mechanism.frames import platform_in_base
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements

# Block coordinate descent converges linearly; a few hundred rounds reach round-off on
# the designs tested (the rate is set by how strongly frames and joints correlate).
MAX_ROUNDS = 300


def identify_paper_tracker(
    nominal: Design,
    measurements: Measurements,
    model: Model,
    noise: PoseNoise,
    options: SolverOptions | None = None,
) -> IdentificationResult:
    """The paper's method with the frames registered in alternation (module docstring)."""
    opts = options or SolverOptions()
    check_model(model)
    # Once: a rigid change of frame keeps distinct poses distinct, so the rounds below
    # solve the chains directly from the converted poses (calib.estimation.paper.identify_chains).
    check_distinct_poses(measurements, chain_size(model))
    frames = register_frames(nominal, measurements, noise).frames
    design = nominal
    theta = nominal.to_theta(model)
    trace: list[IterationRecord] = []
    status = Status.MAX_ITERATIONS
    previous = np.inf
    for k in range(1, MAX_ROUNDS + 1):
        p, R = platform_in_base(frames, measurements.positions, measurements.rotations)
        result = identify_chains(design, p, R, measurements.encoders, model, opts)
        # Into the nominal's gauge (calib.estimation.core.regauged), frames and joints together.
        G, H = gauge_transforms(result.design, nominal)
        design = design_in_gauge(result.design, G, H)
        frames = register_frames(
            design, measurements, noise, opts, frames_in_gauge(frames, G, H)
        ).frames
        new_theta = design.to_theta(model)
        change = float(np.linalg.norm(new_theta - theta))
        theta = new_theta
        trace.append(
            IterationRecord(k, result.residual_rms, change, float(np.sum(result.residuals**2)))
        )
        if opts.stop(change, previous):
            status = Status.CONVERGED
            break
        previous = change
    return dataclasses.replace(
        result,
        design=design,
        method="paper",
        status=status,
        iterations=len(trace),
        trace=tuple(trace),
        frames=frames,
        notes=(
            *result.notes,
            "tracker frame: the paper's per-chain method alternated with registration of "
            f"the frames ({len(trace)} rounds); its std treat the frames as known",
        ),
    )
