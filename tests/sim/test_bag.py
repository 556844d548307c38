"""A simulated `solo` bag read back with rosbags: topics, rates, physics and noise figures."""

from __future__ import annotations

import math
import os
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pymap3d
import pytest
from rosbags.highlevel import AnyReader

from twopoint import autorally as ar
from twopoint.autorally import GRAVITY_MPS2
from twopoint.bags import typestore
from twopoint.sim import sensors as S
from twopoint.sim.tracks import load_track

DURATION_S = 20.0
# TWOPOINT_SIM_LAPS=2 runs the same checks on a full 2-lap bag (camera on) and prints the figures:
#   TWOPOINT_SIM_LAPS=2 pytest tests/test_sim_bag.py -s
LAPS = os.environ.get("TWOPOINT_SIM_LAPS")
REST_S = 1.5
NOMINAL = {
    ar.TOPIC_IMU: ("sensor_msgs/msg/Imu", 200.0),
    ar.TOPIC_GPS: ("sensor_msgs/msg/NavSatFix", 20.0),
    ar.TOPIC_WHEELS: ("autorally_msgs/msg/wheelSpeeds", 70.0),
    ar.TOPIC_CHASSIS_STATE: ("autorally_msgs/msg/chassisState", 50.0),
    "/joystick/chassisCommand": ("autorally_msgs/msg/chassisCommand", 40.0),
    ar.TOPIC_GROUND_TRUTH: ("nav_msgs/msg/Odometry", 200.0),
}


def read_all(path: Path) -> tuple[dict[str, str], dict[str, list[tuple[int, Any]]]]:
    types: dict[str, str] = {}
    data: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    with AnyReader([path], default_typestore=typestore()) as reader:
        for c in reader.connections:
            types[c.topic] = c.msgtype
        for c, t, raw in reader.messages():
            data[c.topic].append((t, reader.deserialize(raw, c.msgtype)))
    return types, data


def stamp(m: Any) -> int:
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


@pytest.fixture(scope="module")
def solo(sim_bag):
    if LAPS:
        return read_all(sim_bag("solo", None, 0, laps=float(LAPS)))
    return read_all(sim_bag("solo", DURATION_S, 0, camera__enabled=False))


@pytest.fixture(scope="module")
def gt(solo):
    rows = []
    for t, m in solo[1][ar.TOPIC_GROUND_TRUTH]:
        q = m.pose.pose.orientation
        rows.append(
            (
                (t - S.T0_NS) * 1e-9,
                m.pose.pose.position.x,
                m.pose.pose.position.y,
                2.0 * math.atan2(q.z, q.w),
                m.twist.twist.linear.x,
                m.twist.twist.linear.y,
                m.twist.twist.angular.z,
            )
        )
    return np.array(rows)


def test_every_topic_with_its_type_rate_and_stamps(solo) -> None:
    types, data = solo
    nominal = dict(NOMINAL)
    if LAPS:  # camera on
        nominal[ar.TOPIC_IMAGE_COMPRESSED] = ("sensor_msgs/msg/CompressedImage", 40.0)
        nominal[ar.TOPIC_CAMERA_INFO] = ("sensor_msgs/msg/CameraInfo", 40.0)
    assert set(types) == set(nominal)
    for topic, (msgtype, rate) in nominal.items():
        assert types[topic] == msgtype
        ts = np.array([t for t, _ in data[topic]])
        measured = (len(ts) - 1) / ((ts[-1] - ts[0]) * 1e-9)
        assert measured == pytest.approx(rate, rel=0.02), topic
        assert np.all(np.diff(ts) > 0)
        assert all(stamp(m) == t for t, m in data[topic])
        assert (ts[-1] - S.T0_NS) * 1e-9 > DURATION_S - 0.1
        print(f"{topic}: {msgtype}, {len(ts)} messages, {measured:.3f} Hz (nominal {rate:g})")
    assert {m.header.frame_id for _, m in data[ar.TOPIC_IMU]} == {"imu_link"}
    assert {m.child_frame_id for _, m in data[ar.TOPIC_GROUND_TRUTH]} == {"base_link"}
    assert all(m.orientation_covariance[0] == -1.0 for _, m in data[ar.TOPIC_IMU])


