"""twopoint.control: what runs on the car: TPVDCM, steering map, speed PID, feature extractors, baselines."""
