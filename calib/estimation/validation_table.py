"""The before/after table of a held-out validation (calib.estimation.validation.Holdout)."""

from __future__ import annotations

import numpy as np

from calib.estimation.validation import AXES, Holdout
from calib.mechanism.design import N_LEGS


def format_holdout(before: Holdout | None, after: Holdout, title: str) -> str:
    """The before/after table (mm, mrad), like `bench run`'s."""
    lines = [title]
    header = f"{'':24}" + "".join(f"{'leg ' + str(i + 1):>10}" for i in range(N_LEGS))
    lines.append(header + f"{'all':>10}")
    rows = [("after", after)] if before is None else [("before", before), ("after", after)]
    for name, h in rows:
        vals = "".join(f"{v * 1e3:10.4f}" for v in h.leg_rms)
        lines.append(
            f"{'leg residual RMS [mm] ' + name:<24}" + vals + f"{h.leg_rms_all * 1e3:10.4f}"
        )
    lines.append(f"{'':24}" + "".join(f"{a:>10}" for a in AXES))
    for name, h in rows:
        rms = np.sqrt(np.mean(h.pose_errors**2, axis=0)) * np.array([1e3] * 3 + [1e3] * 3)
        lines.append(f"{'pose RMS [mm|mrad] ' + name:<24}" + "".join(f"{v:10.4f}" for v in rms))
    return "\n".join(lines)
