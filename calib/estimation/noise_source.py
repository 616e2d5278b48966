"""Where the noise an identification or a later campaign is weighed by came from.

One word for the JSON files (`"noise_origin"`): "given" (command-line options, alone or
over a sidecar), "sidecar" (the measurements' metadata), "assumed" (neither: an assumed
tracker) or "estimated" (`--noise estimate`, from the residuals). A later campaign
(`calib validate`, `calib register`) given no noise and no sidecar is weighed by the
result's own noise when the result states one it did not assume ("result: estimated",
"result: given", "result: sidecar"): a held-out test against the noise of the
calibration campaign is a real test, since these residuals did not make it.

resolve_noise is the one resolution of options, sidecar, assumption or estimate for every
instrument; what differs between instruments (which sigmas there are, what is assumed,
what states the level) is the instrument's NoiseComponents.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from calib.errors import CalibError, InputError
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
    encoder_unit: str = "um",
) -> tuple[NoiseChoice[N], str]:
    """The noise a later campaign is weighed by and its "noise_origin": `choice` (the
    resolver's, from the options, the campaign's sidecar or the assumed tracker) unless
    neither options nor sidecar gave any noise and the result at `path` (`data`) states
    its own (result_noise); then the result's (the encoder sigma in `encoder_unit`)."""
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
    origin = f"noise from the result {path} ({kind} at its identification): "
    origin += noise.describe(encoder_unit)
    # result_noise read the kind of `choice.noise` (`points`), which mypy cannot follow.
    same: N = noise  # type: ignore[assignment]
    return dataclasses.replace(choice, noise=same, origin=origin, assumed=False), f"result: {kind}"


# The noise options of the command line, in the order the resolvers take them.
OPTIONS: tuple[str, ...] = ("--noise-pos", "--noise-rot", "--noise-enc")
M = TypeVar("M")


@dataclass(frozen=True)
class NoiseComponents(Generic[N, M]):
    """What resolve_noise needs of an instrument's noise model (data, not code paths).

    Attributes:
        fields: the noise field each option of OPTIONS sets; an option absent here does
            not apply, and `refused` says why.
        refused: the message for each option that does not apply.
        key: the sidecar's entry ("noise", "point_noise"), naming its fields in errors.
        read: the noise recorded in the metadata, or None (malformed: InputError).
        assumed: the stated assumption when nothing gives the noise.
        estimate_start: the sigmas `--noise estimate` starts from.
        level: the tracker fields that, all given, state the noise level (the encoder's
            assumed 0 claims no level); fewer, with no sidecar, leave the level a guess.
        remedy: how to give a noise that weights the residuals.
        plausible: InputError for sigmas larger than the motion (noise, measurements,
            where each field came from).
        encoder_unit: the unit the sentences give the encoder sigma in ("um"; "urad"
            for rotary actuators read in rad).
    """

    fields: Mapping[str, str]
    refused: Mapping[str, str]
    key: str
    read: Callable[[Mapping[str, Any], str], N | None]
    assumed: N
    estimate_start: N
    level: frozenset[str]
    remedy: str
    plausible: Callable[[N, M, Mapping[str, str]], None]
    encoder_unit: str = "um"


def resolve_noise(
    components: NoiseComponents[N, M],
    measurements: M,
    metadata: Mapping[str, Any],
    source: str,
    options: tuple[float | None, ...],
    estimate: bool = False,
) -> NoiseChoice[N]:
    """Each sigma from its option (`options` in the order of OPTIONS) if given, else from
    the metadata, else the components' assumed noise; or estimated from the residuals.

    Recorded noise that cannot weight (a noise-free bench run) is replaced by the assumed
    noise (on exact data every weighting gives the same solution); options that cannot
    weight, options that do not apply to the instrument, or sigmas larger than the motion
    (`components.plausible`) raise CalibError. With `estimate` no option may give a sigma.
    Given sigmas but not all of `components.level` and no metadata: the level is still
    the assumed tracker's, so the std are rescaled by the variance factor (`assumed`).
    """
    unit = components.encoder_unit
    given = dict(zip(OPTIONS, options, strict=True))
    for option, value in given.items():
        if value is not None and option not in components.fields:
            raise CalibError(f"noise options: {option} {components.refused[option]}")
    overrides = {components.fields[o]: v for o, v in given.items() if v is not None}
    options_of = {components.fields[o]: o for o in components.fields}
    if estimate:
        if overrides:
            raise CalibError(
                "noise options: --noise estimate estimates every sigma; do not also give "
                + ", ".join(sorted(options_of[k] for k in overrides))
            )
        return NoiseChoice(
            components.estimate_start, "noise estimated from the residuals", estimate=True,
            kind="estimated",
        )  # fmt: skip
    assumed = components.assumed
    recorded = components.read(metadata, source)
    base, origin = (assumed, "assumed") if recorded is None else (recorded, "metadata")
    noise = dataclasses.replace(base, **overrides)
    if overrides:
        origin = "options" if len(overrides) == len(components.fields) else f"options and {origin}"
    if not noise.can_weight and overrides:
        raise CalibError(
            f"noise options: {noise.describe(unit)} cannot weight residuals; {components.remedy}"
        )
    if not noise.can_weight:
        return NoiseChoice(
            assumed,
            f"{noise.describe(unit)} ({origin}) cannot weight residuals; assumed "
            f"{assumed.describe(unit)} instead (any positive weighting solves noise-free data "
            "exactly)",
            kind="assumed",
        )
    names = {
        k: options_of[k] if k in overrides else f"{source}: {components.key}.{k}"
        for k in components.fields.values()
    }
    components.plausible(noise, measurements, names)
    if origin == "assumed":
        return NoiseChoice(
            noise, f"noise not given, assumed {noise.describe(unit)}", assumed=True, kind="assumed"
        )
    if recorded is None and not components.level <= set(overrides):
        return NoiseChoice(
            noise, f"noise partly given ({origin}): {noise.describe(unit)}", assumed=True,
            kind="assumed",
        )  # fmt: skip
    kind = "given" if overrides else "sidecar"
    return NoiseChoice(noise, f"noise from {origin}: {noise.describe(unit)}", kind=kind)
