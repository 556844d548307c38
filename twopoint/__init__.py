"""twopoint: vision-based AutoRally driving with the two-point visual driver control model."""

__version__ = "0.1.0"
