"""The held-out record of a PUS or RSS machine's pose campaign, worded for chains.

A chain's pose residual is its loop-closure residual, not a leg length's: `calib validate`
of a PUS or RSS result names its columns "chain 1".."chain 6" and its rows "chain
residual RMS", in the table and in the warnings (calib.estimation.validation reads
`what` and `label`). The figures and the JSON entry are the pose record's
(calib.estimation.held_out.Holdout, keys "leg_rms_m"... as DESIGN.md writes them).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from calib.estimation.held_out import Holdout


@dataclass(frozen=True, eq=False)
class ChainHoldout(Holdout):
    """A Holdout of a chain machine (module docstring)."""

    what = "chain"

    @classmethod
    def of(cls, record: Holdout) -> ChainHoldout:
        """The same record, worded for chains."""
        return cls(**{f.name: getattr(record, f.name) for f in fields(record)})
