"""Calibration of a car from its own recordings: the camera (checkerboard) and the vehicle
(a human-driven run). Car side: reads bags and configs, never the simulator or its truth."""
