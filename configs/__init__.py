"""twopoint.configs."""
