"""Feature extractors on synthetic inputs whose answer is known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twopoint.control.features import (
    CenterlineFeatureConfig,
    CostMapFeatureConfig,
    DetectionFeatureConfig,
    centerline_features,
    costmap_features,
    costmap_row_minimum,
    detection_feature,
)
from twopoint.errors import TwopointError
from twopoint.track import Track


def _circle(r: float) -> Track:
    t = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    return Track(np.c_[r * np.cos(t), r * np.sin(t)], 3.0, name="circle")


def test_centerline_on_a_circle_is_half_the_arc_angle() -> None:
    """On the centerline, heading along the tangent: theta(l) = atan(l/R)/2 (steering docstring)."""
    R = 8.0
    tr = _circle(R)
    cfg = CenterlineFeatureConfig()
    # car at (R, 0) heading north (CCW tangent)
    near, far = centerline_features(tr, R, 0.0, math.pi / 2, cfg)
    assert near.valid and far.valid
    assert near.theta_rad == pytest.approx(math.atan(1.0 / R) / 2, abs=2e-3)
    assert far.theta_rad == pytest.approx(math.atan(3.0 / R) / 2, abs=2e-3)


def _stadium(length: float = 100.0, r: float = 20.0) -> Track:
    """CCW stadium: bottom straight y = 0 from x = 0 to ``length``, semicircles of radius r."""
    xs = np.arange(0.0, length, 0.5)
    a = np.linspace(-np.pi / 2, np.pi / 2, 120, endpoint=False)
    right = np.c_[length + r * np.cos(a), r + r * np.sin(a)]
    left = np.c_[-r * np.cos(a), r - r * np.sin(a)]
    pts = np.vstack([np.c_[xs, 0 * xs], right, np.c_[xs[::-1], 0 * xs + 2 * r], left])
    return Track(pts, 3.0, name="stadium")


def test_centerline_signs_on_a_straight() -> None:
    tr = _stadium()
    cfg = CenterlineFeatureConfig()
    # 0.5 m right of the bottom straight (y=-0.5), heading east: the line is to the LEFT
    near, far = centerline_features(tr, 50.0, -0.5, 0.0, cfg)
    assert near.theta_rad == pytest.approx(math.atan2(0.5, 1.0), abs=1e-3)
    assert far.theta_rad == pytest.approx(math.atan2(0.5, 3.0), abs=1e-3)
    # on the line but yawed 0.1 rad left: both points are to the right by about 0.1 rad
    near, far = centerline_features(tr, 50.0, 0.0, 0.1, cfg)
    assert near.theta_rad == pytest.approx(-0.1, abs=0.01)
    assert far.theta_rad < 0
    # far away from any centerline: invalid
    near, far = centerline_features(tr, 50.0, 20.0, 0.0, cfg)
    assert not near.valid and not far.valid and math.isnan(near.theta_rad)


def _quadratic_costmap(w: int, h: int, line_col: np.ndarray) -> np.ndarray:
    cols = np.arange(w)[None, :]
    c = ((cols - line_col[:, None]) / 15.0) ** 2  # quadratic in metres from the line
    return np.minimum(c / c.max(), 1.0)


def test_costmap_subpixel_minimum_and_angle() -> None:
    h, w = 128, 160
    # a line drifting left as it goes up: col(rows_up) = 80 - 0.4 rows_up + 0.3 (sub-pixel)
    rows_up = np.arange(h)[::-1]
    line = 80.3 - 0.4 * rows_up
    img = _quadratic_costmap(w, h, line)
    cfg = CostMapFeatureConfig()
    assert costmap_row_minimum(img[h - 1 - 15], cfg) == pytest.approx(80.3 - 6.0, abs=1e-6)
    near, far = costmap_features(img, cfg)
    assert near.valid and far.valid
    # pixel centres: column c is at y_left = (79.5 - c)/15 m, row-from-bottom k at x = (k + 0.5)/15 m
    assert near.theta_rad == pytest.approx(math.atan((79.5 - (80.3 - 6.0)) / 15.5), abs=1e-6)
    assert far.theta_rad == pytest.approx(math.atan((79.5 - (80.3 - 18.0)) / 45.5), abs=1e-6)
    assert far.theta_rad > 0  # line to the left of the ego column: left positive
    # the paper's form, kept as an option
    near_p, far_p = costmap_features(img, CostMapFeatureConfig(angle="paper"))
    assert near_p.theta_rad == pytest.approx(math.atan((80 - (80.3 - 6.0)) / 15), abs=1e-6)
    assert far_p.theta_rad == pytest.approx(math.atan((80 - (80.3 - 18.0)) / 45), abs=1e-6)


def test_costmap_angle_of_a_labelled_map_points_at_the_line() -> None:
    """A map drawn as autolabel draws it (pixel centres) of a straight line 0.5 m left of the car,
    parallel to it: both angles are atan(0.5 / x) to that line at the row centres' distance."""
    h, w = 128, 160
    r = np.arange(h)[:, None]
    c = np.arange(w)[None, :]
    y_left = (79.5 - c) / 15.0 + 0 * r
    img = np.minimum((2 * np.abs(y_left - 0.5) / 3.0) ** 2, 1.0)
    near, far = costmap_features(img, CostMapFeatureConfig())
    assert near.theta_rad == pytest.approx(math.atan(0.5 / (15.5 / 15.0)), abs=2e-3)
    assert far.theta_rad == pytest.approx(math.atan(0.5 / (45.5 / 15.0)), abs=2e-3)


