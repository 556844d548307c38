"""twopoint.models."""
