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

# Holdout.table's words for a leg, as it writes them, and a chain's in the same widths
# (the column headers are right-aligned in 10 characters: "  leg 3" becomes "chain 3").
_HEADER = ("  leg ", "chain ")
_ROW = ("leg residual RMS", "chain residual RMS")


@dataclass(frozen=True, eq=False)
class ChainHoldout(Holdout):
    """A Holdout of a chain machine (module docstring)."""

    what = "chain"

    @classmethod
    def of(cls, record: Holdout) -> ChainHoldout:
        """The same record, worded for chains."""
        return cls(**{f.name: getattr(record, f.name) for f in fields(record)})

    def label(self, column: int) -> str:
        """A chain residual column named: "chain 3"."""
        return f"chain {column + 1}"

    def table(self, before: Holdout | None, title: str) -> str:
        """Holdout.table with its leg words a chain's (the title as given)."""
        lines = super().table(before, title).split("\n")
        header = lines[1].replace(*_HEADER)
        rows = [line.replace(*_ROW, 1) for line in lines[2:]]
        return "\n".join([lines[0], header, *rows])
