"""Geometric calibration of Gough-Stewart hexapods: pure mathematics (numpy, scipy).

Never imports mujoco or rerun, and never sees a hidden truth except through the
evaluation functions that take it as an argument.
"""
