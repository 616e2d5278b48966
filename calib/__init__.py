"""Geometric calibration of Gough-Stewart hexapods: pure mathematics (numpy, scipy).

Never imports mujoco or rerun, and never sees a hidden truth except through the
evaluation functions that take it as an argument.

The library API (each function is the command of the same name, same inputs, same files):

    import calib
    nominal = calib.read_design("nominal.json")
    data = calib.read_measurements("cal.csv")        # pose or point data, by the header
    result = calib.identify(nominal, data, model=48, frame="tracker", method="gls",
                            noise=calib.Noise(position=1e-5, rotation=5e-5, encoder=0.0))
    result.to_json("result.json")                    # what `calib identify --out` writes
    report = calib.validate(result, calib.read_measurements("held.csv"),
                            nominal=nominal, frame="tracker")
    report.to_json("validation.json")
    again = calib.register(result, calib.read_measurements("later.csv"))
    plan = calib.plan(nominal, poses=30)
    plan.to_csv("plan.csv")

The names load on first use, so `import calib.mechanism.fk` (or any module) costs no more than it
did.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from calib.api import (
        PlannedPoses,
        identify,
        plan,
        read_design,
        read_measurements,
        read_result,
        register,
        validate,
    )
    from calib.api_types import (
        Data,
        Design,
        Frame,
        Method,
        Noise,
        ParameterModel,
        Report,
        Result,
        Tracker,
    )
    from calib.errors import (
        CalibError,
        ConvergenceError,
        DesignError,
        IdentifiabilityError,
        InputError,
        SidecarError,
        WorkspaceError,
    )
    from calib.warning_records import WarningCode, WarningRecord

__all__ = [  # noqa: RUF022 (grouped by the module each name lives in)
    # calib.api: the functions (each the command of the same name)
    "identify", "plan", "read_design", "read_measurements", "read_result", "register",
    "validate", "PlannedPoses",
    # calib.api_types: what goes in and comes out
    "Data", "Design", "Frame", "Method", "Noise", "ParameterModel", "Report", "Result",
    "Tracker",
    # calib.errors: what a bad input raises (every message names the file, field or row)
    "CalibError", "ConvergenceError", "DesignError", "IdentifiabilityError", "InputError",
    "SidecarError", "WorkspaceError",
    # calib.warning_records: the warnings on a result or report
    "WarningCode", "WarningRecord",
]  # fmt: skip

# Where the public names live, the lightest first (an error type loads calib.errors only).
_HOMES: tuple[str, ...] = ("calib.errors", "calib.warning_records", "calib.api_types", "calib.api")


def __getattr__(name: str) -> Any:
    if name in __all__:
        for home in _HOMES:
            module = importlib.import_module(home)
            if hasattr(module, name):
                value = getattr(module, name)
                globals()[name] = value  # once: later look-ups skip this function
                return value
    raise AttributeError(f"module 'calib' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
