"""twopoint.autolabel."""
