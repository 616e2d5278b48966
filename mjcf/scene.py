"""scene.xml: floor, light, sky and a camera around hexapod.xml, scaled to the design.

Every placement derives from the design at home: the scene is centred halfway between the
floor (under the base plate) and the platform, the camera and the light stand a few sizes
away, and the floor's checker squares are a 1-2-5 step near a fifth of the base radius, so
a 50 mm and a 3 m hexapod both open framed, lit and on a readable floor.
"""

from __future__ import annotations

import math

import numpy as np

from calib.mechanism.design import Design
from mjcf.home import home_state
from mjcf.sizes import base_plate_half
from mjcf.style import short_number

MODEL_FILE = "hexapod.xml"


def _nice(value: float) -> float:
    """The 1-2-5 step at or below `value` > 0."""
    decade = 10.0 ** math.floor(math.log10(value))
    return max(step * decade for step in (1.0, 2.0, 5.0) if step * decade <= value * (1 + 1e-12))


def _f(size: float, *values: float) -> str:
    """Visual placements to a thousandth of the design's size: nobody sees finer."""
    return " ".join(short_number(float(v), 1e-3 * size) for v in values)


def scene_text(design: Design) -> str:
    """The scene.xml text of `design` (it includes hexapod.xml)."""
    p_home, _, _ = home_state(design)
    floor_z = float(design.base_joints[:, 2].min()) - 2.0 * base_plate_half(design)
    top_z = float(p_home[2])
    base_radius = float(np.max(np.linalg.norm(design.base_joints[:, :2], axis=1)))
    centre = np.array([0.0, 0.0, 0.5 * (floor_z + top_z)])
    # The diagonal of the box holding base and platform: the free camera stands 1.5
    # extents from the centre (mjv_defaultFreeCamera), which frames the whole machine.
    extent = math.hypot(2.0 * base_radius, top_z - floor_z)
    tile = _nice(0.2 * base_radius)
    floor_half = 10.0 * base_radius
    # A camera 1.75 extents away, 20 degrees above the horizon, looking at the centre.
    azimuth, elevation, distance = math.radians(120.0), math.radians(20.0), 1.75 * extent
    camera = centre + distance * np.array(
        [
            -math.cos(elevation) * math.cos(azimuth),
            -math.cos(elevation) * math.sin(azimuth),
            math.sin(elevation),
        ]
    )
    light = centre + np.array([0.0, 0.0, 2.0 * extent])
    floor_size = _f(extent, floor_half, floor_half)
    return f"""<mujoco model="hexapod scene">
  <!-- Placements from the design at home (mjcf.scene): centre halfway between floor and
       platform, extent the diagonal of the box holding base and platform, camera and
       light a few extents away, checker squares {_f(tile, tile)} m. -->
  <include file="{MODEL_FILE}"/>

  <statistic center="{_f(extent, *centre)}" extent="{_f(extent, extent)}"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-20"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512"
      height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
      rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <!-- texuniform: texrepeat is repeats per metre, and one repeat holds 2 x 2 squares. -->
    <material name="groundplane" texture="groundplane" texuniform="true"
      texrepeat="{_f(0.5 / tile, 0.5 / tile, 0.5 / tile)}" reflectance="0.2"/>
  </asset>

  <worldbody>
    <light name="top" pos="{_f(extent, *light)}" dir="0 0 -1" directional="true"/>
    <camera name="overview" pos="{_f(extent, *camera)}" mode="targetbody" target="platform"/>
    <!-- Visual only (no contacts): the bench never touches the floor. -->
    <geom name="floor" pos="0 0 {_f(extent, floor_z)}" size="{floor_size} 0.05" type="plane"
      material="groundplane" contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
"""
