"""The virtual bench: a MuJoCo hexapod with hidden geometric errors, driven and measured."""
