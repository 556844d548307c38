"""The vision runtime's tracks (control/lane_tracker.py, control/lead_tracker.py, control/odometry.py,
deploy/tracking.py): cost maps drawn by autolabel's own geometry for a car driving a circle, with
the noise a net's maps have; boxes projected through the AutoRally camera."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twopoint.autolabel.costmap import CenterlineField
from twopoint.camera import CameraModel, car_box_px
from twopoint.control.features import CostMapFeatureConfig
from twopoint.control.lane_tracker import LaneMeasurement, LaneTracker
from twopoint.control.lead_tracker import REAR_M, LeadTracker, ground_point_m
from twopoint.control.odometry import Odometry, compose, relative_pose
from twopoint.deploy.runtime import PATH_ROWS, PX_PER_M, lane_points, lookahead_angle
from twopoint.poses import planar_matrix
from twopoint.track import Track

STATIONS = np.array([(r + 0.5) / PX_PER_M for r in PATH_ROWS])
RADIUS_M = 8.0


def _circle(radius_m: float, points: int) -> CenterlineField:
    """The cost-map field of a 3 m-wide track whose centreline is a circle about the origin."""
    t = np.linspace(0, 2 * np.pi, points, endpoint=False)
    return CenterlineField(Track(np.c_[radius_m * np.cos(t), radius_m * np.sin(t)], 3.0))


@pytest.fixture(scope="module")
def circle_field() -> CenterlineField:
    return _circle(RADIUS_M, 2000)


def _pose(i: int, offset_m: float = 0.3, radius_m: float = RADIUS_M) -> tuple[float, float, float]:
    """Frame i of a CCW drive round the circle at 4 m/s, 40 Hz, ``offset_m`` inside the line."""
    r = radius_m - offset_m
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
    """On noisy maps of a 8 m circle (3 noise seeds) the tracked angles at 1 m and 3 m are at least
    twice as close to the noise-free map's as each frame's own, and carry no lag (their mean error
    over the seeds is under 0.3 deg: one seed's, over 100 frames, is still a slow wander)."""
    cfg = CostMapFeatureConfig()
    raw_err, track_err = [], []
    for seed in range(3):
        rng = np.random.default_rng(seed)
        tracker = LaneTracker()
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
        assert tracker.gated_frames == 0
    raw, trk = np.degrees(raw_err), np.degrees(track_err)
    raw_rms, trk_rms = np.sqrt(np.nanmean(raw**2, axis=0)), np.sqrt(np.mean(trk**2, axis=0))
    assert np.all(raw_rms > 0.5)  # the noise is real: half a degree and more
    assert np.all(trk_rms < 0.5 * raw_rms), (raw_rms, trk_rms)
    assert np.all(np.abs(trk.mean(axis=0)) < 0.3), trk.mean(axis=0)


def test_lane_track_follows_a_hairpin_past_its_apex() -> None:
    """tight_peanut's curves (3.4 m radius): the lane runs sideways across the view 3.4 m ahead.
    The track, a curve along its own arc, follows it past the apex (its heading relative to the
    car passes 90 deg; offsets at fixed forward distances could not) and its angles stay closer
    to the noise-free map's than each noisy frame's, with no frame refused (3 noise seeds)."""
    field = _circle(3.4, 3000)

    def pose(i: int) -> tuple[float, float, float]:
        return _pose(i, radius_m=3.4)

    cfg = CostMapFeatureConfig()
    raw_err, track_err, reach_deg = [], [], []
    for seed in range(3):
        rng = np.random.default_rng(seed)
        tracker = LaneTracker()
        for i in range(120):
            clean = field.cost(planar_matrix(*pose(i)))
            truth = _angles(lane_points(clean, cfg).path_m)
            meas = lane_points(_noisy(clean, rng), cfg)
            if i:
                tracker.predict(relative_pose(pose(i - 1), pose(i)))
            assert not tracker.update(meas).gated
            if i >= 20:
                path = tracker.path()
                raw_err.append(np.subtract(_angles(meas.path_m), truth))
                track_err.append(np.subtract(_angles(path), truth))
                d = np.diff(path, axis=0)
                reach_deg.append(np.degrees(np.abs(np.arctan2(d[:, 1], d[:, 0]))).max())
    raw, trk = np.degrees(raw_err), np.degrees(track_err)
    assert np.isfinite(trk).all()
    raw_rms, trk_rms = np.sqrt(np.nanmean(raw**2, axis=0)), np.sqrt(np.mean(trk**2, axis=0))
    assert np.all(trk_rms < 0.9 * raw_rms), (raw_rms, trk_rms)
    assert np.median(reach_deg) > 90.0, np.median(reach_deg)


def test_curvature_process_noise_grows_with_the_lane_s_own_curvature() -> None:
    """``process_curvature_gain``: a tight curve's curvature is let wander faster than a straight
    lane's. Fed the same noise-free frames, a tracker with the gain holds the curvature of a 3.4 m
    circle (either way round) less tightly than one without it."""
    from twopoint.control.lane_tracker import LaneTrackerConfig

    cfg = CostMapFeatureConfig()

    radius_m = 3.4
    field = _circle(radius_m, 3000)

    def knot_sigma(gain: float, mirror: bool) -> np.ndarray:
        tracker = LaneTracker(LaneTrackerConfig(process_curvature_gain=gain))
        flip = np.diag([1.0, -1.0, 1.0, 1.0])  # the mirror image: the same curve turning right
        for i in range(30):
            pose = planar_matrix(*_pose(i, radius_m=radius_m))
            meas = lane_points(field.cost(flip @ pose @ flip if mirror else pose), cfg)
            if i:
                d = relative_pose(_pose(i - 1, radius_m=radius_m), _pose(i, radius_m=radius_m))
                tracker.predict((d[0], -d[1], -d[2]) if mirror else d)
            assert not tracker.update(meas).gated
        return np.sqrt(np.diag(tracker.P)[2:])

    for mirror in (False, True):
        plain, gained = knot_sigma(0.0, mirror), knot_sigma(0.05, mirror)
        # the knot at the car most (the frames pin the ones they see far ahead), none less
        assert gained[0] > 1.4 * plain[0] and np.all(gained[:4] > plain[:4]), (plain, gained)


def test_a_frame_showing_another_stretch_of_track_is_gated(circle_field: CenterlineField) -> None:
    """A frame whose lane is another stretch of track (the map as seen from 2.2 m to the right:
    the lane the trace starts on lies 2.2 m to the left, as the far side of tight_peanut's waist
    does) would turn the raw near angle by tens of degrees; the tracker refuses and counts it, its
    lane stays where it was, and the next true frame is taken again."""
    cfg = CostMapFeatureConfig()
    tracker = LaneTracker()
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
    tracker = LaneTracker()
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


def test_lane_track_rides_out_frames_that_disagree_with_each_other(
    circle_field: CenterlineField,
) -> None:
    """Frames the net reads badly for a while (here: twice ``reset_after`` of them, alternately
    the lane 2.2 m to the left and 1.7 m to the right of where it is) are refused, but they do
    not restart the track: no candidate takes two of them in a row. The track rides them out on
    the car's motion and takes the next true frame; each wrong frame on its own would have turned
    the near angle by tens of degrees. The rule before (``confirm_frames=0``: the frame after
    ``reset_after`` refusals restarts the track from itself) restarts onto a wrong one."""
    from twopoint.control.lane_tracker import LaneTrackerConfig

    cfg = CostMapFeatureConfig()
    tracker = LaneTracker()
    old_rule = LaneTracker(LaneTrackerConfig(confirm_frames=0))

    def frame(i: int, offset_m: float = 0.3) -> object:
        return lane_points(circle_field.cost(planar_matrix(*_pose(i, offset_m=offset_m))), cfg)

    for i in range(30):
        for t in (tracker, old_rule):
            if i:
                t.predict(relative_pose(_pose(i - 1), _pose(i)))
            assert not t.update(frame(i)).gated
    n = 2 * tracker.cfg.reset_after
    for i in range(30, 30 + n):
        wrong = frame(i, 0.3 + 2.2) if i % 2 else frame(i, 0.3 - 1.7)
        assert lookahead_angle(wrong.path_m, 1.0).valid
        for t in (tracker, old_rule):
            t.predict(relative_pose(_pose(i - 1), _pose(i)))
        up = tracker.update(wrong)
        assert up.gated and not up.reset, i
        old_rule.update(wrong)
    assert tracker.resets == 0 and tracker.gated_frames == n
    assert old_rule.resets >= 1
    i = 30 + n
    tracker.predict(relative_pose(_pose(i - 1), _pose(i)))
    true_near = _angles(frame(i).path_m)[0]
    up = tracker.update(frame(i))
    assert not up.gated and not up.reset
    assert abs(math.degrees(_angles(tracker.path())[0] - true_near)) < 1.0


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


def _box(
    cam: CameraModel, ego: tuple[float, float, float], lead: tuple[float, float, float]
) -> np.ndarray:
    """The leading car's label box (its body's projection, clipped to the image) from the ego."""
    b = car_box_px(cam, planar_matrix(*ego), planar_matrix(*lead))
    assert b is not None
    return np.clip(b, 0.0, [cam.width, cam.height, cam.width, cam.height])


def _rear_in(ego: tuple[float, float, float], lead: tuple[float, float, float]) -> np.ndarray:
    """The leading car's rear (centre of its rear face, on the ground) in the ego's base_link."""
    return np.array(relative_pose(ego, compose(lead, (REAR_M, 0.0, 0.0)))[:2])


def _rear_errors(
    cam: CameraModel,
    tr: LeadTracker,
    t_ns: int,
    box: np.ndarray,
    ego: tuple[float, float, float],
    lead: tuple[float, float, float],
) -> tuple[float, float]:
    """How far from the true rear (m) the box's bottom-centre ray and the track put it."""
    ray = ground_point_m(0.5 * (box[0] + box[2]), box[3], cam)
    assert ray is not None
    truth = _rear_in(ego, lead)
    return (
        float(np.hypot(*(np.array(ray) - truth))),
        float(np.hypot(*(tr.position_in(t_ns, ego) - truth))),
    )


def test_lead_track_filters_boxes_holds_through_misses_and_gates_a_false_box() -> None:
    """A leading car 3.5 m ahead drifting left at 0.5 m/s, both cars at 4 m/s on a straight, its
    boxes jittered by 3 px: the track's rear is closer to the truth than each box's bottom-centre
    ray; it is carried through missed detections until the timeout; a box on the roadside is
    refused."""
    cam = CameraModel.autorally()
    rng = np.random.default_rng(1)
    tr = LeadTracker(cam, timeout_s=0.5)
    raw_err, trk_err = [], []
    dt = 50_000_000  # the detector at 20 Hz
    drift = math.atan2(0.5, 4.0)

    def lead_at(t_s: float) -> tuple[float, float, float]:
        return 4.0 * t_s + 3.5 - REAR_M * math.cos(drift), 0.5 * t_s - 0.5, drift

    for k in range(60):
        t = k * dt
        ego = (4.0 * t * 1e-9, 0.0, 0.0)
        lead = lead_at(t * 1e-9)
        box = _box(cam, ego, lead) + rng.normal(0.0, 3.0, 4)
        assert tr.update(t, tuple(box), ego)
        if k >= 10:
            e_ray, e_trk = _rear_errors(cam, tr, t, box, ego, lead)
            raw_err.append(e_ray)
            trk_err.append(e_trk)
    assert np.sqrt(np.mean(np.square(trk_err))) < 0.6 * np.sqrt(np.mean(np.square(raw_err)))
    t_last = 59 * dt
    # carried through the misses: 0.3 s on, where the car will be (CV), until the timeout
    t = t_last + 300_000_000
    ego = (4.0 * t * 1e-9, 0.0, 0.0)
    p = tr.position_in(t, ego)
    assert tr.alive(t) and p == pytest.approx(_rear_in(ego, lead_at(t * 1e-9)), abs=0.15)
    assert not tr.alive(t_last + 600_000_000)
    # a box on the roadside 2 m to the right of the car, within the timeout: refused, counted
    t = t_last + 100_000_000
    ego = (4.0 * t * 1e-9, 0.0, 0.0)
    assert not tr.update(t, tuple(_box(cam, ego, (ego[0] + 3.4, -2.0, 0.0))), ego)
    assert tr.refused == 1 and tr.alive(t)
    # a box as large as the image (an untrained net's) has no edge of a car: refused
    assert not tr.update(t, (0.0, 0.0, float(cam.width), float(cam.height)), ego)
    assert tr.refused == 2


def test_lead_track_of_a_car_in_a_curve_is_not_biased_by_its_side() -> None:
    """Both cars on a 5 m-radius circle at 4 m/s, the leading one 4.5 m of arc ahead (yawed 52 deg
    to the ego), boxes jittered by 1 px: its box spans its side, so the bottom-centre ray misses its
    rear by tens of cm; the track, which models the whole box and the turn, finds the rear within
    6 cm once it has seen the turn for 2 s."""
    cam = CameraModel.autorally()
    rng = np.random.default_rng(2)
    tr = LeadTracker(cam, timeout_s=0.5)
    r, v, gap = 5.0, 4.0, 4.5

    def on_circle(s_m: float) -> tuple[float, float, float]:
        phi = s_m / r
        return r * math.sin(phi), r - r * math.cos(phi), phi

    ray_err, trk_err = [], []
    for k in range(80):
        t = k * 50_000_000
        ego = on_circle(v * t * 1e-9)
        lead = on_circle(v * t * 1e-9 + gap)
        box = _box(cam, ego, lead) + rng.normal(0.0, 1.0, 4)
        assert tr.update(t, tuple(box), ego)
        if k >= 40:
            e_ray, e_trk = _rear_errors(cam, tr, t, box, ego, lead)
            ray_err.append(e_ray)
            trk_err.append(e_trk)
    assert np.mean(ray_err) > 0.15
    assert np.mean(trk_err) < 0.06


def test_lead_track_rides_out_the_camera_pitching_on_its_suspension() -> None:
    """The field world's car pitches on its suspension (about 3 Hz) and on the ground: the whole
    box moves up and down together by +-15 px (about 2 deg), which the bottom-centre ray reads as
    metres of range at 5 m. The track, whose box rows share that noise, refuses no box and keeps
    the range within 0.3 m."""
    cam = CameraModel.autorally()
    rng = np.random.default_rng(3)
    tr = LeadTracker(cam, timeout_s=0.5)
    ray_range, trk_range = [], []
    for k in range(100):
        t = k * 50_000_000
        ego = (4.0 * t * 1e-9, 0.0, 0.0)
        lead = (ego[0] + 5.0 - REAR_M, 0.0, 0.0)
        pitch_px = 15.0 * math.sin(2 * math.pi * 3.0 * t * 1e-9 + 0.3)
        box = _box(cam, ego, lead) + np.array([0.0, pitch_px, 0.0, pitch_px])
        box += rng.normal(0.0, 1.0, 4)
        assert tr.update(t, tuple(box), ego)
        if k >= 20:
            ray = ground_point_m(0.5 * (box[0] + box[2]), box[3], cam)
            ray_range.append(np.inf if ray is None else ray[0])
            trk_range.append(tr.position_in(t, ego)[0])
    true_range = _rear_in(ego, lead)[0]
    assert np.ptp(ray_range) > 2.0
    assert np.max(np.abs(np.array(trk_range) - true_range)) < 0.3
    assert tr.refused == 0 and tr.restarts == 1


def test_lane_track_restarts_from_a_state_that_is_no_longer_a_number(
    circle_field: CenterlineField,
) -> None:
    """A field drive on tight_peanut crashed the runtime with LinAlgError (singular S) in the
    lane track's update; whatever drove the state there, a non-finite state or a gain that cannot
    be solved restarts the track from the frame, counted, instead of raising; a frame's
    non-finite points are left out."""
    rng = np.random.default_rng(5)
    cfg = CostMapFeatureConfig()
    tr = LaneTracker()
    meas = lane_points(_noisy(circle_field.cost(planar_matrix(*_pose(0))), rng), cfg)
    assert not tr.update(meas).gated
    tr.P[3, :] = np.inf  # a state the frames drove into a corner
    tr.P[:, 3] = np.inf
    r = tr.update(meas)
    assert r.reset and tr.resets == 1
    assert np.isfinite(tr.P).all() and np.isfinite(tr.z).all()
    assert np.isfinite(_angles(tr.path())).all() and len(tr.path()) > 10
    bad = LaneMeasurement(
        np.r_[meas.path_m[:1], [[np.nan, 0.1]], meas.path_m[1:]],
        np.r_[meas.width_px[:1], [5.0], meas.width_px[1:]],
        np.r_[meas.contrast[:1], [0.4], meas.contrast[1:]],
    )
    assert tr.update(bad).accepted == len(meas.path_m)
    assert np.isfinite(tr.z).all()


def test_lane_track_restarts_from_a_covariance_that_is_no_longer_positive(
    circle_field: CenterlineField,
) -> None:
    """tight_peanut drives warned "invalid value encountered in sqrt" in the gate: rounding had
    left a station's variance below zero, so the gate compared against nan and refused nothing,
    and the read-out dropped every station from there on. Such a state restarts the track from
    the frame, counted, and the angles come from it."""
    rng = np.random.default_rng(6)
    cfg = CostMapFeatureConfig()
    tr = LaneTracker()
    meas = lane_points(_noisy(circle_field.cost(planar_matrix(*_pose(0))), rng), cfg)
    assert not tr.update(meas).gated
    tr.P[4, 4] = -1e-4
    with np.errstate(invalid="raise"):  # no sqrt of a negative number on the way
        r = tr.update(meas)
    assert r.reset and tr.resets == 1 and r.accepted == len(meas.path_m)
    assert np.all(np.linalg.eigvalsh(tr.P) > 0)
    assert np.isfinite(_angles(tr.path())).all() and len(tr.path()) > 10
