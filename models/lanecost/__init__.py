"""twopoint.models.lanecost."""
