"""Fixtures of the localization tests on the real bag, each computed once (the tests that use them
share one xdist group, tests/conftest.py): the all-GPS smoothed track and the command's run with
the GPS topic withheld."""

from __future__ import annotations

from pathlib import Path

import pytest

import twopoint.localization.localize as localize_cmd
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


@pytest.fixture(scope="session")
def real_no_gps(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    """``twopoint localize`` (its ``run``) over the real bag with the GPS topic withheld
    (``sensors.topics.gps=null``): the report and the outputs' stem (``<stem>.tum``)."""
    if not REAL_BAG.is_file():
        pytest.skip(f"real data not present at {REAL_BAG}")
    stem = tmp_path_factory.mktemp("real_no_gps") / "nogps"
    over = ["estimator.progress=false", "sensors=robot_localization", "sensors.topics.gps=null"]
    cfg = compose("localize", [*over, f"bag={REAL_BAG}", f"out={stem}"])
    return localize_cmd.run(cfg), stem
