"""The vision runtime's tracks (control/lane_tracker.py, control/lead_tracker.py, control/odometry.py,
deploy/tracking.py): cost maps drawn by autolabel's own geometry for a car driving a circle, with
the noise a net's maps have; boxes projected through the AutoRally camera."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twopoint.autolabel.costmap import CenterlineField
from twopoint.autorally import AXLE_HEIGHT_M
from twopoint.camera import CameraModel, project_world_points
from twopoint.control.features import CostMapFeatureConfig
from twopoint.control.lane_tracker import LaneTracker
from twopoint.control.lead_tracker import LeadTracker, box_ground_point
from twopoint.control.odometry import Odometry, relative_pose
from twopoint.deploy.runtime import PATH_ROWS, PX_PER_M, lane_points, lookahead_angle
from twopoint.poses import planar_matrix
from twopoint.track import Track

STATIONS = np.array([(r + 0.5) / PX_PER_M for r in PATH_ROWS])
RADIUS_M = 8.0


@pytest.fixture(scope="module")
def circle_field() -> CenterlineField:
    t = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    return CenterlineField(Track(np.c_[RADIUS_M * np.cos(t), RADIUS_M * np.sin(t)], 3.0))


def _pose(i: int, offset_m: float = 0.3) -> tuple[float, float, float]:
    """Frame i of a CCW drive round the circle at 4 m/s, 40 Hz, ``offset_m`` inside the line."""
    r = RADIUS_M - offset_m
    phi = i * 0.1 / r
    return r * math.cos(phi), r * math.sin(phi), phi + math.pi / 2


def _noisy(cost: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A net's map: the label with smooth blotches (a few px across) and white noise."""
    import cv2

    blot = cv2.GaussianBlur(rng.normal(0.0, 1.0, cost.shape).astype(np.float32), (0, 0), 3.0)
    return np.clip(cost + 0.3 * blot + rng.normal(0.0, 0.01, cost.shape), 0.0, 1.0)


def _angles(path: np.ndarray) -> tuple[float, float]:
    a, b = lookahead_angle(path, 1.0), lookahead_angle(path, 3.0)
    return a.theta_rad, b.theta_rad


def test_lane_track_is_smoother_than_each_frame_and_not_late(circle_field: CenterlineField) -> None:
    """On noisy maps of a 8 m circle the tracked angles at 1 m and 3 m are at least twice as close
    to the noise-free map's as each frame's own, and carry no lag (mean error under 0.3 deg)."""
    rng = np.random.default_rng(0)
    cfg = CostMapFeatureConfig()
    tracker = LaneTracker(STATIONS)
    raw_err, track_err = [], []
    for i in range(120):
        pose = planar_matrix(*_pose(i))
        clean = circle_field.cost(pose)
        truth = _angles(lane_points(clean, cfg).path_m)
        meas = lane_points(_noisy(clean, rng), cfg)
        if i:
            tracker.predict(relative_pose(_pose(i - 1), _pose(i)))  # what the odometry says
        assert not tracker.update(meas).gated
        if i >= 20:  # the track has settled
            raw_err.append(np.subtract(_angles(meas.path_m), truth))
            track_err.append(np.subtract(_angles(tracker.path()), truth))
    raw, trk = np.degrees(raw_err), np.degrees(track_err)
    raw_rms, trk_rms = np.sqrt(np.nanmean(raw**2, axis=0)), np.sqrt(np.mean(trk**2, axis=0))
    assert np.all(raw_rms > 0.5)  # the noise is real: half a degree and more
    assert np.all(trk_rms < 0.5 * raw_rms), (raw_rms, trk_rms)
    assert np.all(np.abs(trk.mean(axis=0)) < 0.3)
    assert tracker.gated_frames == 0


def test_a_frame_showing_another_stretch_of_track_is_gated(circle_field: CenterlineField) -> None:
    """A frame whose lane is another stretch of track (the map as seen from 2.2 m to the right:
    the lane the trace starts on lies 2.2 m to the left, as the far side of tight_peanut's waist
    does) would turn the raw near angle by tens of degrees; the tracker refuses and counts it, its
    lane stays where it was, and the next true frame is taken again."""
    cfg = CostMapFeatureConfig()
    tracker = LaneTracker(STATIONS)
    for i in range(30):
        if i:
            tracker.predict(relative_pose(_pose(i - 1), _pose(i)))
        tracker.update(lane_points(circle_field.cost(planar_matrix(*_pose(i))), cfg))
    before = _angles(tracker.path())
    tracker.predict(relative_pose(_pose(29), _pose(30)))
    wrong = lane_points(circle_field.cost(planar_matrix(*_pose(30, offset_m=0.3 + 2.2))), cfg)
    raw_near = lookahead_angle(wrong.path_m, 1.0)
    true_near = _angles(lane_points(circle_field.cost(planar_matrix(*_pose(30))), cfg).path_m)[0]
    assert raw_near.valid and abs(math.degrees(raw_near.theta_rad - true_near)) > 30.0
    up = tracker.update(wrong)
    assert up.gated and up.accepted == 0 and up.refused == len(wrong.path_m)
    assert tracker.gated_frames == 1 and tracker.refused_points == len(wrong.path_m)
    after = _angles(tracker.path())
    assert abs(math.degrees(after[0] - true_near)) < 1.0
    assert abs(math.degrees(after[0] - before[0])) < 2.0
    tracker.predict(relative_pose(_pose(30), _pose(31)))
    ok = tracker.update(lane_points(circle_field.cost(planar_matrix(*_pose(31))), cfg))
    assert not ok.gated and ok.refused == 0


