"""Project exceptions: every user error says what is wrong and where, in one line."""

from __future__ import annotations


class CalibError(Exception):
    """Base of all user-facing errors; the command lines print it on one line and exit 2."""


class InputError(CalibError):
    """A file or value supplied by the user is malformed (names the file, line or field)."""


class SidecarError(InputError):
    """A measurement file's metadata sidecar (`NAME.meta.json`) is malformed."""


class DesignError(CalibError):
    """A geometry is invalid: non-finite, coincident joints, non-positive offsets, bad stroke."""


class IdentifiabilityError(CalibError):
    """The measurements cannot determine some parameter directions."""


class ConvergenceError(CalibError):
    """An iteration (forward kinematics, identification, settling) did not converge."""


class WorkspaceError(CalibError):
    """A pose is outside the reachable workspace (stroke limits, singular configuration)."""
