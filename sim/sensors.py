"""Simulated AutoRally sensors: IMU, RTK GPS, wheel speeds, chassis state, ground truth, camera.

Each sensor turns the ground-truth vehicle state into a ROS1 message (rosbags typestore classes)
at its mount (docs_interfaces.md) with its noise. Noise figures (defaults, all configurable):

- IMU (Microstrain 3DM-GX4-25 class): accelerometer white noise density 1.5e-3 m/s^2/sqrt(Hz)
  (datasheet 100 ug/sqrt(Hz) = 1e-3; a little more for vibration), bias random walk
  1e-4 m/s^3/sqrt(Hz), turn-on bias sigma 0.01 m/s^2; gyro 2e-4 rad/s/sqrt(Hz) (datasheet
  0.005 deg/s/sqrt(Hz) = 8.7e-5, plus vibration), bias random walk 2e-5 rad/s^2/sqrt(Hz), turn-on
  bias sigma 5e-4 rad/s. Per-sample sigma = density * sqrt(rate). Specific force includes gravity
  (``+g`` on z when level, g = 9.80665) and the lever-arm terms ``alpha x p + w x (w x p)``. No
  earth rotation, no orientation output (orientation_covariance[0] = -1).
- GPS (Hemisphere P307 RTK): white noise 2 cm horizontal, 4 cm vertical at the antenna; outage
  intervals (status -1, NaN position) and multipath outliers (a fraction of fixes jumps 2-10 m in a
  random horizontal direction while still reporting RTK status).
- Wheel speeds: rim speed of each wheel (contact-point kinematics incl. yaw rate and steer angle,
  longitudinal slip) plus white noise 0.02 m/s + 0.5 % of the speed; exactly 0 at standstill.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pymap3d

from twopoint import autorally as ar
from twopoint.autorally import (
    AXLE_HEIGHT_M,
    CCRF_ORIGIN_LLA,
    FRAME_BASE,
    FRAME_GPS,
    FRAME_IMU,
    GRAVITY_MPS2,
    TOPIC_CAMERA_INFO,
    TOPIC_IMAGE_COMPRESSED,
    TOPIC_IMAGE_RAW,
    ChassisCommand,
)
from twopoint.bags import header, odometry, typestore, vector3
from twopoint.errors import TwopointError
from twopoint.sim.vehicle import VehicleState

T0_NS = 1_600_000_000 * 1_000_000_000  # bag time of a simulated run's first message


# ----- configuration -------------------------------------------------------------------------------
@dataclass
class ImuSimConfig:
    """The simulated IMU's rate and noise (the generator's figures, not the estimator's)."""

    rate_hz: float = 200.0
    accel_noise_density: float = 1.5e-3  # m/s^2/sqrt(Hz)
    accel_bias_rw: float = 1e-4  # m/s^3/sqrt(Hz)
    accel_bias_sigma0: float = 0.01  # m/s^2, turn-on bias
    gyro_noise_density: float = 2e-4  # rad/s/sqrt(Hz)
    gyro_bias_rw: float = 2e-5  # rad/s^2/sqrt(Hz)
    gyro_bias_sigma0: float = 5e-4  # rad/s
    mount_m: list[float] = field(default_factory=lambda: list(ar.IMU_MOUNT_M))


@dataclass
class GpsSimConfig:
    """The simulated RTK receiver's rate, noise, outages and outliers."""

    rate_hz: float = 20.0
    sigma_h_m: float = 0.02
    sigma_v_m: float = 0.04
    outages: list[Any] = field(default_factory=list)  # [[start_s, end_s], ...] from run start
    outlier_fraction: float = 0.0
    outlier_min_m: float = 2.0
    outlier_max_m: float = 10.0
    mount_m: list[float] = field(default_factory=lambda: list(ar.GPS_MOUNT_M))


@dataclass
class WheelSimConfig:
    """The simulated wheel-speed sensors' rate and noise."""

    rate_hz: float = 70.0
    sigma_mps: float = 0.02
    sigma_rel: float = 0.005


