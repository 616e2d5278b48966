"""Estimators and their pipeline: problems, GLS, robust GLS, the paper's method, gauge,
registration, validation, results."""
