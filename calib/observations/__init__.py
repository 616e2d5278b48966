"""What a measurement is: pose and point campaigns, their noise, plausibility checks."""
