"""The identification methods selectable by name (the command line's `--method`)."""

from __future__ import annotations

from collections.abc import Callable

from calib.geometry import Design, Model
from calib.identify import identify_paper
from calib.measurements import Measurements
from calib.result import IdentificationResult

Method = Callable[[Design, Measurements, Model], IdentificationResult]

METHODS: dict[str, Method] = {
    "paper": identify_paper,
}
