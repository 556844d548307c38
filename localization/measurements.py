"""Bag messages -> typed sensor samples (IMU, GPS in ENU, wheel speed), with input bookkeeping.

The same parser serves the batch reader and :class:`twopoint.localization.online.OnlineEstimator`,
so both see identical measurements. Times are header stamps in integer ns. It also checks the
topic configuration: an empty topic name is refused naming its key, a topic whose messages are of
another type than its key expects is refused naming the topic and the type.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pymap3d

from twopoint.bags import IMU, NAVSATFIX, ODOMETRY, WHEEL_SPEEDS, stamp_ns
from twopoint.errors import TwopointError
from twopoint.localization.config import CCRF_ORIGIN_LLA, SensorsConfig


@dataclass(frozen=True)
class ImuSample:
    """Gyro (rad/s) and specific force (m/s^2, gravity included) in the IMU frame.

    ``orientation``: the IMU's own attitude world_R_imu (3x3, its reference frame), only when
    ``sensors.imu.use_orientation`` and the message marks it valid.
    """

    t_ns: int
    gyro: np.ndarray
    accel: np.ndarray
    orientation: np.ndarray | None = None


@dataclass(frozen=True)
class GpsSample:
    """Antenna position in ENU (m) and its per-axis sigma (m)."""

    t_ns: int
    enu: np.ndarray
    sigma: np.ndarray


@dataclass(frozen=True)
class WheelSample:
    """Forward speed of the no-side-slip contact point (m/s, base_link x); yaw rate (rad/s).

    ``yaw_rate_rps``: an Odometry twist's angular.z (base_link) when
    ``sensors.wheel.yaw_rate_sigma_rps`` > 0, else nan.
    """

    t_ns: int
    speed_mps: float
    yaw_rate_rps: float = math.nan


@dataclass
class InputStats:
    """Counts of what the parser saw and dropped."""

    imu: int = 0
    imu_orientation: int = 0  # IMU samples with a valid orientation (counted when it is used)
    gps: int = 0
    wheel: int = 0
    gps_no_fix: int = 0
    gps_by_status: dict[int, int] = field(default_factory=dict)  # NavSatStatus -> valid fixes
    gps_latency_ns: list[int] = field(default_factory=list)  # record (arrival) time - stamp
    out_of_order: dict[str, int] = field(default_factory=dict)
    # the covariances the first message of each kind carried (row-major, as published)
    imu_accel_cov: list[float] | None = None
    imu_gyro_cov: list[float] | None = None
    imu_orientation_cov: list[float] | None = None
    odom_twist_cov: list[float] | None = None
    odom_yaw_rates: int = 0  # odometry samples with a yaw rate (when the parser keeps it)


Sample = ImuSample | GpsSample | WheelSample

WHEEL_TYPES = {"wheelSpeeds": WHEEL_SPEEDS, "odometry": ODOMETRY}


def _quat_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """Rotation matrix of a quaternion (normalised here)."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


