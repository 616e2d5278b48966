"""The machine sizes the calib tests run on: the reference design and two far from it.

A 50 mm micro-hexapod and a 3 m one (base diameters), so that every tolerance is checked
against scale: what holds for the default only by luck of its size fails on one of these.
"""

from __future__ import annotations

from calib.mechanism.design import Design, default_design, hexapod_design

DESIGNS: dict[str, Design] = {
    "default": default_design(),
    "micro": hexapod_design(0.025, 0.015, 20.0, 20.0, 0.03, 0.01),
    "large": hexapod_design(1.5, 0.9, 20.0, 20.0, 1.8, 0.6),
}
