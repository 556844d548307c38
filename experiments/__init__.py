"""twopoint.experiments: the harness that runs the car-side stack against the simulator (drive, demo)."""
