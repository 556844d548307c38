"""Localization: wheel-speed factor Jacobians, evaluation numbers, bad input, simulated and real bags."""

from __future__ import annotations

import json
import math
from pathlib import Path

import gtsam
import numpy as np
import pymap3d
import pytest

import twopoint.localization.localize as localize_cmd
from twopoint.autorally import CCRF_ORIGIN_LLA
from twopoint.bags import (
    IMU,
    NAVSATFIX,
    AtomicBagWriter,
    bag_topics,
    header,
    msg,
    read_messages,
    stamp_ns,
)
from twopoint.config import compose
from twopoint.errors import TwopointError
from twopoint.localization.config import LocalizeConfig, SensorsConfig
from twopoint.localization.evaluate import associate, errors
from twopoint.localization.factors import body_velocity_factor
from twopoint.localization.measurements import MessageParser
from twopoint.localization.online import OnlineEstimator
from twopoint.localization.pipeline import localize_samples, read_samples
from twopoint.poses import Trajectory, read_ground_truth, read_trajectory, read_tum, write_tum

REAL_BAG = Path(__file__).resolve().parents[3] / "shared" / "data" / "robot_localization_test1.bag"


def localize_cfg(*overrides: str) -> LocalizeConfig:
    return compose("localize", ["bag=x", "out=y", "estimator.progress=false", *overrides])


# ----- the wheel-speed factor -------------------------------------------------------------------
def test_body_velocity_factor_jacobians_match_numerical() -> None:
    rng = np.random.default_rng(3)
    x, v = gtsam.symbol("x", 0), gtsam.symbol("v", 0)
    f = body_velocity_factor(x, v, np.array([2.0, 0.1, -0.05]), np.array([0.1, 0.2, 0.3]))
    for _ in range(5):
        pose = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3)), rng.normal(size=3))
        vel = rng.normal(size=3) * 3
        vals = gtsam.Values()
        vals.insert(x, pose)
        vals.insert(v, vel)
        lin = f.linearize(vals)
        A, _ = lin.jacobian()  # whitened [H_pose (3x6) | H_vel (3x3)]
        e0 = f.whitenedError(vals)
        num = np.zeros((3, 9))
        eps = 1e-6
        for i in range(9):
            d = np.zeros(9)
            d[i] = eps
            vp = gtsam.Values()
            vp.insert(x, pose.retract(d[:6]))
            vp.insert(v, vel + d[6:])
            vm = gtsam.Values()
            vm.insert(x, pose.retract(-d[:6]))
            vm.insert(v, vel - d[6:])
            num[:, i] = (f.whitenedError(vp) - f.whitenedError(vm)) / (2 * eps)
        np.testing.assert_allclose(A, num, atol=1e-6)
        # the error itself: R^T v - measured, whitened
        expected = (pose.rotation().matrix().T @ vel - np.array([2.0, 0.1, -0.05])) / [
            0.1,
            0.2,
            0.3,
        ]
        np.testing.assert_allclose(e0, expected, atol=1e-12)


# ----- evaluation ---------------------------------------------------------------------------------
def _circle(t: np.ndarray, yaw_off: float = 0.0, dx: float = 0.0) -> np.ndarray:
    T = np.tile(np.eye(4), (len(t), 1, 1))
    yaw = 0.3 * t + math.pi / 2 + yaw_off
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = (
        np.cos(yaw),
        -np.sin(yaw),
        np.sin(yaw),
        np.cos(yaw),
    )
    T[:, 0, 3] = 10 * np.cos(0.3 * t) + dx
    T[:, 1, 3] = 10 * np.sin(0.3 * t)
    return T


