"""What the recordings share: application id, timelines, colours, helpers, reading back."""

from __future__ import annotations

import json
import os
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

APPLICATION_ID = "hexbench"
POSE_TIMELINE = "pose"
SIM_TIMELINE = "sim_time"
ITERATION_TIMELINE = "iteration"
TIMELINES: tuple[str, ...] = (POSE_TIMELINE, SIM_TIMELINE, ITERATION_TIMELINE)
# Shown in the viewer's titles (escaped: the source stays ASCII where letters look alike).
TIMES = "\u00d7"
SIGMA = "\u03c3"

# Colours of the three geometries: nominal grey, true green, identified orange.
DESIGN_COLORS: dict[str, tuple[int, int, int]] = {
    "nominal": (160, 160, 160),
    "true": (40, 180, 80),
    "identified": (240, 140, 20),
}
LEG_COLORS: tuple[tuple[int, int, int], ...] = (
    (230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48), (145, 30, 180),
)  # fmt: skip
_ARROW_TARGET_LENGTH = 0.05  # [m] the largest magnified error arrow is drawn about this long


def magnification(
    errors: ArrayLike, target: float = _ARROW_TARGET_LENGTH, steps: tuple[float, ...] = (1.0,)
) -> float:
    """The largest factor m * 10^k (m in `steps`) that draws the largest |error| (n, 3)
    [m] at most `target` long: a power of ten by default, (1, 2, 5) for a 1-2-5 series.

    1.0 when all errors are zero (nothing to magnify).
    """
    e = np.asarray(errors, dtype=float)
    largest = float(np.max(np.linalg.norm(e.reshape(-1, 3), axis=1))) if e.size else 0.0
    if not largest > 0.0:
        return 1.0
    ratio = target / largest
    power = float(10.0 ** np.floor(np.log10(ratio)))
    # Round-off: a ratio of exactly 10^k must give 10^k, not 10^(k-1).
    return max(m * power for m in steps if m * power <= ratio * (1 + 1e-12))


# A decimal number written with more than 6 significant digits (repr of a float:
# 9.999999999999999e-06, 3.1622776601683795e-05), not part of a word or of another number.
_LONG_NUMBER = re.compile(r"(?<![\w.])-?\d+\.\d{6,}(?:[eE][-+]?\d+)?(?![\w.])")


def tidy_numbers(text: str) -> str:
    """`text` with every decimal of more than 6 significant digits written with 6
    (9.999999999999999e-06 as 1e-05, 0.30000000000000004 as 0.3): configurations dumped
    as JSON show the floats' round-off, which reads as noise on the first screen. The
    exact values are in the run's and the sweep's JSON files."""

    def short(match: re.Match[str]) -> str:
        digits = match.group(0).lstrip("-").split("e")[0].split("E")[0].replace(".", "")
        if len(digits.lstrip("0")) <= 6:
            return match.group(0)
        return f"{float(match.group(0)):.6g}"

    return _LONG_NUMBER.sub(short, text)


_FLAT_LIST = re.compile(r"\[\s+([^\[\]{}]*?)\s+\]")


def config_text(config: dict[str, object]) -> str:
    """A configuration as indented JSON that reads at a glance: numbers tidied
    (tidy_numbers) and each list of plain values on one line."""
    text = json.dumps(config, indent=2)
    text = _FLAT_LIST.sub(
        lambda m: "[" + ", ".join(v.strip() for v in m.group(1).split(",")) + "]", text
    )
    return tidy_numbers(text)


def xyzw(R: ArrayLike) -> Array:
    """Rotation matrices (..., 3, 3) as unit quaternions (..., 4) xyzw with w >= 0 (Rerun's
    order), by Shepperd's method from the largest of the trace and the diagonal (no
    cancellation). The matrices are rotations (the bench's), so scipy's general fit
    (calib.mechanism.rotations.matrix_to_quat: orthogonality checks, a determinant) is not needed:
    at 1e5 poses it was a quarter of the logging time."""
    M = np.asarray(R, dtype=float)
    m = M.reshape(-1, 3, 3)
    d = np.stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    trace = d.sum(axis=1)
    pick = np.argmax(np.concatenate([trace[:, None], d], axis=1), axis=1)
    q = np.empty((m.shape[0], 4))  # x y z w
    # Each branch: 4 q_k^2 = 1 + 2 m_kk - trace (k = x, y, z) or 1 + trace (w), for the
    # largest; the others from the off-diagonal sums and differences.
    for branch in range(4):
        rows = pick == branch
        if not rows.any():
            continue
        r = m[rows]
        if branch == 0:
            s = 2.0 * np.sqrt(1.0 + trace[rows])
            q[rows] = np.stack([(r[:, 2, 1] - r[:, 1, 2]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s,
                                (r[:, 1, 0] - r[:, 0, 1]) / s, 0.25 * s], axis=1)  # fmt: skip
            continue
        i = branch - 1
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + 2.0 * r[:, i, i] - trace[rows])
        part = np.empty((r.shape[0], 4))
        part[:, i] = 0.25 * s
        part[:, j] = (r[:, j, i] + r[:, i, j]) / s
        part[:, k] = (r[:, k, i] + r[:, i, k]) / s
        part[:, 3] = (r[:, k, j] - r[:, j, k]) / s
        q[rows] = part
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q = np.where(q[:, 3:] < 0.0, -q, q)
    out: Array = q.reshape(*M.shape[:-2], 4)
    return out


def closed(points: Array) -> Array:
    out: Array = np.concatenate([points, points[:1]], axis=0)
    return out


@dataclass(frozen=True)
class RecordingInfo:
    """What a finished recording holds.

    Attributes:
        path: the final `.rrd` file.
        recording_id: Rerun's recording id.
        rows: rows logged per entity path (static rows included), e.g. {"/world/legs": 70}.
        timelines: the timelines used.
    """

    path: Path
    recording_id: str
    rows: dict[str, int]
    timelines: tuple[str, ...]


def read_rows(path: str | os.PathLike[str]) -> tuple[dict[str, int], set[str]]:
    """Rows per entity and the timelines found in an `.rrd` file (the recording store only).

    Rerun's own `/__properties` entity is left out.
    """
    from rerun.chunk import RrdReader

    rows: Counter[str] = Counter()
    timelines: set[str] = set()
    for chunk in RrdReader(Path(path)).stream():
        if chunk.entity_path.startswith("/__"):
            continue
        rows[chunk.entity_path] += chunk.num_rows
        timelines.update(chunk.timeline_names)
    return dict(rows), timelines
