"""The rules every bench experiment (`bench run`, `bench sweep`) applies alike.

Poses: one more than the identification needs (calib: the per-chain parameter count of
a pose tracker, 6/7/8 for models 36/42/48; ceil((P - gauge) / (3 m)) for a point tracker
with m reflectors), so that the residuals keep degrees of freedom for the model-adequacy
test and the a-posteriori variance factor. Hence at least 7, 8, 9 poses with a pose
tracker.

Hidden errors: only those the model identifies (leg offsets: models 42 and 48; leg
scales: model 48). An error the model cannot absorb turns the comparison with the truth
and with the Cramer-Rao bound into a measure of that model error.
"""

from __future__ import annotations

from calib.errors import InputError
from calib.geometry import Model, chain_size
from calib.point_identify import minimum_point_poses

RULE = (
    "at least one pose more than the identification needs: 7, 8, 9 for models 36, 42, 48 "
    "(a point tracker: more, by the reflectors)"
)


def minimum_poses(
    model: Model, tracker: str = "pose", targets: int = 1, frame: str = "base"
) -> int:
    """Calibration poses a bench experiment needs (module docstring)."""
    need = chain_size(model)
    if tracker == "points":
        need = max(need, minimum_point_poses(model, targets, frame))
    return need + 1


def check_hidden_errors(model: int, offset_sigma: float, scale_sigma: float, owner: str) -> None:
    """Refuse hidden leg-offset or leg-scale errors the model cannot identify (one line,
    naming the field, its option and the models that can); `owner` prefixes the field."""
    if model == 36 and offset_sigma > 0:
        raise InputError(
            f"{owner}offset_sigma (--offset-error): the 36-parameter model cannot absorb "
            "leg-offset errors; use model 42 or 48"
        )
    if model != 48 and scale_sigma > 0:
        raise InputError(
            f"{owner}scale_sigma (--scale-error): the {model}-parameter model cannot absorb "
            "leg-scale errors; use model 48"
        )