def test_evaluate_known_offsets(tmp_path: Path) -> None:
    t_gt = 1.6e9 + np.arange(0, 20, 0.005)
    t_est = 1.6e9 + np.arange(0, 20, 0.1) + 0.002  # nearest gt stamp is 2 ms away
    gt = _circle(t_gt - 1.6e9)
    est = _circle(t_est - 0.002 - 1.6e9, yaw_off=math.radians(1.0), dx=0.1)
    write_tum(tmp_path / "est.tum", Trajectory.from_arrays(np.round(t_est * 1e9), est))
    write_tum(tmp_path / "gt.tum", Trajectory.from_arrays(np.round(t_gt * 1e9), gt))
    e, g = read_tum(tmp_path / "est.tum"), read_trajectory(tmp_path / "gt.tum")
    te, Te, tg, Tg = e.t_ns * 1e-9, e.world_T_base, g.t_ns * 1e-9, g.world_T_base
    r = errors(te, Te, tg, Tg, max_diff_s=0.01)
    assert r["pairs"] == len(t_est)
    assert r["position_rmse_m"] == pytest.approx(0.1, abs=1e-5)
    assert r["position_max_m"] == pytest.approx(0.1, abs=1e-5)
    assert r["heading_rmse_deg"] == pytest.approx(1.0, abs=1e-4)
    # evo -a: the constant offset disappears under SE(3) alignment
    assert errors(te, Te, tg, Tg, align=True)["position_rmse_m"] < 1e-4
    # too strict a max_diff leaves nothing
    with pytest.raises(TwopointError):
        errors(te, Te, tg, Tg, max_diff_s=0.001)


def test_associate_pairs_shorter_to_longer() -> None:
    a = np.array([0.0, 1.0, 2.0, 3.0])
    b = np.array([0.004, 0.995, 2.5, 3.02, 10.0, 11.0])
    ia, ib = associate(a, b, 0.01)
    assert ia.tolist() == [0, 1] and ib.tolist() == [0, 1]


