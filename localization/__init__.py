"""twopoint.localization."""
