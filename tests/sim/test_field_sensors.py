"""The field world's sensors and people, checked from the bags they write (``world=field``).

Two shared field bags (session cache of ``sim_bag``, camera off: fast): a 60 s ``solo`` run with
the wheel odometry on, and a 50 s ``survey`` lap; a 3 s ``solo`` run with the camera for the
frames' delivery. Seed 6 draws an RTK float episode at 14-29 s and rear wheels whose radius errors
differ by 5 %, so that each check fails when its effect is missing. The ideal world's bags of the
same runs give the baselines.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pymap3d
import pytest
from scipy.spatial.transform import Rotation

from twopoint import autorally as ar
from twopoint.bags import read_messages, stamp_ns
from twopoint.camera import CameraModel
from twopoint.config import compose
from twopoint.sim.image_effects import ImageEffects, box_lengths
from twopoint.sim.scenario import build_cars
from twopoint.sim.sensors import CameraConfig
from twopoint.sim.tracks import load_track

SEED = 6
SOLO_S = 60.0
SURVEY_S = 50.0
ODOM = "/odom"
Bag = dict[str, list[tuple[int, Any]]]  # topic -> [(record time ns, message)]


def read(path: Path, topics: list[str]) -> Bag:
    out: Bag = defaultdict(list)
    for m in read_messages(path, topics):
        out[m.topic].append((m.t_ns, m.msg))
    return out


@pytest.fixture(scope="module")
def field_solo(sim_bag: Callable[..., Path]) -> Bag:
    path = sim_bag(
        "solo", SOLO_S, SEED, world="field", camera__enabled=False, wheels__odometry_topic=ODOM
    )
    return read(path, [ar.TOPIC_GPS, ar.TOPIC_GROUND_TRUTH, ar.TOPIC_WHEELS, ODOM])


@pytest.fixture(scope="module")
def ideal_solo(sim_bag: Callable[..., Path]) -> Bag:
    path = sim_bag("solo", SOLO_S, SEED, camera__enabled=False)
    return read(path, [ar.TOPIC_GPS, ar.TOPIC_GROUND_TRUTH, ar.TOPIC_WHEELS])


def field_cars(scenario: str) -> list[Any]:
    """The cars of the field run (what the seed drew), built as the bag's run built them."""
    cfg = compose("simulate", ["world=field", "camera.enabled=false"])
    return build_cars(scenario, load_track(cfg.track), cfg, SEED)


