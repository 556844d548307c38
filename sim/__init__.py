"""twopoint.sim."""
