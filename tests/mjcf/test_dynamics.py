"""The model under load: servos excited within the stroke, and the timestep that keeps the
loops stiff (mjcf.options.max_timestep)."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
from numpy.typing import NDArray

from calib.errors import InputError
from mjcf import ModelOptions, build_model, export
from mjcf.__main__ import main
from mjcf.builder import ENCODER_SLICE, GAP_SLICE, PLATFORM_POS_SLICE, PLATFORM_QUAT_SLICE
from mjcf.options import LOOP_GAP_LIMIT, MIN_TIMESTEP, max_timestep
from tests.designs import DESIGNS

Array = NDArray[np.float64]


def _warnings(data: mujoco.MjData) -> dict[str, int]:
    return {
        mujoco.mjtWarning(k).name: int(w.number) for k, w in enumerate(data.warning) if w.number
    }


def _excitation(model: mujoco.MjModel, rng: np.random.Generator, seconds: float) -> Array:
    """(n, 6) commands: bounded noise within 90 % of the stroke about mid-stroke.

    Per leg, eight sines of 0.5-10 Hz with random phases, scaled to peak at 80 % of the
    half stroke, plus white noise of 10 %; faded in over 0.1 s from home. Per-step
    jumps stay below what a servo can follow (white noise of +-25 % of the stroke per
    step is a 50 m/s command that no drive sees; the bench ramps commands, bench.sim).
    """
    lo, hi = model.actuator_ctrlrange[0]
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    n = round(seconds / model.opt.timestep)
    t = np.arange(1, n + 1) * model.opt.timestep
    f = rng.uniform(0.5, 10.0, (8, 6))
    phase = rng.uniform(0.0, 2.0 * np.pi, (8, 6))
    sines = np.sin(2.0 * np.pi * f[None] * t[:, None, None] + phase[None]).sum(axis=1)
    sines /= np.abs(sines).max(axis=0)
    envelope = np.minimum(1.0, t / 0.1)[:, None]
    ctrl: Array = mid + half * envelope * (0.8 * sines + 0.1 * rng.uniform(-1.0, 1.0, (n, 6)))
    return ctrl


def _run(model: mujoco.MjModel, ctrl: Array, settle: int) -> mujoco.MjData:
    """From home: the commands `ctrl`, then the home command for `settle` steps."""
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    for c in ctrl:
        data.ctrl[:] = c
        mujoco.mj_step(model, data)
    data.ctrl[:] = model.key("home").ctrl
    for _ in range(settle):
        mujoco.mj_step(model, data)
    return data


@pytest.mark.parametrize("gravity", [False, True])
@pytest.mark.parametrize("size", list(DESIGNS))
def test_exported_model_under_servo_noise_has_no_warning_and_comes_home(
    tmp_path: Path, size: str, gravity: bool
) -> None:
    """1 s of bounded noise within the stroke on the exported file: no MuJoCo warning, and
    the home command brings the platform back where a quiet run puts it (the loops stayed
    in their assembly mode) with the loops closed."""
    design = DESIGNS[size]
    scene = export(tmp_path, design, ModelOptions(gravity=gravity))[1]
    model = mujoco.MjModel.from_xml_path(str(scene))
    ctrl = _excitation(model, np.random.default_rng(7), seconds=1.0)
    lo, hi = model.actuator_ctrlrange[0]
    assert np.all(ctrl >= lo) and np.all(ctrl <= hi)
    assert np.ptp(ctrl, axis=0).min() > 0.5 * (hi - lo)  # the noise spans the stroke
    data = _run(model, ctrl, settle=300)
    assert _warnings(data) == {}
    quiet = _run(model, np.zeros((0, 6)), settle=len(ctrl) + 300)
    for part in (PLATFORM_POS_SLICE, PLATFORM_QUAT_SLICE):
        assert np.allclose(data.sensordata[part], quiet.sensordata[part], rtol=0, atol=1e-12)
    # Without load the loops close to round-off; under gravity to the sag (< 1 nm at 1 ms).
    assert np.max(np.abs(data.sensordata[GAP_SLICE])) <= (1e-9 if gravity else 1e-14)


@pytest.mark.parametrize("size", list(DESIGNS))
def test_gravity_opens_the_loops_as_the_bound_says(size: str) -> None:
    """At max_timestep, 1 g (half the design load) opens the loops by half the limit
    (within 10 %: the rods swing too), at half the timestep by a quarter of that: the
    bound is the loops' physics."""
    dt_max = max_timestep()
    gaps = []
    for dt in (dt_max, 0.5 * dt_max):
        model = build_model(DESIGNS[size], ModelOptions(gravity=True, timestep=dt))
        data = _run(model, np.zeros((0, 6)), settle=300)
        assert _warnings(data) == {}
        legs = data.sensordata[GAP_SLICE].reshape(6, 3)
        gaps.append(float(np.max(np.linalg.norm(legs, axis=1))))
    assert gaps[0] == pytest.approx(0.5 * LOOP_GAP_LIMIT, rel=0.1)
    assert gaps[1] == pytest.approx(0.25 * gaps[0], rel=1e-3)


def test_a_timestep_that_softens_the_loops_is_refused() -> None:
    assert max_timestep() == pytest.approx(0.00714, rel=1e-3)
    ModelOptions(timestep=max_timestep())
    with pytest.raises(InputError, match=r"^ModelOptions\.timestep: 0\.01 s is above 0\.00714 s"):
        ModelOptions(timestep=0.01)


def test_the_smallest_timestep_takes_a_one_centimetre_command_step() -> None:
    """At MIN_TIMESTEP the servos' per-step gains (1 / timestep^2) still leave MuJoCo's
    divergence limit a margin: a 1 cm step on every leg settles without a warning."""
    with pytest.raises(InputError, match=r"^ModelOptions\.timestep: 1e-06 s is below 1e-05 s"):
        ModelOptions(timestep=1e-6)
    for gravity in (False, True):
        model = build_model(DESIGNS["default"], ModelOptions(gravity, timestep=MIN_TIMESTEP))
        step = model.key("home").ctrl + np.array([0.01, -0.01, 0.01, -0.01, 0.01, -0.01])
        data = _run(model, np.tile(step, (300, 1)), settle=0)
        assert _warnings(data) == {}
        assert np.allclose(data.sensordata[ENCODER_SLICE], step, rtol=0, atol=1e-9)


@pytest.mark.parametrize("value", ["1e9", "0.008", "1e-6", "0", "-0.001", "nan", "inf"])
def test_cli_refuses_a_bad_timestep_in_one_line_writing_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], value: str
) -> None:
    out = tmp_path / "m1"
    assert main(["export", f"--timestep={value}", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --timestep") and err.count("\n") == 1, err
    if value in ("1e9", "0.008"):
        assert "0.00714 s" in err and "loop closures turn soft" in err
    assert not out.exists()