def test_ground_truth_stays_on_the_surface_and_drives(gt) -> None:
    track = load_track("paper_oval")
    xy = gt[:, 1:3]
    assert track.inside(xy, margin_m=0.3).all()  # the 0.6 m wide car stays on the surface
    lat_all = track.lateral_offset(xy)
    print(f"ground truth: max |lateral| {np.abs(lat_all).max():.3f} m (surface half-width 1.5 m)")
    moving = gt[:, 0] > REST_S + 3.0
    assert 3.0 < gt[moving, 4].mean() < 5.0  # the human driver's ~4 m/s
    lat = track.lateral_offset(xy[moving])
    assert lat.std() > 0.05  # the human wanders off the centerline


def test_car_rests_first_and_the_imu_reads_gravity_within_its_noise(solo, gt) -> None:
    cfg = S.ImuSimConfig()
    rest = gt[:, 0] < REST_S - 0.05
    assert np.all(gt[rest, 4] == 0.0)
    imu = [(t, m) for t, m in solo[1][ar.TOPIC_IMU] if (t - S.T0_NS) * 1e-9 < REST_S - 0.05]
    acc = np.array(
        [
            [m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z]
            for _, m in imu
        ]
    )
    gyr = np.array(
        [[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for _, m in imu]
    )
    sigma_a = cfg.accel_noise_density * math.sqrt(cfg.rate_hz)
    sigma_g = cfg.gyro_noise_density * math.sqrt(cfg.rate_hz)
    # mean = gravity + turn-on bias (4 sigma), spread = the white noise (within 20 %)
    assert np.abs(
        acc.mean(0) - [0.0, 0.0, GRAVITY_MPS2]
    ).max() < 4 * cfg.accel_bias_sigma0 + 3 * sigma_a / math.sqrt(len(acc))
    assert np.abs(gyr.mean(0)).max() < 4 * cfg.gyro_bias_sigma0 + 3 * sigma_g / math.sqrt(len(gyr))
    print(
        f"IMU at rest: accel mean {acc.mean(0).round(4)} std {acc.std(0).round(4)} (sigma {sigma_a:.4f})"
    )
    print(
        f"IMU at rest: gyro mean {gyr.mean(0).round(5)} std {gyr.std(0).round(5)} (sigma {sigma_g:.5f})"
    )
    np.testing.assert_allclose(acc.std(0), sigma_a, rtol=0.2)
    np.testing.assert_allclose(gyr.std(0), sigma_g, rtol=0.2)


def test_imu_agrees_with_the_ground_truth_motion_at_its_mount(solo, gt) -> None:
    """Specific force predicted from finite differences of the ground truth, lever arm included."""
    t, yaw, vx, vy, r = gt[:, 0], gt[:, 3], gt[:, 4], gt[:, 5], gt[:, 6]
    c, s = np.cos(yaw), np.sin(yaw)
    vw = np.c_[c * vx - s * vy, s * vx + c * vy]
    aw = np.gradient(vw, t, axis=0)
    ab = np.c_[c * aw[:, 0] + s * aw[:, 1], -s * aw[:, 0] + c * aw[:, 1]]
    rdot = np.gradient(r, t)
    px, py, _ = ar.IMU_MOUNT_M
    fx = ab[:, 0] - rdot * py - r * r * px
    fy = ab[:, 1] + rdot * px - r * r * py
    imu = solo[1][ar.TOPIC_IMU]
    assert [tt for tt, _ in imu] == [tt for tt, _ in solo[1][ar.TOPIC_GROUND_TRUTH]]
    acc = np.array([[m.linear_acceleration.x, m.linear_acceleration.y] for _, m in imu])
    gz = np.array([m.angular_velocity.z for _, m in imu])
    steady = t > REST_S + 0.5
    res = acc[steady] - np.c_[fx, fy][steady]
    assert np.abs(np.median(res, axis=0)).max() < 0.05  # bias-sized
    assert np.percentile(np.abs(res), 90) < 0.08  # noise-sized (sigma 0.021)
    assert np.abs(np.c_[fx, fy][steady]).max() > 2.0  # the run has real cornering in it
    assert np.percentile(np.abs(gz[steady] - r[steady]), 90) < 0.008


def test_wheel_speed_integral_matches_the_ground_truth_path_length(solo, gt) -> None:
    ws = solo[1][ar.TOPIC_WHEELS]
    t = np.array([tt for tt, _ in ws]) * 1e-9
    v = np.array([[m.lfSpeed, m.rfSpeed, m.lbSpeed, m.rbSpeed] for _, m in ws])
    wheel_m = np.trapezoid(v.mean(axis=1), t)
    path_m = np.linalg.norm(np.diff(gt[:, 1:3], axis=0), axis=1).sum()
    assert path_m > 50.0
    print(
        f"wheel-speed distance {wheel_m:.3f} m, ground-truth path {path_m:.3f} m, ratio {wheel_m / path_m:.5f}"
    )
    assert wheel_m == pytest.approx(path_m, rel=0.01)
    rest = (t - S.T0_NS * 1e-9) < REST_S - 0.05
    assert np.all(v[rest] == 0.0)


def test_gps_error_at_the_antenna_has_the_configured_sigma(solo, gt) -> None:
    cfg = S.GpsSimConfig()
    gt_t = np.array([tt for tt, _ in solo[1][ar.TOPIC_GROUND_TRUTH]])
    err = []
    for t, m in solo[1][ar.TOPIC_GPS]:
        assert m.status.status == 2 and m.position_covariance_type == 2
        assert m.position_covariance[0] == pytest.approx(cfg.sigma_h_m**2)
        e, n, u = pymap3d.geodetic2enu(m.latitude, m.longitude, m.altitude, *ar.CCRF_ORIGIN_LLA)
        i = int(np.searchsorted(gt_t, t))
        assert gt_t[i] == t
        _, x, y, yaw = gt[i, :4]
        ax, ay, az = ar.GPS_MOUNT_M
        ant = (
            x + math.cos(yaw) * ax - math.sin(yaw) * ay,
            y + math.sin(yaw) * ax + math.cos(yaw) * ay,
            0.095 + az,
        )
        err.append((e - ant[0], n - ant[1], u - ant[2]))
    err = np.array(err)
    print(
        f"GPS error std e/n/u {err.std(0).round(4)} m over {len(err)} fixes, mean {err.mean(0).round(4)}"
    )
    np.testing.assert_allclose(err.std(0), [cfg.sigma_h_m, cfg.sigma_h_m, cfg.sigma_v_m], rtol=0.2)
    assert np.abs(err.mean(0)).max() < 0.01


def test_gps_outages_and_multipath_outliers(sim_bag) -> None:
    path = sim_bag(
        "solo", 12.0, 3, camera__enabled=False, gps__outages=[[4.0, 6.5]], gps__outlier_fraction=0.1
    )
    _, data = read_all(path)
    fixes = data[ar.TOPIC_GPS]
    ts = np.array([(t - S.T0_NS) * 1e-9 for t, _ in fixes])
    out = np.array([m.status.status == -1 for _, m in fixes])
    assert np.array_equal(out, (ts >= 4.0) & (ts < 6.5))
    assert all(
        math.isnan(m.latitude) and math.isnan(m.altitude)
        for (_, m), o in zip(fixes, out, strict=True)
        if o
    )
    gt_t = np.array([t for t, _ in data[ar.TOPIC_GROUND_TRUTH]])
    jumps = []
    for (t, m), o in zip(fixes, out, strict=True):
        if o:
            continue
        e, n, _ = pymap3d.geodetic2enu(m.latitude, m.longitude, m.altitude, *ar.CCRF_ORIGIN_LLA)
        g = data[ar.TOPIC_GROUND_TRUTH][int(np.searchsorted(gt_t, t))][1].pose.pose.position
        jumps.append(math.hypot(e - g.x, n - g.y))
    jumps = np.array(jumps)
    big = jumps > 1.0
    assert 0.03 < big.mean() < 0.2  # 10 % outliers
    assert np.all((jumps[big] > 2.0 - 0.5) & (jumps[big] < 10.0 + 0.5))  # 2-10 m (+ lever arm)
    assert np.all(jumps[~big] < 0.5)  # the rest: lever arm (0.36 m) + 2 cm noise
