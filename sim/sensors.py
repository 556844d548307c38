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
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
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
from twopoint.sim.appearance import AppearanceConfig, apply_to_lighting
from twopoint.sim.appearance import check as check_appearance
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
    # a factory-calibrated IMU's residual errors (field world; 0 = none), drawn per run
    accel_bias_instability: float = 0.0  # m/s^2, std of a Gauss-Markov bias
    gyro_bias_instability: float = 0.0  # rad/s, std of a Gauss-Markov bias
    bias_corr_s: float = 100.0  # correlation time of the Gauss-Markov biases
    accel_scale_sigma: float = 0.0  # relative scale-factor error per axis
    gyro_scale_sigma: float = 0.0
    misalignment_sigma_deg: float = 0.0  # per axis-pair misalignment (accel and gyro triads)
    accel_vibration_per_mps: float = 0.0  # extra white noise std (m/s^2) per m/s of speed
    gyro_vibration_per_mps: float = 0.0  # extra white noise std (rad/s) per m/s of speed


@dataclass
class GpsSimConfig:
    """The simulated RTK receiver's rate, noise, outages, outliers, float episodes and latency.

    The error at the antenna is white noise (``sigma_h_m``, ``sigma_v_m``) plus a first-order
    Gauss-Markov process per axis (``gm_sigma_h_m``, ``gm_sigma_v_m``; correlation time drawn per
    run, uniform in ``gm_tau_s``): a datasheet's "1 cm + 1 ppm" is the GM part. Float episodes
    (Poisson, ``float_per_min``, durations uniform in ``float_duration_s``) add a second GM
    process of ``float_sigma_m`` (vertical twice) with ``float_tau_s``; during them the fix reports
    status 1 (STATUS_SBAS: augmented, not RTK fixed) and ``float_sigma_m`` in its covariance.
    ``latency_s``: the fix is stamped at the measurement and delivered (recorded) that much later.
    All of it is off by default (the ideal world).
    """

    rate_hz: float = 20.0
    sigma_h_m: float = 0.02
    sigma_v_m: float = 0.04
    outages: list[Any] = field(default_factory=list)  # [[start_s, end_s], ...] from run start
    outlier_fraction: float = 0.0
    outlier_min_m: float = 2.0
    outlier_max_m: float = 10.0
    mount_m: list[float] = field(default_factory=lambda: list(ar.GPS_MOUNT_M))
    gm_sigma_h_m: float = 0.0  # correlated RTK error per horizontal axis (0: none)
    gm_sigma_v_m: float = 0.0
    gm_tau_s: list[float] = field(default_factory=lambda: [60.0, 60.0])  # [lo, hi], per run
    float_per_min: float = 0.0  # RTK fixed -> float episodes per minute (0: none)
    float_duration_s: list[float] = field(default_factory=lambda: [5.0, 15.0])  # [lo, hi]
    float_sigma_m: float = 0.15  # horizontal error per axis while float (vertical twice)
    float_tau_s: float = 10.0
    latency_s: float = 0.0  # message delivery after the measurement stamp


