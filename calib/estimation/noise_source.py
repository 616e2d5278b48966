"""Where the noise an identification or a later campaign is weighed by came from.

One word for the JSON files (`"noise_origin"`): "given" (command-line options, alone or
over a sidecar), "sidecar" (the measurements' metadata), "assumed" (neither: an assumed
tracker) or "estimated" (`--noise estimate`, from the residuals). A later campaign
(`calib validate`, `calib register`) given no noise and no sidecar is weighed by the
result's own noise when the result states one it did not assume ("result: estimated",
"result: given", "result: sidecar"): a held-out test against the noise of the
calibration campaign is a real test, since these residuals did not make it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from calib.errors import InputError
from calib.observations.noise import METADATA_KEY, ORIGIN_KEY, PoseNoise, noise_from_metadata
from calib.observations.points import NOISE_KEY as POINT_KEY
from calib.observations.points import PointNoise, point_noise_from_metadata

N = TypeVar("N", PoseNoise, PointNoise)


@dataclass(frozen=True)
class NoiseChoice(Generic[N]):
    """The noise an identification weights by (pose or point noise), and a sentence saying
    where it came from.

    Attributes:
        noise: the sigmas (the starting values when `estimate`).
        origin: one sentence for the summary.
        assumed: neither options nor metadata gave it (std then scaled by the variance factor).
        estimate: estimate the sigmas from the residuals (`--noise estimate`).
        kind: the result JSON's "noise_origin" (KINDS).
    """

    noise: N
    origin: str
    assumed: bool = False
    estimate: bool = False
    kind: str = "given"


def choice_kind(choice: NoiseChoice[Any]) -> str:
    """The word of KINDS for a resolved noise choice (the resolver's own record of it)."""
    return choice.kind


Noise = PoseNoise | PointNoise


def result_noise(data: object, path: str, points: bool) -> tuple[Noise, str] | None:
    """The noise a result JSON states and its kind, unless it was assumed or the result
    does not say (an older file without "noise_origin", whose noise may be assumed)."""
    if not isinstance(data, dict):
        return None
    kind = data.get(ORIGIN_KEY)
    if kind not in ("given", "sidecar", "estimated"):
        return None
    try:
        noise: Noise | None = (
            point_noise_from_metadata(data, path) if points else noise_from_metadata(data, path)
        )
    except InputError:
        return None
    if noise is None or not noise.can_weight:
        return None
    return noise, str(kind)


def campaign_noise(
    choice: NoiseChoice[N],
    options: tuple[float | None, ...],
    metadata: Any,
    data: object,
    path: str,
) -> tuple[NoiseChoice[N], str]:
    """The noise a later campaign is weighed by and its "noise_origin": `choice` (the
    resolver's, from the options, the campaign's sidecar or the assumed tracker) unless
    neither options nor sidecar gave any noise and the result at `path` (`data`) states
    its own (result_noise); then the result's."""
    points = isinstance(choice.noise, PointNoise)
    recorded = isinstance(metadata, Mapping) and (POINT_KEY if points else METADATA_KEY) in metadata
    own = (
        None
        if recorded or any(v is not None for v in options)
        else result_noise(data, path, points)
    )
    if own is None:
        return choice, choice_kind(choice)
    noise, kind = own
    origin = f"noise from the result {path} ({kind} at its identification): {noise.describe()}"
    # result_noise read the kind of `choice.noise` (`points`), which mypy cannot follow.
    same: N = noise  # type: ignore[assignment]
    return dataclasses.replace(choice, noise=same, origin=origin, assumed=False), f"result: {kind}"
