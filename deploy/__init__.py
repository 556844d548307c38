"""twopoint.deploy."""
