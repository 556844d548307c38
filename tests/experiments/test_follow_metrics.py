"""The following-mode metric: a follower's distance from the path the leading car drove."""

from __future__ import annotations

import numpy as np

from twopoint.experiments.metrics import distance_to_recent_path


def test_distance_from_the_leading_cars_recent_path() -> None:
    t = np.arange(0.0, 10.0, 0.025)
    lead = np.c_[4.0 + 4.0 * t, 0.3 * np.sin(t)]  # starts 4 m ahead, weaving
    ego = np.c_[4.0 * t, np.full_like(t, 0.1)]  # straight, 1 s behind
    d = distance_to_recent_path(t, ego, t, lead, 5.0)
    early = t < 0.9  # the follower has not reached where the lead started
    assert np.isnan(d[early]).all()
    later = t > 1.1
    # 1 s later the follower passes where the lead was: |0.1 - 0.3 sin(t - 1)| (to 1 cm)
    want = np.abs(0.1 - 0.3 * np.sin(t[later] - 1.0))
    assert np.nanmax(np.abs(d[later] - want)) < 0.01
    assert not np.isnan(d[later]).any()
