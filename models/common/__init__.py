"""twopoint.models.common: the training and evaluation code every model shares (Lightning + Hydra)."""
