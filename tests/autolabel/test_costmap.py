"""Cost-map geometry against closed-form answers on a circular track (no code under test in the
expected values)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from twopoint.autolabel.costmap import (
    COLS,
    ROWS,
    CenterlineField,
    decode_png16,
    encode_png16,
    lane_shift_px,
    row_minimum_columns,
)
from twopoint.track import Track

RADIUS_M = 10.0
WIDTH_M = 3.0


@pytest.fixture(scope="module")
def circle() -> Track:
    a = np.linspace(0.0, 2 * math.pi, 2000, endpoint=False)
    return Track(RADIUS_M * np.column_stack([np.cos(a), np.sin(a)]), WIDTH_M, name="circle")


def pose(x: float, y: float, yaw: float, roll: float = 0.0, pitch: float = 0.0) -> np.ndarray:
    """world_T_base with tf2 roll-pitch-yaw (R = Rz Ry Rx)."""
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    T = np.eye(4)
    T[:3, :3] = Rz @ Ry @ Rx
    T[:3, 3] = [x, y, 0.095]
    return T


def analytic_cost(T: np.ndarray) -> np.ndarray:
    """min((2 d / w)^2, 1) with d = | |p| - R | at each pixel centre of the spec."""
    x0, y0 = T[0, 3], T[1, 3]
    yaw = math.atan2(T[1, 0], T[0, 0])
    r = np.arange(ROWS)[:, None]
    c = np.arange(COLS)[None, :]
    xf = (127 - r + 0.5) / 15.0
    yl = (79.5 - c) / 15.0
    wx = x0 + math.cos(yaw) * xf - math.sin(yaw) * yl
    wy = y0 + math.sin(yaw) * xf + math.cos(yaw) * yl
    d = np.abs(np.hypot(wx, wy) - RADIUS_M)
    return np.minimum((2 * d / WIDTH_M) ** 2, 1.0)


def test_cost_matches_the_closed_form_on_a_circle(circle: Track) -> None:
    field = CenterlineField(circle)
    rng = np.random.default_rng(1)
    for _ in range(20):
        a = rng.uniform(0, 2 * math.pi)
        rad = RADIUS_M + rng.uniform(-1.2, 1.2)
        T = pose(rad * math.cos(a), rad * math.sin(a), a + math.pi / 2 + rng.normal(0, 0.3))
        cost = field.cost(T)
        assert cost.shape == (ROWS, COLS) and cost.dtype == np.float32
        # 1e-3 of the cost is 0.4 mm at the edge of a 3 m track
        assert np.max(np.abs(cost - analytic_cost(T))) < 1e-3


def test_roll_and_pitch_do_not_tilt_the_map(circle: Track) -> None:
    field = CenterlineField(circle)
    flat = pose(RADIUS_M, 0.3, math.pi / 2 + 0.1)
    tilted = pose(RADIUS_M, 0.3, math.pi / 2 + 0.1, roll=0.08, pitch=-0.06)
    np.testing.assert_allclose(field.cost(flat), field.cost(tilted), atol=1e-6)


def test_pixel_convention_ego_on_the_line_facing_along_it(circle: Track) -> None:
    """On the centerline facing along it (CCW), the bottom row's minimum is at the centre columns
    and the line bends left (up-left in the image) ahead: the far row's minimum is left of it."""
    field = CenterlineField(circle)
    cost = field.cost(pose(RADIUS_M, 0.0, math.pi / 2))
    bottom = cost[ROWS - 1]
    assert int(np.argmin(bottom)) in (79, 80)
    half_px = (
        2 * (0.5 / 15.0) / WIDTH_M
    ) ** 2  # the two centre pixels are half a pixel off the line
    assert bottom[79] == pytest.approx(half_px, rel=0.02) and bottom[80] == pytest.approx(
        half_px, rel=0.02
    )
    # the far point (45 rows up, x = 3.03 m): the circle is at y_left = R - sqrt(R^2 - x^2)
    x = (45 + 0.5) / 15.0
    y_left = RADIUS_M - math.sqrt(RADIUS_M**2 - x**2)
    expected_col = 79.5 - 15.0 * y_left
    far = row_minimum_columns(cost, np.array([ROWS - 1 - 45]))[0]
    assert abs(far - expected_col) <= 0.5
    # far from the track everything is 1, and a row without the line reports -1
    off = field.cost(pose(30.0, 0.0, 0.0))  # 20 m outside the circle, facing away
    assert np.all(off == 1.0)
    assert np.all(row_minimum_columns(off) == -1)


def test_png16_round_trip_and_scale(circle: Track, tmp_path) -> None:
    cost = CenterlineField(circle).cost(pose(RADIUS_M + 0.4, 0.0, math.pi / 2))
    data = encode_png16(cost)
    (tmp_path / "c.png").write_bytes(data)
    img = cv2.imread(str(tmp_path / "c.png"), cv2.IMREAD_UNCHANGED)
    assert img.dtype == np.uint16 and img.shape == (ROWS, COLS)
    np.testing.assert_array_equal(img, np.rint(cost * 65535).astype(np.uint16))
    assert np.max(np.abs(decode_png16(data) - cost)) <= 0.5 / 65535 + 1e-7


def test_lane_shift_is_defined_where_row_minima_are_not() -> None:
    """A 3.4 m curve (tight_peanut's) that runs across the map's rows 3.4 m ahead. Moved 2 cm
    forward, the line moves 0.3 px across itself where it runs across the rows and 0 where it
    runs up the map: some row's minimum jumps by more than 1 px, the lane shift is 0.3 px. Moved
    10 cm sideways, it is 1.5 px (where the line runs up the map)."""
    radius = 3.4
    a = np.linspace(0.0, 2 * math.pi, 2000, endpoint=False)
    tight = Track(radius * np.column_stack([np.cos(a), np.sin(a)]), WIDTH_M, name="tight")
    field = CenterlineField(tight, res_m=0.02)
    rows = np.arange(ROWS - 1, ROWS - 62, -1)  # rows 0-60 from the bottom, as compared
    here = decode_png16(encode_png16(field.cost(pose(radius, 0.0, math.pi / 2))))[rows]
    # the car 2 cm further along its heading (+y in the world here), 10 cm to its left (-x)
    ahead = decode_png16(encode_png16(field.cost(pose(radius, 0.02, math.pi / 2))))[rows]
    left = decode_png16(encode_png16(field.cost(pose(radius - 0.10, 0.0, math.pi / 2))))[rows]
    jump = np.abs(row_minimum_columns(here) - row_minimum_columns(ahead))
    assert jump.max() > 1  # the row minima's figure calls a 2 cm along-track error a miss
    assert lane_shift_px(here, ahead, WIDTH_M, WIDTH_M) == pytest.approx(0.30, abs=0.04)
    assert lane_shift_px(here, left, WIDTH_M, WIDTH_M) == pytest.approx(1.50, abs=0.04)
    assert lane_shift_px(left, here, WIDTH_M, WIDTH_M) == pytest.approx(1.50, abs=0.04)
    assert lane_shift_px(here, here, WIDTH_M, WIDTH_M) == 0.0
