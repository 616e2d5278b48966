"""`python -m bench sweep`: the Monte Carlo noise sweep (configuration, scene, trials,
journal, table, executors, command line); bench.sweep.experiment runs it."""
