"""The command line (`python -m calib ...`): a thin layer over the library."""
