"""`python -m bench run`: one calibration experiment (configuration, measuring campaign,
identification, validation, recording, command line); bench.run.experiment runs it."""