@dataclass
class SensorConfig:
    """Rates and noise of all sensors of one car."""

    imu: ImuSimConfig = field(default_factory=ImuSimConfig)
    gps: GpsSimConfig = field(default_factory=GpsSimConfig)
    wheels: WheelSimConfig = field(default_factory=WheelSimConfig)
    chassis_state_hz: float = 50.0
    ground_truth_hz: float = 200.0
    camera_hz: float = 40.0


# ----- helpers -------------------------------------------------------------------------------------
class NormalStream:
    """Standard normal samples drawn in blocks from one Generator (cheap per-sample access)."""

    def __init__(self, rng: np.random.Generator, block: int = 4096) -> None:
        self._rng = rng
        self._block = block
        self._buf: list[float] = []
        self._i = 0

    def __call__(self) -> float:
        if self._i >= len(self._buf):
            self._buf = self._rng.standard_normal(self._block).tolist()
            self._i = 0
        v = self._buf[self._i]
        self._i += 1
        return v


class Schedule:
    """Sample times ``t0 + round(k 1e9 / rate)`` ns; ``due(t_ns)`` is True once per sample."""

    def __init__(self, rate_hz: float, t0_ns: int) -> None:
        self.rate_hz = rate_hz
        self.t0_ns = t0_ns
        self.k = 0
        self.next_ns = t0_ns

    def due(self, t_ns: int) -> bool:
        if self.rate_hz <= 0 or t_ns < self.next_ns:
            return False
        while self.next_ns <= t_ns:
            self.k += 1
            self.next_ns = self.t0_ns + round(self.k * 1e9 / self.rate_hz)
        return True


def _types() -> dict[str, Any]:
    return typestore().types


def _diag3(a: float, b: float, c: float) -> np.ndarray:
    return np.array([a, 0.0, 0.0, 0.0, b, 0.0, 0.0, 0.0, c])


