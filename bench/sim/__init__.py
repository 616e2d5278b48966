"""The simulated machine: the real platform (nominal design plus hidden errors), the
MuJoCo session that drives and settles it, its sensors (encoders, pose and point
trackers), the workspace poses are drawn from, and the truth in the calibration gauge."""