class MessageParser:
    """Turns (topic, t_ns, msg) into samples; resolves the ENU origin; counts bad input."""

    def __init__(self, sensors: SensorsConfig) -> None:
        self.sensors = sensors
        self.stats = InputStats()
        self._last: dict[str, int] = {}
        self.origin_lla: tuple[float, float, float] | None = None
        kind = sensors.enu_origin
        if kind == "ccrf":
            self.origin_lla = CCRF_ORIGIN_LLA
        elif kind == "lla":
            if len(sensors.enu_origin_lla) != 3:
                raise TwopointError("sensors.enu_origin_lla: needs [lat_deg, lon_deg, alt_m]")
            self.origin_lla = tuple(float(v) for v in sensors.enu_origin_lla)  # type: ignore[assignment]
        elif kind != "first_fix":
            raise TwopointError(
                f"sensors.enu_origin={kind}: expected ccrf, first_fix or lla (with enu_origin_lla)"
            )
        t = sensors.topics
        if t.wheel_kind not in WHEEL_TYPES:
            raise TwopointError(
                f"sensors.topics.wheel_kind={t.wheel_kind}: expected wheelSpeeds or odometry"
            )
        null_means = {"gps": " (null: no GPS)", "odometry": " (null: the wheel topic)"}
        for key in ("imu", "gps", "wheel", "odometry"):
            name = getattr(t, key)
            if name is not None and not str(name).strip():
                why = null_means.get(key, "")
                raise TwopointError(f"sensors.topics.{key}: empty topic name; give a topic{why}")
        # the body-velocity source: the Odometry topic when set, else the wheel topic of its kind
        if t.odometry is not None:
            self.wheel_topic, self.wheel_kind, self.wheel_key = t.odometry, "odometry", "odometry"
        else:
            self.wheel_topic, self.wheel_kind, self.wheel_key = t.wheel, t.wheel_kind, "wheel"
        self.has_gps = t.gps is not None
        if sensors.wheel.yaw_rate_sigma_rps > 0 and self.wheel_kind != "odometry":
            raise TwopointError(
                "sensors.wheel.yaw_rate_sigma_rps > 0 needs a nav_msgs/Odometry velocity source "
                f"(sensors.topics.odometry); {self.wheel_topic} is {self.wheel_kind}"
            )
        # (topic, kind, config key, expected message type) of every configured source
        self.sources: list[tuple[str, str, str, str]] = [
            (topic, kind, key, typ)
            for topic, kind, key, typ in (
                (t.imu, "imu", "imu", IMU),
                (t.gps, "gps", "gps", NAVSATFIX),
                (self.wheel_topic, "wheel", self.wheel_key, WHEEL_TYPES[self.wheel_kind]),
            )
            if topic is not None
        ]
        self.topics: dict[str, str] = {}
        for topic, kind, _, _ in self.sources:
            self.topics.setdefault(topic, kind)
        self._checked: set[str] = set()

    def check_type(self, topic: str, msgtype: str | None, where: str = "") -> None:
        """Refuse a topic whose message type is not the one each key naming it needs."""
        if msgtype is None:
            return
        for name, _, key, typ in self.sources:
            if name == topic and msgtype != typ:
                raise TwopointError(
                    f"{where}sensors.topics.{key}={topic}: the topic carries {msgtype}, "
                    f"expected {typ}"
                )

    def _in_order(self, topic: str, t_ns: int) -> bool:
        last = self._last.get(topic)
        if last is not None and t_ns <= last:
            self.stats.out_of_order[topic] = self.stats.out_of_order.get(topic, 0) + 1
            return False
        self._last[topic] = t_ns
        return True

    def parse(self, topic: str, t_ns: int, msg: Any) -> Sample | None:
        """A sample for a message on one of the configured topics, else None."""
        kind = self.topics.get(topic)
        if kind is None:
            return None
        if topic not in self._checked:
            self.check_type(topic, getattr(msg, "__msgtype__", None))
            self._checked.add(topic)
        hdr = getattr(msg, "header", None)
        t = stamp_ns(hdr) if hdr is not None and (hdr.stamp.sec or hdr.stamp.nanosec) else int(t_ns)
        if kind == "imu":
            if not self._in_order(topic, t):
                return None
            self.stats.imu += 1
            if self.stats.imu == 1:
                self.stats.imu_accel_cov = [float(v) for v in msg.linear_acceleration_covariance]
                self.stats.imu_gyro_cov = [float(v) for v in msg.angular_velocity_covariance]
                self.stats.imu_orientation_cov = [float(v) for v in msg.orientation_covariance]
            w, a = msg.angular_velocity, msg.linear_acceleration
            imu = self.sensors.imu
            gyro = np.array([w.x, w.y, w.z]) * imu.gyro_scale
            orientation = None
            if imu.use_orientation and float(msg.orientation_covariance[0]) >= 0.0:
                q = msg.orientation
                if q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w > 0.25:
                    orientation = _quat_matrix(q.x, q.y, q.z, q.w)
                    self.stats.imu_orientation += 1
            return ImuSample(t, gyro, np.array([a.x, a.y, a.z]) * imu.accel_scale, orientation)
        if kind == "wheel":
            if not self._in_order(topic, t):
                return None
            self.stats.wheel += 1
            rate = math.nan
            if self.wheel_kind == "odometry":
                if self.stats.wheel == 1:
                    self.stats.odom_twist_cov = [float(v) for v in msg.twist.covariance]
                rate = float(msg.twist.twist.angular.z)
            return WheelSample(t, self._wheel_speed(msg), rate)
        return self._gps(topic, t, msg, int(t_ns))

    def _wheel_speed(self, msg: Any) -> float:
        w = self.sensors.wheel
        if self.wheel_kind == "odometry":
            v = float(msg.twist.twist.linear.x)
        else:
            try:
                v = float(np.mean([getattr(msg, name) for name in w.wheels]))
            except AttributeError as exc:
                raise TwopointError(f"sensors.wheel.wheels: {exc}") from None
        return w.scale * v

    def _gps(self, topic: str, t: int, msg: Any, t_record_ns: int) -> GpsSample | None:
        lat, lon, alt = float(msg.latitude), float(msg.longitude), float(msg.altitude)
        if int(msg.status.status) < 0 or not all(map(math.isfinite, (lat, lon, alt))):
            self.stats.gps_no_fix += 1
            return None
        if not self._in_order(topic, t):
            return None
        status = int(msg.status.status)  # 2 RTK fixed (GBAS), 1 float/SBAS, 0 single point
        self.stats.gps_by_status[status] = self.stats.gps_by_status.get(status, 0) + 1
        self.stats.gps_latency_ns.append(t_record_ns - t)
        if self.origin_lla is None:
            self.origin_lla = (lat, lon, alt)
        self.stats.gps += 1
        enu = np.array(pymap3d.geodetic2enu(lat, lon, alt, *self.origin_lla))
        g = self.sensors.gps
        sigma = np.array([g.sigma_m, g.sigma_m, g.vertical_sigma_m])
        cov = np.asarray(msg.position_covariance, dtype=float)
        if (
            g.use_covariance
            and int(msg.position_covariance_type) > 0
            and np.all(cov[[0, 4, 8]] > 0)
        ):
            sigma = np.sqrt(cov[[0, 4, 8]])
        if status < 2:  # not RTK fixed: a float solution's error is a slowly wandering offset
            sigma = sigma * g.float_sigma_scale
        sigma[2] = max(sigma[2], g.vertical_sigma_min_m)
        return GpsSample(t, enu, sigma)
