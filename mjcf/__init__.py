"""MJCF models of a hexapod design, built with mujoco.MjSpec."""

from mjcf.builder import build_model, build_spec, home_state, servo_gains
from mjcf.export import export, model_xml, scene_xml
from mjcf.options import ModelOptions

__all__ = [
    "ModelOptions",
    "build_model",
    "build_spec",
    "export",
    "home_state",
    "model_xml",
    "scene_xml",
    "servo_gains",
]