def test_costmap_unclear_rows_are_invalid() -> None:
    cfg = CostMapFeatureConfig()
    assert math.isnan(costmap_row_minimum(np.full(160, 0.5), cfg))  # flat
    edge = ((np.arange(160) - 0.0) / 50.0) ** 2
    assert math.isnan(costmap_row_minimum(edge, cfg))  # minimum at the image edge
    cols = np.arange(160)
    two = np.minimum(((cols - 40) / 20.0) ** 2, ((cols - 120) / 20.0) ** 2)  # two equal valleys
    assert math.isnan(costmap_row_minimum(two, cfg))
    bad = ((cols - 70) / 30.0) ** 2
    bad[3] = np.nan
    assert math.isnan(costmap_row_minimum(bad, cfg))
    # a valley with a second valley inside it is one valley: the lane net's flat, bumpy floors
    # (a tight_peanut frame's near row: 0.01 0.01 0.01 over 10 px with 0.005 bumps) stay valid
    floor = np.minimum(((cols - 80) / 12.0) ** 2, 1.0)
    floor[70:91] = 0.01 + 0.005 * (np.cos((cols[70:91] - 70) * np.pi / 5.0) > 0)
    floor[74] = floor[86] = 0.0
    assert costmap_row_minimum(floor, cfg) == pytest.approx(74.0, abs=0.5)
    # ... but two valleys with a ridge between them are two, however flat the ridge's top
    ridge = np.minimum(((cols - 60) / 8.0) ** 2, ((cols - 100) / 8.0) ** 2)
    ridge = np.minimum(ridge, 0.6)
    assert math.isnan(costmap_row_minimum(ridge, cfg))
    # a weaker second valley is fine
    ok = np.minimum(((cols - 40) / 20.0) ** 2, 0.9 + ((cols - 120) / 20.0) ** 2)
    assert costmap_row_minimum(ok, cfg) == pytest.approx(40.0, abs=1e-6)


def test_detection_pinhole_and_paper_forms() -> None:
    K = np.array([[817.5, 0, 621.3], [0, 821.1, 532.6], [0, 0, 1]])
    box_left = (400.0, 500.0, 440.0, 540.0)  # centre u = 420, left of cx
    f = detection_feature(box_left, K, 1280, DetectionFeatureConfig())
    assert f.valid and f.theta_rad == pytest.approx(math.atan((621.3 - 420.0) / 817.5))
    assert f.theta_rad > 0
    paper = detection_feature(box_left, K, 1280, DetectionFeatureConfig(form="paper_linear"))
    fov = 2 * math.atan(1280 / (2 * 817.5))
    assert paper.theta_rad == pytest.approx((420.0 - 640.0) / (fov / 2))
    assert paper.theta_rad < 0  # the paper's form has the opposite sign
    assert not detection_feature(None, K, 1280, DetectionFeatureConfig()).valid
    low = detection_feature(box_left, K, 1280, DetectionFeatureConfig(), confidence=0.1)
    assert not low.valid
    with pytest.raises(TwopointError, match="detection.form"):
        detection_feature(box_left, K, 1280, DetectionFeatureConfig(form="degrees"))
