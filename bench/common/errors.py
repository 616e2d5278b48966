"""Bench exceptions beyond calib.errors."""

from __future__ import annotations

from calib.errors import CalibError


class SimulationError(CalibError):
    """MuJoCo raised a warning (instability, bad value) during a session."""