@dataclass
class WheelSimConfig:
    """The simulated wheel-speed sensors' rate, noise, Hall quantisation and radius errors.

    ``ticks_per_rev`` > 0: each wheel's speed is the Hall ticks counted over the last
    ``count_window_s`` (0: one sample interval) times the arc per tick over the window, so speeds
    lie on the lattice ``2 pi r / ticks_per_rev / window``. ``radius_sigma_rel``: per wheel and run
    the firmware's radius is off by a drawn factor (1 + e, e ~ N(0, sigma)), the estimator is not
    told: the reported speed is (1 + e) times the rim speed. ``odometry_topic`` (non-empty):
    also publish nav_msgs/Odometry (odom -> base_link) at the wheel rate, the twist a wheel
    controller computes from the rear wheels, the pose dead-reckoned from it.
    """

    rate_hz: float = 70.0
    sigma_mps: float = 0.02
    sigma_rel: float = 0.005
    ticks_per_rev: int = 0  # Hall ticks (magnets) per wheel revolution (0: no quantisation)
    count_window_s: float = 0.0  # ticks counted over this window (0: one sample interval)
    wheel_radius_m: float = ar.AXLE_HEIGHT_M  # the firmware's (nominal) radius
    radius_sigma_rel: float = 0.0  # per-wheel radius error drawn per run (relative)
    odometry_topic: str = ""  # e.g. /odom ("" = off)
    track_width_m: float = ar.TRACK_WIDTH_M  # rear wheels' track, for the odometry yaw rate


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
    """Specific force and angular rate at the IMU mount, axes = base_link axes.

    On uneven ground the rig hands the true 3-D specific force and body rate over
    (``truth``, sim/terrain.py). The field world's errors (scale factor, misalignment, Gauss-Markov
    bias instability, vibration noise growing with speed) come from a child stream of ``rng``
    spawned after the white-noise stream, which they leave as it was.
    """

    def __init__(self, cfg: ImuSimConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.n = NormalStream(rng)
        self._errors = any(
            v > 0
            for v in (
                cfg.accel_bias_instability,
                cfg.gyro_bias_instability,
                cfg.accel_scale_sigma,
                cfg.gyro_scale_sigma,
                cfg.misalignment_sigma_deg,
                cfg.accel_vibration_per_mps,
                cfg.gyro_vibration_per_mps,
            )
        )
        if self._errors:
            self._init_errors(cfg, rng.spawn(1)[0])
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

    def _init_errors(self, cfg: ImuSimConfig, rng: np.random.Generator) -> None:
        self.ne = NormalStream(rng)
        ne = self.ne
        mis = math.radians(cfg.misalignment_sigma_deg)

        def triad(scale_sigma: float) -> np.ndarray:
            # measured = (I + misalignment) diag(1 + scale) true
            M = np.eye(3) + mis * np.array(
                [[0.0, ne(), ne()], [ne(), 0.0, ne()], [ne(), ne(), 0.0]]
            )
            return M @ np.diag([1.0 + scale_sigma * ne() for _ in range(3)])

        self.Ma = triad(cfg.accel_scale_sigma)
        self.Mg = triad(cfg.gyro_scale_sigma)
        dt = 1.0 / cfg.rate_hz
        self.gm_a = math.exp(-dt / cfg.bias_corr_s)
        self.gm_q = math.sqrt(1.0 - self.gm_a**2)
        self.gma = [cfg.accel_bias_instability * ne() for _ in range(3)]
        self.gmg = [cfg.gyro_bias_instability * ne() for _ in range(3)]

    def _apply_errors(
        self, f: Sequence[float], w: Sequence[float], speed: float
    ) -> tuple[list[float], list[float]]:
        cfg, ne = self.cfg, self.ne
        fa = (self.Ma @ np.asarray(f, dtype=float)).tolist()
        wg = (self.Mg @ np.asarray(w, dtype=float)).tolist()
        va = cfg.accel_vibration_per_mps * abs(speed)
        vg = cfg.gyro_vibration_per_mps * abs(speed)
        a, q = self.gm_a, self.gm_q
        for i in range(3):
            fa[i] += self.gma[i] + va * ne()
            wg[i] += self.gmg[i] + vg * ne()
            self.gma[i] = a * self.gma[i] + q * cfg.accel_bias_instability * ne()
            self.gmg[i] = a * self.gmg[i] + q * cfg.gyro_bias_instability * ne()
        return fa, wg

    def true_specific_force(self, st: VehicleState) -> tuple[float, float, float]:
        px, py, _ = self.cfg.mount_m
        r, ra = st.yaw_rate_rps, st.yaw_acc_rps2
        fx = st.ax_mps2 - ra * py - r * r * px
        fy = st.ay_mps2 + ra * px - r * r * py
        return fx, fy, GRAVITY_MPS2

    def message(self, t_ns: int, st: VehicleState) -> Any:
        n = self.n
        if st.imu_truth is not None:  # 3-D truth from the rig (uneven ground)
            f, w = st.imu_truth
        else:
            f = self.true_specific_force(st)
            w = (0.0, 0.0, st.yaw_rate_rps)
        if self._errors:
            f, w = self._apply_errors(f, w, math.hypot(st.vx_mps, st.vy_mps))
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
    """True antenna position (ENU, m) for the ground-truth state (6-DoF on uneven ground)."""
    mx, my, mz = mount_m
    if st.roll_rad == 0.0 and st.pitch_rad == 0.0 and st.z_m == AXLE_HEIGHT_M:
        c, s = math.cos(st.yaw_rad), math.sin(st.yaw_rad)  # the flat world's exact old path
        return st.x_m + c * mx - s * my, st.y_m + s * mx + c * my, AXLE_HEIGHT_M + mz
    from twopoint.sim.terrain import rotation_rpy_flat  # (terrain imports this module's configs)

    R = rotation_rpy_flat(st.roll_rad, st.pitch_rad, st.yaw_rad)
    return (
        st.x_m + R[0] * mx + R[1] * my + R[2] * mz,
        st.y_m + R[3] * mx + R[4] * my + R[5] * mz,
        st.z_m + R[6] * mx + R[7] * my + R[8] * mz,
    )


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


class GaussMarkov:
    """First-order Gauss-Markov (discrete OU) process, ``dims`` axes of stationary std ``sigma``."""

    def __init__(
        self, rng: np.random.Generator, sigma: Sequence[float], tau_s: float, dt_s: float
    ) -> None:
        self.rng = rng
        self.sigma = np.asarray(sigma, dtype=float)
        self.a = math.exp(-dt_s / tau_s) if tau_s > 0 else 0.0
        self.x = self.sigma * rng.standard_normal(len(self.sigma))  # stationary start

    def reset(self) -> None:
        self.x = self.sigma * self.rng.standard_normal(len(self.sigma))

    def step(self) -> np.ndarray:
        a = self.a
        self.x = a * self.x + self.sigma * math.sqrt(1.0 - a * a) * self.rng.standard_normal(
            len(self.sigma)
        )
        return self.x


def _uniform(rng: np.random.Generator, lo_hi: Sequence[float]) -> float:
    lo, hi = (float(v) for v in lo_hi)
    return lo if hi <= lo else float(rng.uniform(lo, hi))


class Gps:
    """RTK fixes at the antenna as NavSatFix around the CCRF origin.

    The white noise and the outliers come from ``rng`` as in the ideal world; the field effects
    (Gauss-Markov error, float episodes) from a child spawned off it, so that with them off the
    fixes are the same bytes as without them. ``latency_ns`` is the delivery delay the rig
    applies (the header keeps the measurement stamp).
    """

    STATUS_FLOAT = 1  # NavSatStatus.STATUS_SBAS: augmented, not RTK fixed
    STATUS_RTK = 2  # NavSatStatus.STATUS_GBAS

    def __init__(self, cfg: GpsSimConfig, rng: np.random.Generator, t0_ns: int) -> None:
        self.cfg = cfg
        self.n = NormalStream(rng)
        self.u = np.random.Generator(np.random.PCG64(rng.integers(2**63)))
        self.t0_ns = t0_ns
        self.outages = parse_outages(cfg.outages)
        self.latency_ns = round(cfg.latency_s * 1e9)
        sh2 = cfg.sigma_h_m**2 + cfg.gm_sigma_h_m**2  # what the receiver reports when fixed
        sv2 = cfg.sigma_v_m**2 + cfg.gm_sigma_v_m**2
        self._cov = _diag3(sh2, sh2, sv2)
        fs = cfg.float_sigma_m
        self._cov_float = _diag3(fs**2 + sh2, fs**2 + sh2, 4.0 * fs**2 + sv2)
        (g_field,) = rng.spawn(1)  # the field effects' own stream; rng's numbers stay as they were
        dt = 1.0 / cfg.rate_hz if cfg.rate_hz > 0 else 0.05
        self.gm: GaussMarkov | None = None
        self.gm_tau_s = 0.0
        if cfg.gm_sigma_h_m > 0 or cfg.gm_sigma_v_m > 0:
            self.gm_tau_s = _uniform(g_field, cfg.gm_tau_s)
            sig = (cfg.gm_sigma_h_m, cfg.gm_sigma_h_m, cfg.gm_sigma_v_m)
            self.gm = GaussMarkov(g_field, sig, self.gm_tau_s, dt)
        self.float_gm: GaussMarkov | None = None
        self._g_episodes = g_field
        self.float_episodes: list[tuple[float, float]] = []  # (start_s, end_s) drawn so far
        if cfg.float_per_min > 0:
            fs2 = (cfg.float_sigma_m, cfg.float_sigma_m, 2.0 * cfg.float_sigma_m)
            self.float_gm = GaussMarkov(g_field, fs2, cfg.float_tau_s, dt)
            self._draw_episode(0.0)

    def _draw_episode(self, after_s: float) -> None:
        gap = float(self._g_episodes.exponential(60.0 / self.cfg.float_per_min))
        start = after_s + gap
        end = start + _uniform(self._g_episodes, self.cfg.float_duration_s)
        self.float_episodes.append((start, end))

    def in_float(self, t_s: float) -> bool:
        """Whether the receiver is in an RTK float episode at ``t_s`` (s from run start)."""
        if self.float_gm is None:
            return False
        while self.float_episodes[-1][1] <= t_s:
            self._draw_episode(self.float_episodes[-1][1])
        return any(a <= t_s < b for a, b in self.float_episodes[-2:])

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
        status, cov = self.STATUS_RTK, self._cov
        if self.gm is not None:
            de, dn, du = self.gm.step()
            e, nn, u = e + de, nn + dn, u + du
        if self.float_gm is not None:
            was = self._floating
            self._floating = self.in_float((t_ns - self.t0_ns) * 1e-9)
            if self._floating:
                if not was:
                    self.float_gm.reset()  # a new float solution: a fresh error
                de, dn, du = self.float_gm.step()
                e, nn, u = e + de, nn + dn, u + du
                status, cov = self.STATUS_FLOAT, self._cov_float
        if self.in_outage(t_ns):
            status, lat, lon, alt, ctype = -1, math.nan, math.nan, math.nan, 0
        else:
            lat, lon, alt = pymap3d.enu2geodetic(e, nn, u, *CCRF_ORIGIN_LLA)
            ctype = 2
        return t["sensor_msgs/msg/NavSatFix"](
            header=header(t_ns, FRAME_GPS),
            status=t["sensor_msgs/msg/NavSatStatus"](status=status, service=1),
            latitude=float(lat),
            longitude=float(lon),
            altitude=float(alt),
            position_covariance=cov.copy(),
            position_covariance_type=ctype,
        )

    _floating = False


class WheelSpeeds:
    """Four rim speeds (m/s) with white noise; 0 at standstill; optionally Hall-quantised and
    scaled by per-wheel radius errors, and as a wheel controller's nav_msgs/Odometry.

    The white noise comes from ``rng`` as in the ideal world; the radius errors and the Hall
    sensors' phases from a child spawned off it (its numbers stay as they were).
    """

    WHEELS = ("lf", "rf", "lb", "rb")

    def __init__(self, cfg: WheelSimConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.n = NormalStream(rng)
        (g_field,) = rng.spawn(1)
        self.scale = [1.0, 1.0, 1.0, 1.0]  # reported / true rim speed, per wheel (lf rf lb rb)
        if cfg.radius_sigma_rel > 0:
            self.scale = (1.0 + cfg.radius_sigma_rel * g_field.standard_normal(4)).tolist()
        self.dt_s = 1.0 / cfg.rate_hz if cfg.rate_hz > 0 else 0.0
        self.tick_m = 0.0  # arc per Hall tick
        self.window = 1  # samples the ticks are counted over
        self.step_mps = 0.0  # the speed lattice's step
        if cfg.ticks_per_rev > 0 and self.dt_s > 0:
            self.tick_m = 2.0 * math.pi * cfg.wheel_radius_m / cfg.ticks_per_rev
            self.window = max(1, round(cfg.count_window_s / self.dt_s))
            self.step_mps = self.tick_m / (self.window * self.dt_s)
            # distance rolled (in ticks) since the start, from a random magnet phase per wheel
            self._ticks = g_field.random(4).tolist()
            self._counts: deque[list[int]] = deque([[0, 0, 0, 0]], maxlen=self.window)
        self.speeds = [0.0, 0.0, 0.0, 0.0]  # the last message's speeds
        self._pose = [0.0, 0.0, 0.0]  # dead-reckoned x, y, yaw of the odometry output

    def message(self, t_ns: int, st: VehicleState) -> Any:
        cfg = self.cfg
        out = []
        for i, v in enumerate((st.lf_mps, st.rf_mps, st.lb_mps, st.rb_mps)):
            noise = (cfg.sigma_mps + cfg.sigma_rel * abs(v)) * self.n()
            if self.tick_m > 0:
                # ticks counted as the wheel rolls over the sample interval (speed held over it)
                self._ticks[i] += abs(self.scale[i] * v + noise) * self.dt_s / self.tick_m
                out.append(0.0)
            elif self.scale[i] != 1.0:
                out.append(0.0 if abs(v) < 1e-3 else max(self.scale[i] * v + noise, 0.0))
            else:
                out.append(0.0 if abs(v) < 1e-3 else max(v + noise, 0.0))
        if self.tick_m > 0:
            counts = [math.floor(x) for x in self._ticks]
            first = self._counts[0]
            out = [(c - c0) * self.step_mps for c, c0 in zip(counts, first, strict=True)]
            self._counts.append(counts)
        self.speeds = out
        return _types()["autorally_msgs/msg/wheelSpeeds"](
            header=header(t_ns, FRAME_BASE),
            lfSpeed=out[0],
            rfSpeed=out[1],
            lbSpeed=out[2],
            rbSpeed=out[3],
        )

    def odometry_message(self, t_ns: int) -> Any:
        """The last message's speeds as a wheel controller's odometry: forward speed the rear
        wheels' mean, yaw rate their difference over the track width; pose dead-reckoned."""
        _, _, lb, rb = self.speeds
        v = 0.5 * (lb + rb)
        w = (rb - lb) / self.cfg.track_width_m
        x, y, yaw = self._pose
        mid = yaw + 0.5 * w * self.dt_s
        x += v * math.cos(mid) * self.dt_s
        y += v * math.sin(mid) * self.dt_s
        yaw += w * self.dt_s
        self._pose = [x, y, yaw]
        msg = odometry(
            t_ns,
            (x, y, 0.0),
            (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)),
            (v, 0.0, 0.0),
            (0.0, 0.0, w),
            frame_id=ar.FRAME_ODOM,
            child_frame_id=FRAME_BASE,
        )
        # twist: quantisation (uniform over a step, two wheels averaged) or the white noise
        sv = max(self.step_mps / math.sqrt(24.0), self.cfg.sigma_mps / math.sqrt(2.0), 1e-3)
        sw = 2.0 * sv / self.cfg.track_width_m
        tc = np.zeros(36)
        tc[0], tc[7], tc[14] = sv**2, 1e-4, 1e-4  # vy, vz: non-holonomic, about 0
        tc[21], tc[28], tc[35] = 1e-4, 1e-4, sw**2
        msg.twist.covariance = tc
        pc = np.zeros(36)  # dead reckoning drifts without bound: do not fuse it as a pose
        pc[[0, 7, 14, 21, 28, 35]] = 1e3
        msg.pose.covariance = pc
        return msg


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


def ground_truth_message(t_ns: int, st: VehicleState) -> Any:
    """nav_msgs/Odometry odom -> base_link: pose in ENU, twist in base_link (6-DoF on uneven
    ground: height, roll, pitch and the 3-D body twist; planar on flat ground)."""
    if st.v_body_mps is not None or st.w_body_rps is not None:
        from twopoint.sim.terrain import quat_rpy

        return odometry(
            t_ns,
            (st.x_m, st.y_m, st.z_m),
            quat_rpy(st.roll_rad, st.pitch_rad, st.yaw_rad),
            st.v_body_mps if st.v_body_mps is not None else (st.vx_mps, st.vy_mps, 0.0),
            st.w_body_rps if st.w_body_rps is not None else (0.0, 0.0, st.yaw_rate_rps),
        )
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
    """Left camera: rendered by twopoint.sim.render, written as JPEG (or raw bgr8 with ``raw``).

    Field effects (all off by default, see twopoint.sim.image_effects): ``latency_s`` [lo, hi]
    delivery after the exposure, drawn per frame (the header keeps the exposure stamp, the rig
    emits the frame at delivery); auto-exposure drift, white-balance drift, motion blur during
    ``exposure_time_s``, vignetting; ``cloud_shadows``: the clouds' shadows baked into the ground
    texture (twopoint.sim.texture), covering the run's ``Lighting.cloud_cover``.
    """

    enabled: bool = True
    width: int = 640
    height: int = 512
    jpeg_quality: int = 90
    raw: bool = False
    rate_hz: float = 40.0
    latency_s: list[float] = field(default_factory=lambda: [0.0, 0.0])  # [lo, hi], per frame
    exposure_sigma: float = 0.0  # std of log(exposure gain) of the auto-exposure's drift
    exposure_tau_s: float = 4.0
    white_balance_sigma: float = 0.0  # std of log(blue/green), log(red/green) gains
    white_balance_tau_s: float = 20.0
    exposure_time_s: float = 0.0  # shutter time of the motion blur (0: none)
    max_blur_px: int = 15
    vignetting: float = 0.0  # gain loss in the corners (radial, r^2)
    cloud_shadows: float = 0.0  # clouds' shadows on the ground: share of the direct sun they block
    # the track's look beyond clean dirt (sim/appearance.py; a family: appearance=<name>)
    appearance: AppearanceConfig = field(default_factory=AppearanceConfig)


class CameraSensor:
    """Renders the track (and other cars) and wraps the frame and its CameraInfo as messages.

    ``delivery_delay_ns()`` (called once per frame, in frame order) draws the frame's delivery
    after its exposure; the rig emits the frame then.
    """

    def __init__(
        self, track: Any, cfg: CameraConfig, rng: np.random.Generator, true_model: Any = None
    ) -> None:
        from twopoint.camera import CameraModel
        from twopoint.sim.appearance import any_frame_factor
        from twopoint.sim.distractors import place
        from twopoint.sim.frame_factors import FrameFactors
        from twopoint.sim.image_effects import ImageEffects, any_effect
        from twopoint.sim.lens import LensWarp
        from twopoint.sim.lighting import Lighting
        from twopoint.sim.render import CameraRenderer

        self.cfg = cfg
        # what the camera driver publishes (CameraInfo): the nominal AutoRally calibration
        self.model = CameraModel.autorally(cfg.width, cfg.height)
        # what the camera is (a drawn car's, sim/car_identity.py): rendered, never published
        self.true_model = true_model if true_model is not None else self.model
        self.lens = LensWarp(self.true_model) if np.any(self.true_model.D) else None
        drawn = self.lens.canvas if self.lens is not None else self.true_model
        g_light, g_render, self.rng = rng.spawn(3)
        # after the existing streams, which stay as they were
        g_effects, self._g_delay = rng.spawn(2)
        (g_shadow,) = rng.spawn(1)  # after the above, which stay as they were
        g_sun, g_paint = rng.spawn(2)  # the appearance family's (after the above)
        (g_frame,) = rng.spawn(1)  # its frame factors' (after the above, which stay as they were)
        (g_distract,) = rng.spawn(1)  # the distractors' placement (after the above)
        check_appearance(cfg.appearance)
        dcfg = cfg.appearance.distractors
        # the objects beside the track, placed once per run (sim/distractors.py; truth.json)
        self.distractors = place(track, dcfg, g_distract) if dcfg.per_100m > 0.0 else []
        lighting = apply_to_lighting(Lighting.random(g_light), cfg.appearance, g_sun)
        self.lighting = lighting
        self.renderer = CameraRenderer(
            track,
            drawn,
            lighting,
            int(g_render.integers(2**31)),
            cloud_shadows=cfg.cloud_shadows,
            shadow_rng=g_shadow,
            appearance=cfg.appearance,
            appearance_rng=g_paint,
            distractors=self.distractors,
            distractor_range_m=dcfg.max_range_m,
        )
        self.effects = ImageEffects(cfg, drawn, g_effects) if any_effect(cfg) else None
        self.frame_factors = (
            FrameFactors(cfg.appearance, self.true_model, lighting, g_frame)
            if any_frame_factor(cfg.appearance)
            else None
        )
        lo, hi = (float(v) for v in cfg.latency_s)
        if not 0.0 <= lo <= hi:
            raise TwopointError(f"camera.latency_s: [{lo}, {hi}] must be 0 <= lo <= hi")
        self._latency = (lo, hi)
        self._info: Any = None  # the first frame's CameraInfo (see _camera_info)

    def delivery_delay_ns(self) -> int:
        """The next frame's delivery after its exposure (ns), uniform in ``latency_s``."""
        lo, hi = self._latency
        if hi <= 0.0:
            return 0
        return round(float(self._g_delay.uniform(lo, hi)) * 1e9)

    def messages(
        self, t_ns: int, world_T_base: np.ndarray, others: list[np.ndarray]
    ) -> list[tuple[str, int, Any]]:
        """The frame (JPEG, or bgr8 Image with ``raw``) and its CameraInfo at ``t_ns``."""
        from twopoint.images import encode_compressed, encode_raw

        if self.effects is not None:  # blur and gains band by band as the renderer draws
            self.effects.begin(t_ns, world_T_base)
        img = self.renderer.render(world_T_base, others, self.rng, post=self.effects)
        if self.lens is not None:
            img = self.lens.apply(img)
        if self.frame_factors is not None:  # dust, skew, glare, lens dirt
            img = self.frame_factors.apply(img, t_ns, world_T_base, others)
        if self.cfg.raw:
            frame, topic = encode_raw(img, t_ns), TOPIC_IMAGE_RAW
        else:
            frame, topic = (
                encode_compressed(img, t_ns, self.cfg.jpeg_quality),
                TOPIC_IMAGE_COMPRESSED,
            )
        return [
            (topic, t_ns, frame),
            (TOPIC_CAMERA_INFO, t_ns, self._camera_info(t_ns)),
        ]

    def _camera_info(self, t_ns: int) -> Any:
        """The CameraInfo at ``t_ns``: the first one's fields (the same for every frame; its
        arrays shared, read-only) under a new header."""
        from twopoint.bags import header
        from twopoint.camera import camera_info_message

        if self._info is None:
            self._info = camera_info_message(self.model, t_ns)
            return self._info
        return replace(self._info, header=header(t_ns, self._info.header.frame_id))
