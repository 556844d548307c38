"""twopoint.control."""