# ----- RTK GPS -------------------------------------------------------------------------------------
def gps_errors(bag: Bag) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ENU error of each fix at the true antenna (N, 3), status (N,), covariance[0] (N,))."""
    truth = {stamp_ns(m.header): m for _, m in bag[ar.TOPIC_GROUND_TRUTH]}
    mount = np.asarray(ar.GPS_MOUNT_M)
    err, status, cov = [], [], []
    for _, fix in bag[ar.TOPIC_GPS]:
        gt = truth[stamp_ns(fix.header)]
        p, q = gt.pose.pose.position, gt.pose.pose.orientation
        antenna = np.array([p.x, p.y, p.z]) + Rotation.from_quat([q.x, q.y, q.z, q.w]).apply(mount)
        enu = pymap3d.geodetic2enu(fix.latitude, fix.longitude, fix.altitude, *ar.CCRF_ORIGIN_LLA)
        err.append(np.asarray(enu) - antenna)
        status.append(int(fix.status.status))
        cov.append(float(fix.position_covariance[0]))
    return np.array(err), np.array(status), np.array(cov)


def block_mean_ratio(horizontal_err: np.ndarray, n: int = 20) -> float:
    """Mean square of the 1 s (``n`` fixes) block means over the raw mean square."""
    k = len(horizontal_err) // n * n
    e = horizontal_err[:k]
    blocks = e.reshape(-1, n, e.shape[1]).mean(axis=1)
    return float((blocks**2).mean() / (e**2).mean())


def test_gps_error_is_time_correlated(field_solo: Bag, ideal_solo: Bag) -> None:
    err, status, _ = gps_errors(field_solo)
    fixed = err[status == 2, :2]
    rms = float(np.sqrt((fixed**2).mean()))
    assert 0.004 < rms < 0.03, rms  # about 1 cm per axis
    assert block_mean_ratio(fixed) >= 0.3
    ideal, ideal_status, _ = gps_errors(ideal_solo)
    assert np.all(ideal_status == 2)
    assert block_mean_ratio(ideal[:, :2]) < 0.15  # white: about 1/20


def test_gps_float_episode(field_solo: Bag) -> None:
    err, status, cov = gps_errors(field_solo)
    t = np.array([stamp_ns(m.header) for _, m in field_solo[ar.TOPIC_GPS]]) * 1e-9
    floating = status == 1
    assert floating.any() and (status == 2).any()
    assert set(np.unique(status)) == {1, 2}
    # one contiguous episode of 5-15 s (the seed's), with its own reported covariance
    idx = np.flatnonzero(floating)
    assert np.all(np.diff(idx) == 1)
    assert 5.0 - 0.06 <= t[idx[-1]] - t[idx[0]] <= 15.0
    assert np.allclose(cov[floating], 0.15**2 + 0.005**2 + 0.01**2)
    assert np.allclose(cov[~floating], 0.005**2 + 0.01**2)
    rms_float = np.sqrt((err[floating, :2] ** 2).mean())
    rms_fixed = np.sqrt((err[~floating, :2] ** 2).mean())
    assert rms_float > 2.0 * rms_fixed


def test_gps_latency(field_solo: Bag, ideal_solo: Bag) -> None:
    late = [rec - stamp_ns(m.header) for rec, m in field_solo[ar.TOPIC_GPS]]
    assert set(late) == {50_000_000}
    assert {rec - stamp_ns(m.header) for rec, m in ideal_solo[ar.TOPIC_GPS]} == {0}


# ----- wheels --------------------------------------------------------------------------------------
WHEEL_STEP = 2.0 * math.pi * ar.AXLE_HEIGHT_M / 20 / 0.1  # 20 ticks a turn counted over 0.1 s


def wheel_array(bag: Bag) -> np.ndarray:
    return np.array([[m.lfSpeed, m.rfSpeed, m.lbSpeed, m.rbSpeed] for _, m in bag[ar.TOPIC_WHEELS]])


def test_wheel_speeds_on_the_hall_lattice(field_solo: Bag, ideal_solo: Bag) -> None:
    w = wheel_array(field_solo)
    assert w.max() > 3.0
    k = w / WHEEL_STEP
    assert np.abs(k - np.round(k)).max() < 1e-9
    assert len(np.unique(np.round(k))) > 5
    wi = wheel_array(ideal_solo)
    ki = wi[wi > 0.5] / WHEEL_STEP
    assert np.mean(np.abs(ki - np.round(ki)) < 1e-6) < 0.01


def rear_ratios(bag: Bag) -> np.ndarray:
    """Measured over expected (ground-truth twist) rear-wheel distance while driving."""
    truth = {stamp_ns(m.header): m.twist.twist for _, m in bag[ar.TOPIC_GROUND_TRUTH]}
    meas, expect = np.zeros(2), np.zeros(2)
    half = 0.5 * ar.TRACK_WIDTH_M
    for _, m in bag[ar.TOPIC_WHEELS]:
        tw = truth.get(stamp_ns(m.header))
        if tw is None or tw.linear.x < 1.0:
            continue
        meas += (m.lbSpeed, m.rbSpeed)
        expect += (tw.linear.x - half * tw.angular.z, tw.linear.x + half * tw.angular.z)
    return meas / expect


def test_wheel_radius_errors(field_solo: Bag, ideal_solo: Bag) -> None:
    (car,) = field_cars("solo")
    drawn = np.array(car.rig.wheels.scale[2:])  # lb, rb
    assert abs(drawn[0] - drawn[1]) > 0.03  # the seed's: the check below could not pass by chance
    ratio = rear_ratios(field_solo)
    assert np.allclose(ratio, drawn, atol=0.006), (ratio, drawn)
    ideal = rear_ratios(ideal_solo)
    assert np.allclose(ideal, 1.0, atol=0.006), ideal


def test_odometry_output(field_solo: Bag) -> None:
    odom = field_solo[ODOM]
    wheels = field_solo[ar.TOPIC_WHEELS]
    assert len(odom) == len(wheels) > 0
    truth = {stamp_ns(m.header): m.twist.twist for _, m in field_solo[ar.TOPIC_GROUND_TRUTH]}
    dv, dw = [], []
    for (t_o, o), (t_w, w) in zip(odom, wheels, strict=True):
        assert t_o == t_w == stamp_ns(o.header)
        assert (o.header.frame_id, o.child_frame_id) == (ar.FRAME_ODOM, ar.FRAME_BASE)
        v, r = o.twist.twist.linear.x, o.twist.twist.angular.z
        assert v == pytest.approx(0.5 * (w.lbSpeed + w.rbSpeed))
        assert r == pytest.approx((w.rbSpeed - w.lbSpeed) / ar.TRACK_WIDTH_M)
        gt = truth.get(stamp_ns(o.header))
        if gt is not None and gt.linear.x > 1.0:
            dv.append(v - gt.linear.x)
            dw.append(r - gt.angular.z)
    dv_a, dw_a = np.abs(dv), np.array(dw)
    # within the quantisation (plus the radius errors, up to a few % of 4-5 m/s)
    assert np.median(dv_a) < 0.5 * WHEEL_STEP
    assert dv_a.max() < 1.5 * WHEEL_STEP
    assert np.abs(dw_a).max() < 2.5 * WHEEL_STEP / ar.TRACK_WIDTH_M
    # the rate error is the quantisation's and the radius errors' (no bias beyond them)
    (car,) = field_cars("solo")
    lb, rb = car.rig.wheels.scale[2:]
    assert abs(np.mean(dv)) < 0.02 + 6.0 * abs(0.5 * (lb + rb) - 1.0)  # 6 m/s: above the speeds
    # the pose is dead-reckoned from the twist: it moved, and it is not to be fused as a pose
    last = odom[-1][1].pose
    assert math.hypot(last.pose.position.x, last.pose.position.y) > 1.0
    assert last.covariance[0] >= 1e3


# ----- camera --------------------------------------------------------------------------------------
def test_frames_are_recorded_at_delivery(sim_bag: Callable[..., Path]) -> None:
    topics = [ar.TOPIC_IMAGE_COMPRESSED, ar.TOPIC_CAMERA_INFO, ar.TOPIC_IMU]
    field = read(sim_bag("solo", 3.0, SEED, world="field"), topics)
    ideal = read(sim_bag("solo", 3.0, SEED), topics)
    for topic in (ar.TOPIC_IMAGE_COMPRESSED, ar.TOPIC_CAMERA_INFO):
        late = np.array([rec - stamp_ns(m.header) for rec, m in field[topic]]) * 1e-9
        assert len(late) >= 100
        assert np.all((late >= 0.030 - 1e-9) & (late <= 0.050 + 1e-9)), late
        assert late.std() > 0.003  # drawn per frame
        stamps = [stamp_ns(m.header) for _, m in field[topic]]
        assert stamps == sorted(stamps)
        assert np.all(np.diff(stamps) == 25_000_000)  # exposures keep the 40 Hz
        assert {rec - stamp_ns(m.header) for rec, m in ideal[topic]} == {0}
    imu = [stamp_ns(m.header) for _, m in field[ar.TOPIC_IMU]]
    assert {rec - s for (rec, _), s in zip(field[ar.TOPIC_IMU], imu, strict=True)} == {0}


def effects(**kw: Any) -> ImageEffects:
    cfg = CameraConfig(**kw)
    return ImageEffects(cfg, CameraModel.autorally(cfg.width, cfg.height), np.random.default_rng(0))


def pose(x: float, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[0, 3] = x
    return T


def test_vignetting_darkens_the_corners() -> None:
    fx = effects(vignetting=0.3)
    out = fx.apply(np.full((512, 640, 3), 200, np.uint8), 0, pose(0.0, 0.0))
    centre, corner = float(out[256, 320].mean()), float(out[0, 0].mean())
    assert centre == pytest.approx(200.0, abs=2.0)
    assert corner == pytest.approx(0.7 * 200.0, abs=3.0)


def test_exposure_and_white_balance_drift() -> None:
    fx = effects(exposure_sigma=0.1, white_balance_sigma=0.03)
    img = np.full((512, 640, 3), 120, np.uint8)
    gains = []
    for k in range(400):  # 10 s at 40 Hz
        fx.apply(img.copy(), k * 25_000_000, pose(0.0, 0.0))
        gains.append(fx.last_gain_bgr.copy())
    g = np.array(gains)
    assert 0.02 < np.std(np.log(g[:, 1])) < 0.3  # the exposure moves, slowly
    assert np.abs(np.diff(np.log(g[:, 1]))).max() < 0.05
    assert np.std(np.log(g[:, 2] / g[:, 0])) > 0.005  # red against blue too


def test_motion_blur_grows_with_speed_and_yaw_rate() -> None:
    img = np.zeros((512, 640, 3), np.uint8)
    img[:, ::16] = 255  # vertical stripes: a horizontal blur smears them
    img[::16] = 255  # horizontal stripes: the ground's vertical blur smears them

    def sharpness(x_m: float, yaw: float) -> tuple[float, float]:
        fx = effects(exposure_time_s=0.006)
        fx.apply(img.copy(), 0, pose(0.0, 0.0))
        out = fx.apply(img.copy(), 25_000_000, pose(x_m, yaw))
        return float(out[:200].std()), float(out[300:].std())

    still = sharpness(0.0, 0.0)
    fast = sharpness(0.2, 0.0)  # 8 m/s: the ground blurs, the far scene does not
    turning = sharpness(0.0, 0.05)  # 2 rad/s: everything blurs sideways
    assert still[1] > 1.2 * fast[1] and still[0] == pytest.approx(fast[0])
    assert still[0] > 1.2 * turning[0]
    assert box_lengths(1.0, 0.0, 15) == (1, 1)
    assert box_lengths(40.0, 0.0, 15) == (15, 1)
    assert box_lengths(0.3, 6.0, 15) == (1, 6)


# ----- people --------------------------------------------------------------------------------------
def lateral_offsets(path: Path, after_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(times s, lateral offset from the true centerline) of the ground truth after ``after_s``."""
    track = load_track("paper_oval")
    gt = [m for _, m in read(path, [ar.TOPIC_GROUND_TRUTH])[ar.TOPIC_GROUND_TRUTH]]
    t = np.array([stamp_ns(m.header) for m in gt]) * 1e-9
    t -= t[0]
    xy = np.array([[m.pose.pose.position.x, m.pose.pose.position.y] for m in gt])
    keep = t >= after_s
    return t[keep], track.project(xy[keep]).lateral_m


