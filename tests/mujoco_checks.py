"""MuJoCo checks the model tests share: no warning fired, a model's data at its home key."""

from __future__ import annotations

import mujoco


def no_warnings(data: mujoco.MjData) -> None:
    """Fail naming every MuJoCo warning that fired on `data`, with its count."""
    fired = {mujoco.mjtWarning(k).name: w.number for k, w in enumerate(data.warning) if w.number}
    assert not fired, fired


def home_data(model: mujoco.MjModel) -> mujoco.MjData:
    """New data at the model's `home` keyframe, forwarded."""
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    return data
