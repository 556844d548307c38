"""Localising a bag without wheel speeds: refused by default, IMU + GPS alone when allowed.

Figures measured on the 40 s simulated solo run, seed 1 (batch / online; position RMSE m, heading
RMSE deg): with wheels 0.0062 / 0.137 and 0.0155 / 1.03; without, before the GPS-course start and
the non-holonomic constraint, 0.026 / 0.105 and 5.2 / 30.8 (the online pass started up to 90 deg
off and rejected the fixes); without, now, 0.0063 / 0.041 and 0.016 / 0.40.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import twopoint

from twopoint.bags import IMU, NAVSATFIX, AtomicBagWriter, bag_topics, header, msg
from twopoint.config import compose
from twopoint.errors import TwopointError
from twopoint.localization.config import LocalizeConfig, SensorsConfig
from twopoint.localization.evaluate import errors
from twopoint.localization.online import _course_yaw
from twopoint.localization.pipeline import LocalizationResult, localize_samples, read_samples
from twopoint.poses import read_ground_truth

SIM = {"camera__enabled": False}
NO_WHEELS = {"camera__enabled": False, "wheels__rate_hz": 0}


def _cfg(*overrides: str) -> LocalizeConfig:
    return compose("localize", ["bag=x", "out=y", "estimator.progress=false", *overrides])  # type: ignore[no-any-return]


def _localize(bag: Path, mode: str, *overrides: str) -> LocalizationResult:
    cfg = _cfg(*overrides)
    samples, parser = read_samples(bag, cfg.sensors, progress=False)
    return localize_samples(samples, parser, cfg.sensors, cfg.estimator, mode)


def _errors(res: LocalizationResult, bag: Path) -> dict:  # type: ignore[type-arg]
    gt = read_ground_truth(bag)
    tr = res.trajectory
    return errors(tr.t_ns * 1e-9, tr.world_T_base, gt.t_ns * 1e-9, gt.world_T_base)


def test_bag_without_wheel_topic_is_refused_in_one_line(sim_bag, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    bag = sim_bag("solo", 40.0, 1, **NO_WHEELS)
    assert "/wheelSpeeds" not in bag_topics(bag) and "/imu/imu" in bag_topics(bag)
    out = tmp_path / "est"
    r = twopoint(None, "localize", f"bag={bag}", f"out={out}")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert str(bag) in lines[0] and "/wheelSpeeds" in lines[0]
    assert "sensors.topics.wheel" in lines[0] and "sensors.wheel.optional=true" in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_declared_but_empty_wheel_topic_is_refused_too(tmp_path: Path) -> None:
    bag = tmp_path / "empty_wheels.bag"
    t0 = 1_600_000_000_000_000_000
    v0 = msg("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=0.0)
    with AtomicBagWriter(bag) as w:
        w.add_topic("/wheelSpeeds", "autorally_msgs/msg/wheelSpeeds")
        for i in range(5):
            t = t0 + i * 5_000_000
            imu = msg(
                IMU,
                header=header(t, "imu_link"),
                orientation=msg("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=np.r_[-1.0, np.zeros(8)],
                angular_velocity=v0,
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=msg("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=9.8),
                linear_acceleration_covariance=np.zeros(9),
            )
            w.write("/imu/imu", t, imu)
        fix = msg(
            NAVSATFIX,
            header=header(t0, "gps"),
            status=msg("sensor_msgs/msg/NavSatStatus", status=2, service=1),
            latitude=33.9111190465,
            longitude=-84.529998023,
            altitude=297.5,
            position_covariance=np.zeros(9),
            position_covariance_type=0,
        )
        w.write("/gpsRoverStatus", t0, fix)
    assert "/wheelSpeeds" in bag_topics(bag)
    with pytest.raises(TwopointError, match=r"no messages on wheel topic /wheelSpeeds.*optional"):
        read_samples(bag, SensorsConfig(), progress=False)
    allowed = SensorsConfig()
    allowed.wheel.optional = True
    samples, parser = read_samples(bag, allowed, progress=False)
    assert parser.stats.wheel == 0 and len(samples) == 6


def test_course_yaw_corrects_the_lever_arm_on_an_arc() -> None:
    # no-slip point on a 4 m radius arc at 2 m/s; gyro yaw starts at 0, the world yaw at psi
    psi, rate = 1.0, 0.5  # rad, rad/s
    t = np.arange(0.0, 1.0, 0.05)
    yaw_gyro = rate * t
    center = np.array([3.0, -2.0])
    heading = psi + yaw_gyro
    radius = 2.0 / rate
    point = center + radius * np.c_[np.sin(heading), -np.cos(heading)]
    offset = np.array([-0.13, 0.02])  # antenna - no-slip point, base_link
    c, s = np.cos(heading), np.sin(heading)
    ant = point + np.c_[c * offset[0] - s * offset[1], s * offset[0] + c * offset[1]]
    for lag in (1, 5, 10):
        assert _course_yaw(ant, yaw_gyro, offset, lag) == pytest.approx(psi, abs=1e-4)
    # ignoring the lever arm: off by the antenna's sideways speed over the forward speed
    off = abs(_course_yaw(ant, yaw_gyro, np.zeros(2), 1) - psi)
    assert off == pytest.approx(math.atan2(rate * 0.13, 2.0), abs=2e-3)


def test_imu_and_gps_alone_match_the_wheel_figures(sim_bag) -> None:  # type: ignore[no-untyped-def]
    bag = sim_bag("solo", 40.0, 1, **NO_WHEELS)
    with_wheels = sim_bag("solo", 40.0, 1, **SIM)  # the same IMU and GPS stream, plus wheels
    ref = _errors(_localize(with_wheels, "batch"), with_wheels)
    batch = _localize(bag, "batch", "sensors.wheel.optional=true")
    e = _errors(batch, bag)
    # measured 0.0063 m and 0.041 deg (with wheels 0.0062 m, 0.137 deg; before 0.026 m)
    assert e["position_rmse_m"] <= 0.012 and e["heading_rmse_deg"] <= 0.3, e
    assert e["heading_rmse_deg"] <= ref["heading_rmse_deg"] + 0.2, (e, ref)
    assert e["position_rmse_m"] <= ref["position_rmse_m"] + 0.003, (e, ref)
    assert batch.gps_rejected == 0
    # the online pass: measured 0.016 m and 0.40 deg (before: 5.2 m and 30.8 deg)
    online = _localize(bag, "online", "sensors.wheel.optional=true")
    e = _errors(online, bag)
    assert e["position_rmse_m"] <= 0.04 and e["heading_rmse_deg"] <= 1.5, e
    assert online.gps_rejected == 0
    # the start itself: yaw from the GPS course within a few degrees of the truth
    est = online.estimator
    assert est is not None and est._no_wheels
    gt = read_ground_truth(bag)
    first = est.log.states[0]
    i = int(np.argmin(np.abs(gt.t_ns - first.t_ns)))
    true_yaw = math.atan2(gt.world_T_base[i, 1, 0], gt.world_T_base[i, 0, 0])
    start_err = math.remainder(est.log.priors[0].prior().rotation().yaw() - true_yaw, math.tau)
    assert abs(math.degrees(start_err)) <= 3.0
