"""Fixtures of the localization tests: the real bag's all-GPS smoothed track, computed once."""

from __future__ import annotations

from pathlib import Path

import pytest

from twopoint.config import compose
from twopoint.localization.pipeline import LocalizationResult, localize_samples, read_samples

REAL_BAG = Path(__file__).resolve().parents[3] / "shared" / "data" / "robot_localization_test1.bag"


@pytest.fixture(scope="session")
def real_all_gps() -> LocalizationResult:
    """``sensors=robot_localization`` batch over the whole real bag with every fix (ENU)."""
    if not REAL_BAG.is_file():
        pytest.skip(f"real data not present at {REAL_BAG}")
    cfg = compose(
        "localize", ["bag=x", "out=y", "estimator.progress=false", "sensors=robot_localization"]
    )
    samples, parser = read_samples(REAL_BAG, cfg.sensors, progress=False)
    return localize_samples(samples, parser, cfg.sensors, cfg.estimator, "batch")
