"""How an iterative estimate ended: the `Status` a result and its JSON carry.

Its own module so the result file's checks (calib.files.result_check) need not import the
result type, which imports the geometry JSON that runs those checks.
"""

from __future__ import annotations

from enum import StrEnum


class Status(StrEnum):
    """How an iterative estimate ended (IdentificationResult.status, the result JSON's
    "status"). A StrEnum: equal to the strings results and files carry."""

    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"
