"""Calibration pose planning: candidates, exchange, information, figures, observability, reports."""
