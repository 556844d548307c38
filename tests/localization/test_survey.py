"""Survey: one simulated centerline lap -> a centerline CSV close to the true one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from twopoint.errors import TwopointError
from twopoint.localization.config import SurveyConfig
from twopoint.localization.survey import one_lap, survey_centerline
from twopoint.sim.tracks import load_track
from twopoint.track import Track


def test_survey_lap_gives_the_true_centerline(sim_bag, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    bag = sim_bag("survey", None, 0, camera__enabled=False, laps=1)
    cfg = SurveyConfig()
    cfg.estimator.progress = False
    track = survey_centerline(bag, cfg)
    track.to_csv(tmp_path / "c.csv")
    back = Track.from_csv(tmp_path / "c.csv")
    truth = load_track("paper_oval")
    rms = float(np.sqrt(np.mean(truth.project(back.xy_m).lateral_m ** 2)))
    assert rms <= 0.02, rms
    assert back.length_m == pytest.approx(truth.length_m, rel=0.01)


def test_one_lap_needs_a_closed_path() -> None:
    t = np.linspace(0, 1.5 * np.pi, 300)
    with pytest.raises(TwopointError, match="never comes back"):
        one_lap(np.c_[10 * np.cos(t), 10 * np.sin(t)])
    t = np.linspace(0, 2.5 * np.pi, 500)
    lap = one_lap(np.c_[10 * np.cos(t), 10 * np.sin(t)])
    assert len(lap) == pytest.approx(400, abs=3)
