"""Warnings as data: what a result or report tells its user, each record with a code.

An identification, a validation or a registration says in `warnings` what the user must
see (the data do not fit the model, a joint far from nominal, ...). Each warning is a
WarningRecord: a code that code can test (`record.code is WarningCode.MODEL_ERROR`) and the
one-line message people read. Files carry the messages (the result JSON's "warnings" list
of strings); the command lines print `warning: <message>` on stderr.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from enum import StrEnum
from typing import TextIO


class WarningCode(StrEnum):
    """What a warning is about."""

    # The data against the model and the noise.
    INADEQUATE = "inadequate"  # residuals larger than the noise model (chi-square test)
    RESIDUALS_TOO_SMALL = "residuals_too_small"  # far below a stated noise model
    MODEL_ERROR = "model_error_suspected"  # large everywhere, or a leg's trend
    MISSING_TERM = "missing_term"  # residuals follow a non-geometric term's covariate
    POSE_STANDS_OUT = "pose_stands_out"  # one row's residual stands out: a blunder?
    EXACT_FIT = "exact_fit"  # no degrees of freedom left to test the model
    UNDETERMINED = "undetermined"  # a direction not determined at the residuals' scale
    STD_OPTIMISTIC = "std_optimistic"  # second-order effects: errors exceed the std
    # The data themselves.
    STROKE = "outside_stroke"  # readings outside the design's stroke
    DUPLICATE_ROWS = "duplicate_rows"  # repeated rows
    FAR_JOINTS = "far_joints"  # joints far from nominal, or legs that look permuted
    # Validation of a geometry on held-out poses.
    WORSE_THAN_NOMINAL = "worse_than_nominal"


@dataclass(frozen=True)
class WarningRecord:
    """One warning.

    Attributes:
        code: what it is about (WarningCode).
        message: the sentence for people (may span lines in the source: `line` joins them).
    """

    code: WarningCode
    message: str

    def line(self) -> str:
        """`warning: <message>` on one line, as the command lines print it."""
        return "warning: " + " ".join(self.message.split())


def records(code: WarningCode, messages: Iterable[str | None]) -> tuple[WarningRecord, ...]:
    """`messages` as records of `code` (None and empty messages dropped)."""
    return tuple(WarningRecord(code, m) for m in messages if m)


def messages(warnings: Iterable[WarningRecord]) -> list[str]:
    """The messages, as the JSON files carry them."""
    return [w.message for w in warnings]


def print_warnings(err: TextIO, warnings: Iterable[WarningRecord]) -> None:
    """One `warning: ...` line per record on `err`."""
    for w in warnings:
        err.write(w.line() + "\n")
