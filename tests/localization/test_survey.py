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


def test_laps_are_split_and_averaged_across_the_line() -> None:
    """Three laps of a circle at +0.2, -0.1 and -0.1 m (radial) average onto the circle itself."""
    from twopoint.localization.survey import average_laps, centerline_from_path, split_laps

    t = np.linspace(0, 6 * np.pi, 3000, endpoint=False)
    r = 10.0 + np.where(t < 2 * np.pi, 0.2, -0.1)  # left of a CCW circle is inward: -r
    laps = split_laps(np.c_[r * np.cos(t), r * np.sin(t)])
    assert len(laps) == 3
    first = centerline_from_path(laps[0], 3.0, 0.1, 1.0)
    r_first = np.hypot(*first.xy_m.T)
    assert np.abs(r_first - 10.2).max() < 0.02  # the 1 m smoothing takes sigma^2 / 2R off
    avg = average_laps(first, laps, 1.0)
    # the mean of the three laps' radii, (10.2 + 9.9 + 9.9) / 3 = 10.0 (less the first's shrink / 3)
    assert np.abs(np.hypot(*avg.xy_m.T) - 10.0).max() < 0.01


def test_a_three_lap_field_survey_beats_its_first_lap(sim_bag) -> None:  # type: ignore[no-untyped-def]
    """A person's wander (field world) averages out: three laps lie closer to the true line."""
    bag = sim_bag("survey", None, 0, camera__enabled=False, laps=3, world="field")
    truth = load_track("paper_oval")
    err = {}
    for laps in (1, 3):
        cfg = SurveyConfig(laps=laps)
        cfg.estimator.progress = False
        err[laps] = float(np.abs(truth.project(survey_centerline(bag, cfg).xy_m).lateral_m).mean())
    assert err[3] < 0.6 * err[1], err
    with pytest.raises(TwopointError, match="laps=5 but the bag has 3"):
        cfg = SurveyConfig(laps=5)
        cfg.estimator.progress = False
        survey_centerline(bag, cfg)
