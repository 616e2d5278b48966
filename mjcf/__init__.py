"""MJCF models of a hexapod design, built with mujoco.MjSpec."""
