"""`python -m bench report`: a calibration's Rerun report from its files (cli, data,
covariance, text, record; the Rerun logging is bench.recording.report)."""