def test_survey_lap_wanders(sim_bag: Callable[..., Path]) -> None:
    _, lat = lateral_offsets(
        sim_bag("survey", SURVEY_S, SEED, world="field", camera__enabled=False), 8.0
    )
    _, ideal = lateral_offsets(sim_bag("survey", SURVEY_S, SEED, camera__enabled=False), 8.0)
    sigma = 0.15
    assert 0.5 * sigma < lat.std() < 1.6 * sigma, lat.std()
    assert np.abs(ideal).max() < 0.1 and ideal.std() < 0.03, ideal.std()


def test_start_pose_where_a_person_puts_it(sim_bag: Callable[..., Path]) -> None:
    track = load_track("paper_oval")
    (car,) = field_cars("survey")
    assert abs(car.start_lateral_m) > 0.05 and abs(car.start_heading_rad) > math.radians(1.0)
    for world, lat0, head0 in (
        ("field", car.start_lateral_m, car.start_heading_rad),
        ("ideal", 0.0, 0.0),
    ):
        path = sim_bag("survey", SURVEY_S, SEED, world=world, camera__enabled=False)
        first = next(read_messages(path, [ar.TOPIC_GROUND_TRUTH])).msg
        p, q = first.pose.pose.position, first.pose.pose.orientation
        proj = track.project(np.array([[p.x, p.y]]))
        yaw = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_euler("zyx")[0]
        along = float(track.heading(0.0))  # the run starts at arc length 0
        dyaw = math.atan2(math.sin(yaw - along), math.cos(yaw - along))
        assert float(proj.lateral_m[0]) == pytest.approx(lat0, abs=2e-3)
        assert dyaw == pytest.approx(head0, abs=2e-3)


def test_float_episodes_and_correlation_time_are_drawn_per_run() -> None:
    """Over many seeded receivers: about one float episode per 2 min of 5-15 s, tau in [30, 120]."""
    from twopoint.sim.sensors import T0_NS, Gps

    cfg = compose("simulate", ["world=field"]).gps
    episodes, taus = [], []
    for seed in range(40):
        gps = Gps(cfg, np.random.default_rng(seed), T0_NS)
        gps.in_float(600.0)  # draws the episodes of the first 10 min
        episodes += [(a, b) for a, b in gps.float_episodes if b <= 600.0]
        taus.append(gps.gm_tau_s)
    per_min = len(episodes) / (40 * 10.0)
    assert 0.35 < per_min < 0.55, per_min  # 0.5 a minute less the time spent floating
    durations = np.array([b - a for a, b in episodes])
    assert durations.min() >= 5.0 and durations.max() <= 15.0
    assert 30.0 <= min(taus) and max(taus) <= 120.0 and np.std(taus) > 15.0
    ideal = Gps(compose("simulate", ["world=ideal"]).gps, np.random.default_rng(0), T0_NS)
    assert ideal.gm is None and not ideal.in_float(300.0) and ideal.latency_ns == 0