# ----- bad input ----------------------------------------------------------------------------------
def _imu_msg(t_ns: int) -> object:
    v3 = msg("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=9.8)
    return msg(
        IMU,
        header=header(t_ns, "imu_link"),
        orientation=msg("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=np.r_[-1.0, np.zeros(8)],
        angular_velocity=msg("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=0.0),
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=v3,
        linear_acceleration_covariance=np.zeros(9),
    )


def _fix_msg(t_ns: int, status: int, lat: float, lon: float, alt: float) -> object:
    return msg(
        NAVSATFIX,
        header=header(t_ns, "gps"),
        status=msg("sensor_msgs/msg/NavSatStatus", status=status, service=1),
        latitude=lat,
        longitude=lon,
        altitude=alt,
        position_covariance=np.diag([4e-4, 4e-4, 1.6e-3]).ravel(),
        position_covariance_type=2,
    )


def test_missing_gps_topic_lists_the_bag_topics(tmp_path: Path) -> None:
    bag = tmp_path / "imu_only.bag"
    with AtomicBagWriter(bag) as w:
        for i in range(5):
            w.write("/imu/imu", 1_600_000_000_000_000_000 + i * 5_000_000, _imu_msg(i))
    with pytest.raises(TwopointError, match=r"missing topic\(s\) /gpsRoverStatus.*/imu/imu"):
        read_samples(bag, SensorsConfig(), progress=False)


def test_parser_counts_no_fix_and_out_of_order() -> None:
    p = MessageParser(SensorsConfig())
    t0 = 1_600_000_000_000_000_000
    lat, lon, alt = CCRF_ORIGIN_LLA
    assert p.parse("/gpsRoverStatus", t0, _fix_msg(t0, -1, math.nan, math.nan, math.nan)) is None
    s = p.parse("/gpsRoverStatus", t0 + 1, _fix_msg(t0 + 1, 2, lat, lon, alt + 1.0))
    assert s is not None and np.allclose(s.enu, [0, 0, 1.0], atol=1e-6)
    assert p.parse("/imu/imu", t0 + 10, _imu_msg(t0 + 10)) is not None
    assert p.parse("/imu/imu", t0 + 5, _imu_msg(t0 + 5)) is None  # older than the last one
    assert p.stats.gps_no_fix == 1 and p.stats.out_of_order == {"/imu/imu": 1}


def test_gps_vertical_floor_and_sigma_scale() -> None:
    sensors = SensorsConfig()
    sensors.gps.use_covariance = True
    sensors.gps.vertical_sigma_min_m = 30.0
    sensors.gps.sigma_scale = 3.0
    sensors.gps.huber_k = 0.0
    sensors.gps.base_p_antenna_m = [0.0, 0.0, 0.0]
    t0 = 1_600_000_000_000_000_000
    s = MessageParser(sensors).parse("/gpsRoverStatus", t0, _fix_msg(t0, 2, *CCRF_ORIGIN_LLA))
    assert s is not None and np.allclose(s.sigma, [0.02, 0.02, 30.0])  # covariance, then floor
    model = OnlineEstimator(sensors).model
    f = model.gps_factor(0, np.array([1.0, 0.0, 0.0]), s.sigma)
    vals = gtsam.Values()
    vals.insert(gtsam.symbol("x", 0), gtsam.Pose3())
    # a 1 m east miss, whitened by 0.02 m * 3 (plain Gaussian)
    assert f.error(vals) == pytest.approx(0.5 * (1.0 / 0.06) ** 2, rel=1e-6)


def test_online_estimator_is_none_before_initialisation() -> None:
    est = OnlineEstimator(LocalizeConfig())
    t0 = 1_600_000_000_000_000_000
    for i in range(50):
        est.add("/imu/imu", t0 + i * 5_000_000, _imu_msg(t0 + i * 5_000_000))
    assert est.latest() is None


# ----- simulated bags -----------------------------------------------------------------------------
def _gt(bag: Path) -> tuple[np.ndarray, np.ndarray]:
    g = read_ground_truth(bag)
    return g.t_ns * 1e-9, g.world_T_base


def _run(bag: Path, mode: str, *overrides: str):  # type: ignore[no-untyped-def]
    cfg = localize_cfg(*overrides)
    samples, parser = read_samples(bag, cfg.sensors, progress=False)
    return localize_samples(samples, parser, cfg.sensors, cfg.estimator, mode, timing=True)


def _err(res, bag: Path, window: tuple[float, float] | None = None) -> dict:  # type: ignore[no-untyped-def]
    tg, Tg = _gt(bag)
    tr = res.trajectory
    return errors(tr.t_ns * 1e-9, tr.world_T_base, tg, Tg, 0.01, False, window)


def test_sim_batch_and_online_accuracy(sim_bag) -> None:  # type: ignore[no-untyped-def]
    bag = sim_bag("solo", 25.0, 0, camera__enabled=False)
    batch = _run(bag, "batch")
    e = _err(batch, bag)
    assert e["position_rmse_m"] <= 0.02 and e["heading_rmse_deg"] <= 0.5, e
    online = _run(bag, "online")
    assert _err(online, bag)["position_rmse_m"] <= 0.05
    assert online.update_latency_s and np.median(online.update_latency_s) < 0.05
    assert batch.gps_rejected == 0 and batch.outages == []


def test_sim_outliers_rejected_and_counted(sim_bag) -> None:  # type: ignore[no-untyped-def]
    bag = sim_bag("solo", 25.0, 2, camera__enabled=False, gps__outlier_fraction=0.05)
    # the true outliers: fixes more than 1 m from the true antenna position
    tg, Tg = _gt(bag)
    n_out = 0
    for m in read_messages(bag, ["/gpsRoverStatus"]):
        enu = np.array(
            pymap3d.geodetic2enu(m.msg.latitude, m.msg.longitude, m.msg.altitude, *CCRF_ORIGIN_LLA)
        )
        i = int(np.argmin(np.abs(tg - m.t_ns * 1e-9)))
        ant = Tg[i, :3, 3] + Tg[i, :3, :3] @ np.array([-0.36, 0.0, 0.136])
        n_out += int(np.hypot(*(enu[:2] - ant[:2])) > 1.0)
    assert n_out >= 10
    res = _run(bag, "batch")
    assert res.gps_rejected == n_out
    assert _err(res, bag)["position_rmse_m"] <= 0.03


def test_sim_outage_carried_and_reported(sim_bag) -> None:  # type: ignore[no-untyped-def]
    bag = sim_bag("solo", 25.0, 0, camera__enabled=False, gps__outages="[[12.0,20.0]]")
    res = _run(bag, "batch")
    assert len(res.outages) == 1
    a, b = res.outages[0]
    assert a == pytest.approx(12.0, abs=0.1) and b == pytest.approx(20.0, abs=0.1)
    assert res.gps_no_fix == pytest.approx(8 * 20, abs=2)
    assert _err(res, bag, (12.0, 20.0))["position_max_m"] <= 0.30


def test_localize_command_writes_tum_json_bag(sim_bag, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    bag = sim_bag("solo", 25.0, 0, camera__enabled=False)
    cfg = localize_cfg(f"bag={bag}", f"out={tmp_path / 'run'}", "mode=online")
    rep = localize_cmd.run(cfg)
    j = json.loads((tmp_path / "run.json").read_text())
    assert j["mode"] == "online" and j["enu_origin_lla"] == list(CCRF_ORIGIN_LLA)
    assert j["gps_fixes_used"] == rep["gps_fixes_used"] > 400
    assert "run_time_s" in j and j["outages_s"] == []
    tum = read_tum(tmp_path / "run.tum")
    t, T = tum.t_ns * 1e-9, tum.world_T_base
    assert len(t) == j["poses"] and np.all(np.diff(t) > 0)
    assert bag_topics(tmp_path / "run.bag") == {"/pose_estimate": "nav_msgs/msg/Odometry"}
    # /pose_estimate carries the same poses as the TUM file
    odoms = [m.msg for m in read_messages(tmp_path / "run.bag", ["/pose_estimate"])]
    assert len(odoms) == len(t)
    mid = len(t) // 2
    p = odoms[mid].pose.pose.position
    np.testing.assert_allclose([p.x, p.y, p.z], T[mid, :3, 3], atol=1e-4)
    assert stamp_ns(odoms[mid].header) * 1e-9 == pytest.approx(t[mid], abs=1e-6)


# ----- the real bag -------------------------------------------------------------------------------
@pytest.mark.skipif(not REAL_BAG.is_file(), reason=f"real data not present at {REAL_BAG}")
def test_real_bag_end_to_end_within_gps(real_all_gps) -> None:  # type: ignore[no-untyped-def]
    res = real_all_gps
    tr = res.trajectory
    assert res.origin_lla[0] == pytest.approx(42.375812, abs=1e-5)  # first_fix origin
    fixes = []
    for m in read_messages(REAL_BAG, ["/fix"]):
        fixes.append(
            (
                m.msg.header.stamp.sec + m.msg.header.stamp.nanosec * 1e-9,
                *pymap3d.geodetic2enu(
                    m.msg.latitude, m.msg.longitude, m.msg.altitude, *res.origin_lla
                ),
            )
        )
    g = np.array(fixes)
    t = tr.t_ns * 1e-9
    ok = (g[:, 0] >= t[0]) & (g[:, 0] <= t[-1])
    px = np.interp(g[ok, 0], t, tr.world_T_base[:, 0, 3])
    py = np.interp(g[ok, 0], t, tr.world_T_base[:, 1, 3])
    rms = float(np.sqrt(np.mean((px - g[ok, 1]) ** 2 + (py - g[ok, 2]) ** 2)))
    print(f"\nreal bag, every fix: {rms:.3f} m RMS from the fixes")
    assert rms <= 1.5, rms
    # the SBAS altitude drifts ~35 m on a flat lot: followed, it used to pitch the track ~15 deg
    pitch = np.arcsin(np.clip(-tr.world_T_base[:, 2, 0], -1.0, 1.0))
    assert np.degrees(np.abs(pitch)).max() <= 6.0


@pytest.mark.skipif(not REAL_BAG.is_file(), reason=f"real data not present at {REAL_BAG}")
def test_real_bag_last_minute_without_gps_is_reported(real_all_gps) -> None:  # type: ignore[no-untyped-def]
    cfg = localize_cfg("sensors=robot_localization")
    samples, parser = read_samples(REAL_BAG, cfg.sensors, progress=False)
    res = localize_samples(samples, parser, cfg.sensors, cfg.estimator, "batch", 335.0)
    assert res.gps_withheld > 140 and res.outages[-1][1] - res.outages[-1][0] >= 60.0
    rep = localize_cmd.report(res, str(REAL_BAG), cfg.sensors.gps.base_p_antenna_m)
    w = rep["withheld_fix_error_horizontal"]
    assert w["rms_m"] <= w["max_m"] and w["final_m"] <= w["max_m"]
    # 60 s (~50 m) of odometry + gyro dead reckoning: 8.7 m at the last fix (was 10.1 m); the goal
    # of 5 m is not reached (see configs/sensors/robot_localization.yaml)
    assert w["final_m"] <= 9.5, w
    # restated: the withheld run's final position against the all-GPS smoothed track at the same
    # stamp (both ENU about the same first fix): measured 5.24 m
    tr = res.trajectory
    ref = real_all_gps.trajectory.at(int(tr.t_ns[-1]))
    final_m = float(np.hypot(*(tr.world_T_base[-1, :2, 3] - ref[:2, 3])))
    print(
        f"\nlast 60 s withheld: final {final_m:.2f} m from the all-GPS track, {w['final_m']:.2f} m from the fix"
    )
    assert real_all_gps.origin_lla == res.origin_lla
    assert final_m <= 6.0, final_m


def _mean_attitude_error_deg(res, bag: Path, after_s: float = 5.0) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """Mean signed (yaw, pitch) error of the estimate against the ground truth, deg, after the
    first ``after_s`` (the truth at the nearest of its 200 Hz stamps)."""
    tg, Tg = _gt(bag)
    tr = res.trajectory
    t = tr.t_ns * 1e-9
    keep = t > t[0] + after_s
    i = np.clip(np.searchsorted(tg, t[keep]), 0, len(tg) - 1)
    d = np.einsum("nji,njk->nik", Tg[i, :3, :3], tr.world_T_base[keep, :3, :3])  # gt^T est
    yaw = np.degrees(np.arctan2(d[:, 1, 0], d[:, 0, 0]))
    pitch = np.degrees(np.arcsin(np.clip(-d[:, 2, 0], -1.0, 1.0)))
    return float(yaw.mean()), float(pitch.mean())


def test_the_imu_lever_arm_leaves_no_attitude_bias(sim_bag) -> None:  # type: ignore[no-untyped-def]
    """The AutoRally's IMU sits 3.9 cm behind base_link. GTSAM's body_P_sensor takes the
    centripetal term out of its readings but not the Euler one (dw/dt x p); left in, it turned
    the batch heading by +0.13 deg and the pitch by +0.10 deg on this ideal-world tight_peanut
    run (30 s), whose IMU readings are exact about that lever (docs/localization.md, "The IMU's lever arm")."""
    bag = sim_bag("solo", 30.0, 5, camera__enabled=False, track="tight_peanut")
    yaw, pitch = _mean_attitude_error_deg(_run(bag, "batch"), bag)
    assert abs(yaw) < 0.04 and abs(pitch) < 0.04, (yaw, pitch)
    yaw_off, pitch_off = _mean_attitude_error_deg(
        _run(bag, "batch", "sensors.imu.euler_lever_correction=false"), bag
    )
    assert yaw_off > 0.08 and pitch_off > 0.05, (yaw_off, pitch_off)  # the test can fail