# ----- sensors -------------------------------------------------------------------------------------
class Imu:
    """Specific force and angular rate at the IMU mount, axes = base_link axes."""

    def __init__(self, cfg: ImuSimConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.n = NormalStream(rng)
        dt = 1.0 / cfg.rate_hz
        self.sa = cfg.accel_noise_density * math.sqrt(cfg.rate_hz)
        self.sg = cfg.gyro_noise_density * math.sqrt(cfg.rate_hz)
        self.rwa = cfg.accel_bias_rw * math.sqrt(dt)
        self.rwg = cfg.gyro_bias_rw * math.sqrt(dt)
        self.ba = [cfg.accel_bias_sigma0 * self.n() for _ in range(3)]
        self.bg = [cfg.gyro_bias_sigma0 * self.n() for _ in range(3)]
        self._acov = _diag3(self.sa**2, self.sa**2, self.sa**2)
        self._gcov = _diag3(self.sg**2, self.sg**2, self.sg**2)
        self._ocov = np.array([-1.0, 0, 0, 0, 0, 0, 0, 0, 0])

    def true_specific_force(self, st: VehicleState) -> tuple[float, float, float]:
        px, py, _ = self.cfg.mount_m
        r, ra = st.yaw_rate_rps, st.yaw_acc_rps2
        fx = st.ax_mps2 - ra * py - r * r * px
        fy = st.ay_mps2 + ra * px - r * r * py
        return fx, fy, GRAVITY_MPS2

    def message(self, t_ns: int, st: VehicleState) -> Any:
        n = self.n
        f = self.true_specific_force(st)
        w = (0.0, 0.0, st.yaw_rate_rps)
        ba, bg = self.ba, self.bg
        acc = [f[i] + ba[i] + self.sa * n() for i in range(3)]
        gyr = [w[i] + bg[i] + self.sg * n() for i in range(3)]
        for i in range(3):
            ba[i] += self.rwa * n()
            bg[i] += self.rwg * n()
        t = _types()
        return t["sensor_msgs/msg/Imu"](
            header=header(t_ns, FRAME_IMU),
            orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            orientation_covariance=self._ocov.copy(),
            angular_velocity=vector3(*gyr),
            angular_velocity_covariance=self._gcov.copy(),
            linear_acceleration=vector3(*acc),
            linear_acceleration_covariance=self._acov.copy(),
        )


def antenna_enu_m(st: VehicleState, mount_m: Sequence[float]) -> tuple[float, float, float]:
    """True antenna position (ENU, m) for the ground-truth state."""
    c, s = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
    mx, my, mz = mount_m
    return st.x_m + c * mx - s * my, st.y_m + s * mx + c * my, AXLE_HEIGHT_M + mz


def parse_outages(outages: Sequence[Any]) -> list[tuple[float, float]]:
    """``[[start_s, end_s], ...]`` as float pairs; TwopointError naming the bad interval."""
    out = []
    for iv in outages:
        try:
            a, b = (float(v) for v in iv)
        except (TypeError, ValueError):
            raise TwopointError(f"gps.outages: {iv!r} is not a [start_s, end_s] pair") from None
        if not a < b:
            raise TwopointError(f"gps.outages: interval [{a}, {b}] must have start_s < end_s")
        out.append((a, b))
    return out


class Gps:
    """RTK fixes at the antenna as NavSatFix around the CCRF origin."""

    def __init__(self, cfg: GpsSimConfig, rng: np.random.Generator, t0_ns: int) -> None:
        self.cfg = cfg
        self.n = NormalStream(rng)
        self.u = np.random.Generator(np.random.PCG64(rng.integers(2**63)))
        self.t0_ns = t0_ns
        self.outages = parse_outages(cfg.outages)
        self._cov = _diag3(cfg.sigma_h_m**2, cfg.sigma_h_m**2, cfg.sigma_v_m**2)

    def in_outage(self, t_ns: int) -> bool:
        ts = (t_ns - self.t0_ns) * 1e-9
        return any(a <= ts < b for a, b in self.outages)

    def message(self, t_ns: int, st: VehicleState) -> Any:
        cfg = self.cfg
        t = _types()
        e, nn, u = antenna_enu_m(st, cfg.mount_m)
        e += cfg.sigma_h_m * self.n()
        nn += cfg.sigma_h_m * self.n()
        u += cfg.sigma_v_m * self.n()
        # draw the outlier decision every fix, so outages do not shift the random sequence
        draw = self.u.random(3)
        if cfg.outlier_fraction > 0 and draw[0] < cfg.outlier_fraction:
            mag = cfg.outlier_min_m + (cfg.outlier_max_m - cfg.outlier_min_m) * draw[1]
            ang = 2.0 * math.pi * draw[2]
            e += mag * math.cos(ang)
            nn += mag * math.sin(ang)
        if self.in_outage(t_ns):
            status, lat, lon, alt, ctype = -1, math.nan, math.nan, math.nan, 0
        else:
            lat, lon, alt = pymap3d.enu2geodetic(e, nn, u, *CCRF_ORIGIN_LLA)
            status, ctype = 2, 2
        return t["sensor_msgs/msg/NavSatFix"](
            header=header(t_ns, FRAME_GPS),
            status=t["sensor_msgs/msg/NavSatStatus"](status=status, service=1),
            latitude=float(lat),
            longitude=float(lon),
            altitude=float(alt),
            position_covariance=self._cov.copy(),
            position_covariance_type=ctype,
        )


class WheelSpeeds:
    """Four rim speeds (m/s) with white noise; 0 at standstill."""

    def __init__(self, cfg: WheelSimConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.n = NormalStream(rng)

    def message(self, t_ns: int, st: VehicleState) -> Any:
        cfg = self.cfg
        out = []
        for v in (st.lf_mps, st.rf_mps, st.lb_mps, st.rb_mps):
            noise = (cfg.sigma_mps + cfg.sigma_rel * abs(v)) * self.n()
            out.append(0.0 if abs(v) < 1e-3 else max(v + noise, 0.0))
        return _types()["autorally_msgs/msg/wheelSpeeds"](
            header=header(t_ns, FRAME_BASE),
            lfSpeed=out[0],
            rfSpeed=out[1],
            lbSpeed=out[2],
            rbSpeed=out[3],
        )


def chassis_state_message(t_ns: int, cmd: ChassisCommand) -> Any:
    """The chassis' report of the commands it applies (all relays enabled)."""
    return _types()["autorally_msgs/msg/chassisState"](
        header=header(t_ns, FRAME_BASE),
        throttleRelayEnabled=True,
        autonomousEnabled=True,
        runstopMotionEnabled=True,
        steeringCommander=cmd.sender,
        steering=float(min(max(cmd.steering, -1.0), 1.0)),
        throttleCommander=cmd.sender,
        throttle=float(min(max(cmd.throttle, -1.0), 1.0)),
        frontBrakeCommander=cmd.sender,
        frontBrake=float(min(max(cmd.front_brake, 0.0), 1.0)),
    )


def chassis_command_message(t_ns: int, cmd: ChassisCommand) -> Any:
    return _types()["autorally_msgs/msg/chassisCommand"](
        header=header(t_ns, cmd.sender),
        sender=cmd.sender,
        throttle=float(cmd.throttle),
        steering=float(cmd.steering),
        frontBrake=float(cmd.front_brake),
    )


def ground_truth_message(t_ns: int, st: VehicleState) -> Any:
    """nav_msgs/Odometry odom -> base_link: pose in ENU, twist in base_link."""
    half = 0.5 * st.yaw_rad
    return odometry(
        t_ns,
        (st.x_m, st.y_m, AXLE_HEIGHT_M),
        (0.0, 0.0, math.sin(half), math.cos(half)),
        (st.vx_mps, st.vy_mps, 0.0),
        (0.0, 0.0, st.yaw_rate_rps),
    )


@dataclass
class CameraConfig:
    """Left camera: rendered by twopoint.sim.render, written as JPEG (or raw bgr8 with ``raw``)."""

    enabled: bool = True
    width: int = 640
    height: int = 512
    jpeg_quality: int = 90
    raw: bool = False
    rate_hz: float = 40.0


class CameraSensor:
    """Renders the track (and other cars) and wraps the frame and its CameraInfo as messages."""

    def __init__(self, track: Any, cfg: CameraConfig, rng: np.random.Generator) -> None:
        from twopoint.camera import CameraModel
        from twopoint.sim.lighting import Lighting
        from twopoint.sim.render import CameraRenderer

        self.cfg = cfg
        self.model = CameraModel.autorally(cfg.width, cfg.height)
        g_light, g_render, self.rng = rng.spawn(3)
        lighting = Lighting.random(g_light)
        self.renderer = CameraRenderer(track, self.model, lighting, int(g_render.integers(2**31)))

    def messages(
        self, t_ns: int, world_T_base: np.ndarray, others: list[np.ndarray]
    ) -> list[tuple[str, int, Any]]:
        """The frame (JPEG, or bgr8 Image with ``raw``) and its CameraInfo at ``t_ns``."""
        from twopoint.camera import camera_info_message
        from twopoint.images import encode_compressed, encode_raw

        img = self.renderer.render(world_T_base, others, self.rng)
        if self.cfg.raw:
            frame, topic = encode_raw(img, t_ns), TOPIC_IMAGE_RAW
        else:
            frame, topic = (
                encode_compressed(img, t_ns, self.cfg.jpeg_quality),
                TOPIC_IMAGE_COMPRESSED,
            )
        return [
            (topic, t_ns, frame),
            (TOPIC_CAMERA_INFO, t_ns, camera_info_message(self.model, t_ns)),
        ]