def test_lane_track_restarts_after_frames_refused_in_a_row(circle_field: CenterlineField) -> None:
    """A track that is itself wrong (the car put down elsewhere) is not held for ever: after
    ``reset_after`` refused frames the next one restarts it there."""
    cfg = CostMapFeatureConfig()
    tracker = LaneTracker(STATIONS)
    tracker.update(lane_points(circle_field.cost(planar_matrix(*_pose(0))), cfg))
    moved = lane_points(circle_field.cost(planar_matrix(*_pose(0, offset_m=2.3))), cfg)
    # a frame without a lane (a flat map) is empty, not refused: it does not count to the reset
    flat = lane_points(np.ones((128, 160), np.float32), cfg)
    assert len(flat.path_m) == 0 and not tracker.update(flat).gated
    assert tracker.empty_frames == 1 and tracker.gated_frames == 0
    n = tracker.cfg.reset_after
    assert all(tracker.update(moved).gated for _ in range(n))
    up = tracker.update(moved)
    assert up.reset and not up.gated and tracker.resets == 1
    assert _angles(tracker.path())[0] == pytest.approx(_angles(moved.path_m)[0], abs=0.01)


def test_odometry_integrates_an_arc() -> None:
    """Constant 4 m/s and 0.5 rad/s for 1 s at 200 Hz: the motion is the arc's chord, to 1 mm."""
    odo = Odometry()
    odo.on_wheels(4.0)
    t0 = 1_000_000_000
    for k in range(201):
        odo.on_gyro(t0 + k * 5_000_000, 0.5)
    dx, dy, dyaw = odo.motion(t0, t0 + 1_000_000_000)
    R = 4.0 / 0.5
    assert dyaw == pytest.approx(0.5, abs=1e-9)
    assert dx == pytest.approx(R * math.sin(0.5), abs=1e-3)
    assert dy == pytest.approx(R * (1 - math.cos(0.5)), abs=1e-3)


def _box(cam: CameraModel, rear_base: np.ndarray) -> tuple[float, float, float, float]:
    """A 0.6 m-wide, 0.4 m-tall box whose bottom edge is the rear's ground point."""
    pts = np.array(
        [
            [rear_base[0], rear_base[1] + 0.3, -AXLE_HEIGHT_M],
            [rear_base[0], rear_base[1] - 0.3, -AXLE_HEIGHT_M],
            [rear_base[0], rear_base[1], -AXLE_HEIGHT_M + 0.4],
        ]
    )
    uv, _ = project_world_points(cam, np.eye(4), pts)
    return float(uv[0, 0]), float(uv[2, 1]), float(uv[1, 0]), float(uv[0, 1])


def test_lead_track_filters_boxes_holds_through_misses_and_gates_a_false_box() -> None:
    """A leading car 3.5 m ahead drifting left at 0.5 m/s, both cars at 4 m/s on a straight, its
    boxes jittered by 3 px: the track's ground point is closer to the truth than each box's; it is
    carried through missed detections until the timeout; a box on the roadside is refused."""
    cam = CameraModel.autorally()
    rng = np.random.default_rng(1)
    tr = LeadTracker(timeout_s=0.5)
    odo = (0.0, 0.0, 0.0)
    raw_err, trk_err = [], []
    dt = 50_000_000  # the detector at 20 Hz
    for k in range(60):
        t = k * dt
        ego = (4.0 * t * 1e-9, 0.0, 0.0)
        lead = np.array([3.5, 0.5 * t * 1e-9 - 0.5])  # in base_link (the ego has yaw 0)
        box = np.array(_box(cam, lead)) + rng.normal(0.0, 3.0, 4)
        gp = box_ground_point(tuple(box), cam, tr.cfg)
        assert gp is not None
        assert tr.update(t, gp[0], gp[1], ego)
        if k >= 10:
            raw_err.append(np.hypot(*(gp[0] - lead)))
            trk_err.append(np.hypot(*(tr.position_in(t, ego) - lead)))
        odo = ego
    assert np.sqrt(np.mean(np.square(trk_err))) < 0.6 * np.sqrt(np.mean(np.square(raw_err)))
    t_last = 59 * dt
    # carried through the misses: 0.3 s on, where the car will be (CV), until the timeout
    t = t_last + 300_000_000
    ego = (4.0 * t * 1e-9, 0.0, 0.0)
    p = tr.position_in(t, ego)
    assert tr.alive(t) and p == pytest.approx([3.5, 0.5 * t * 1e-9 - 0.5], abs=0.15)
    assert not tr.alive(t_last + 600_000_000)
    # a box on the roadside 2 m to the right of the car, within the timeout: refused, counted
    t = t_last + 100_000_000
    ego = (4.0 * t * 1e-9, 0.0, 0.0)
    gp = box_ground_point(_box(cam, np.array([3.0, -2.0])), cam, tr.cfg)
    assert gp is not None
    assert not tr.update(t, gp[0], gp[1], ego)
    assert tr.refused == 1 and tr.alive(t)
    del odo
