"""IMU + wheel-odometry bags of a robot that is not AutoRally (a skid-steer platform, Jackal-like).

Kinematic truth on flat ground: forward speed ``v(t)`` and yaw rate ``w(t)`` smooth random
profiles (a seeded sum of sinusoids, speed ramped up from rest or already cruising), base_link
at the centre of the wheels (no lateral slip there). What the bag carries:

* ``/imu/data`` sensor_msgs/Imu at ``imu_rate_hz``: gyro and specific force (gravity included)
  of an IMU mounted at ``imu_p_m`` with axes rotated by ``imu_rpy_rad`` (tf2 fixed-axis roll,
  pitch, yaw: base_R_imu), white noise, turn-on biases and bias random walks; its own orientation
  world_R_imu (the truth plus ``orientation_noise_rad`` white noise and a slow yaw wander);
  covariances as a driver publishes them (``publish_imu_covariance``: per-sample variances of the
  stated noise, which is ``accel_stated_sigma`` not the real one; else all zero).
* ``/odom`` nav_msgs/Odometry at ``odom_rate_hz`` from the wheel controller: body twist with a
  scale error, white noise, and the controller's fixed covariance (``odom_twist_covariance``:
  the diagonal of vx, vy, vz, wx, wy, wz), its pose dead-reckoned.
* ``/ground_truth/state`` nav_msgs/Odometry: the true base_link pose (scoring only).

Nothing of the localization is imported (this is the simulator side).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from twopoint.bags import AtomicBagWriter, header, msg, odometry, vector3

GRAVITY_MPS2 = 9.80665
T0_NS = 1_700_000_000_000_000_000


@dataclass
class OtherRobotConfig:
    """A skid-steer robot with a rotated, offset IMU; see the module docstring."""

    duration_s: float = 60.0
    seed: int = 0
    start: str = "rest"  # "rest": 3 s still, then a ramp | "motion": cruising from the first sample
    cruise_mps: float = 1.5
    yaw_rate_max_rps: float = 0.6
    imu_rate_hz: float = 100.0
    odom_rate_hz: float = 50.0
    imu_p_m: list[float] = field(default_factory=lambda: [0.12, -0.08, 0.25])
    imu_rpy_rad: list[float] = field(default_factory=lambda: [math.pi / 2, 0.0, -math.pi / 2])
    accel_noise_density: float = 0.03  # m/s^2/sqrt(Hz): ten times AutoRally's config
    accel_stated_sigma: float = 0.01  # per-sample sigma the driver's covariance claims (m/s^2)
    gyro_noise_density: float = 0.0005  # rad/s/sqrt(Hz)
    accel_bias_sigma0: float = 0.08  # m/s^2
    gyro_bias_sigma0: float = 0.003  # rad/s
    accel_bias_rw: float = 0.001  # m/s^3/sqrt(Hz)
    gyro_bias_rw: float = 5e-5  # rad/s^2/sqrt(Hz)
    orientation_noise_rad: float = 0.005
    orientation_yaw_wander_rad: float = (
        0.01  # amplitude of a slow yaw error of the IMU's own filter
    )
    publish_imu_covariance: bool = True
    odom_scale: float = 1.0  # odometry speed / true speed (its error adds to any drift 1:1)
    odom_noise_mps: float = 0.01
    odom_yaw_rate_noise_rps: float = 0.02
    odom_twist_covariance: list[float] = field(
        default_factory=lambda: [1e-3, 1e-3, 1e6, 1e6, 1e6, 0.03]
    )
    imu_topic: str = "/imu/data"
    odom_topic: str = "/odom"
    ground_truth_topic: str = "/ground_truth/state"


def _profiles(cfg: OtherRobotConfig, t: np.ndarray, rng: np.random.Generator) -> tuple:
    """Speed (m/s) and yaw rate (rad/s) at times ``t`` (s)."""
    f = rng.uniform(0.02, 0.12, 4)
    ph = rng.uniform(0, 2 * math.pi, 4)
    amp = rng.uniform(0.4, 1.0, 4)
    w = sum(a * np.sin(2 * math.pi * fi * t + p) for a, fi, p in zip(amp, f, ph, strict=True))
    w = cfg.yaw_rate_max_rps * w / amp.sum()
    v = cfg.cruise_mps * (1.0 + 0.25 * np.sin(2 * math.pi * 0.05 * t + ph[0]))
    if cfg.start == "rest":
        ramp = np.clip((t - 3.0) / 3.0, 0.0, 1.0)
        ramp = ramp * ramp * (3 - 2 * ramp)
        v, w = v * ramp, w * ramp
    elif cfg.start != "motion":
        raise ValueError(f"start={cfg.start}: expected rest or motion")
    return v, w


def simulate_other_robot(cfg: OtherRobotConfig, out: str | Path, overwrite: bool = True) -> Path:
    """Write the bag; returns its path."""
    rng = np.random.default_rng(cfg.seed)
    dt = 1.0 / 1000.0
    t = np.arange(0.0, cfg.duration_s + dt, dt)
    v, w = _profiles(cfg, t, rng)
    yaw = np.r_[0.0, np.cumsum(0.5 * (w[1:] + w[:-1]) * dt)] + rng.uniform(-math.pi, math.pi)
    vx, vy = v * np.cos(yaw), v * np.sin(yaw)
    x = np.r_[0.0, np.cumsum(0.5 * (vx[1:] + vx[:-1]) * dt)]
    y = np.r_[0.0, np.cumsum(0.5 * (vy[1:] + vy[:-1]) * dt)]
    a_fwd = np.gradient(v, dt)
    alpha = np.gradient(w, dt)
    b_r_i = Rotation.from_euler("ZYX", cfg.imu_rpy_rad[::-1]).as_matrix()
    p = np.asarray(cfg.imu_p_m, dtype=float)
    # specific force at the IMU in base_link: a + alpha x p + w x (w x p) + g up
    f_base = np.zeros((len(t), 3))
    f_base[:, 0] = a_fwd - alpha * p[1] - w * w * p[0]
    f_base[:, 1] = v * w + alpha * p[0] - w * w * p[1]
    f_base[:, 2] = GRAVITY_MPS2
    ba = rng.normal(0, cfg.accel_bias_sigma0, 3)
    bg = rng.normal(0, cfg.gyro_bias_sigma0, 3)
    sa = cfg.accel_noise_density * math.sqrt(cfg.imu_rate_hz)
    sg = cfg.gyro_noise_density * math.sqrt(cfg.imu_rate_hz)
    wander_f, wander_ph = rng.uniform(0.005, 0.02), rng.uniform(0, 2 * math.pi)
    acov = (
        np.eye(3).ravel() * cfg.accel_stated_sigma**2 if cfg.publish_imu_covariance else np.zeros(9)
    )
    gcov = np.eye(3).ravel() * sg**2 if cfg.publish_imu_covariance else np.zeros(9)
    ocov = np.eye(3).ravel() * max(cfg.orientation_noise_rad, 1e-4) ** 2
    tw_cov = np.zeros(36)
    tw_cov[[0, 7, 14, 21, 28, 35]] = cfg.odom_twist_covariance
    i_imu = np.round(np.arange(0.0, cfg.duration_s, 1.0 / cfg.imu_rate_hz) / dt).astype(int)
    i_odom = np.round(np.arange(0.0, cfg.duration_s, 1.0 / cfg.odom_rate_hz) / dt).astype(int)
    events = sorted([(i, 0) for i in i_imu] + [(i, 1) for i in i_odom] + [(i, 2) for i in i_odom])
    # IMU readings and orientations for every IMU sample at once
    n = len(i_imu)
    steps_a = rng.normal(0, cfg.accel_bias_rw / math.sqrt(cfg.imu_rate_hz), (n, 3))
    steps_g = rng.normal(0, cfg.gyro_bias_rw / math.sqrt(cfg.imu_rate_hz), (n, 3))
    bias_a = ba + np.r_[np.zeros((1, 3)), np.cumsum(steps_a, axis=0)[:-1]]
    bias_g = bg + np.r_[np.zeros((1, 3)), np.cumsum(steps_g, axis=0)[:-1]]
    w_base = np.zeros((n, 3))
    w_base[:, 2] = w[i_imu]
    accs = f_base[i_imu] @ b_r_i + bias_a + rng.normal(0, sa, (n, 3))
    gyrs = w_base @ b_r_i + bias_g + rng.normal(0, sg, (n, 3))
    err = rng.normal(0, cfg.orientation_noise_rad, (n, 3))
    err[:, 2] += cfg.orientation_yaw_wander_rad * np.sin(
        2 * math.pi * wander_f * t[i_imu] + wander_ph
    )
    quats = (
        Rotation.from_rotvec(err)
        * Rotation.from_euler("z", yaw[i_imu][:, None])
        * Rotation.from_matrix(b_r_i)
    ).as_quat()
    imu_row = {i: k for k, i in enumerate(i_imu)}
    odom_pose = np.zeros(3)
    last_odom_i = 0
    with AtomicBagWriter(out, overwrite=overwrite) as bag:
        for i, kind in events:
            t_ns = T0_NS + round(t[i] * 1e9)
            if kind == 0:
                k = imu_row[i]
                acc, gyr, q = accs[k], gyrs[k], quats[k]
                bag.write(
                    cfg.imu_topic,
                    t_ns,
                    msg(
                        "sensor_msgs/msg/Imu",
                        header=header(t_ns, "imu_link"),
                        orientation=msg(
                            "geometry_msgs/msg/Quaternion", x=q[0], y=q[1], z=q[2], w=q[3]
                        ),
                        orientation_covariance=ocov.copy(),
                        angular_velocity=vector3(*gyr),
                        angular_velocity_covariance=gcov.copy(),
                        linear_acceleration=vector3(*acc),
                        linear_acceleration_covariance=acov.copy(),
                    ),
                )
            elif kind == 1:
                # encoders that do not turn read exactly 0
                moving = float(abs(v[i]) > 1e-9 or abs(w[i]) > 1e-9)
                vm = v[i] * cfg.odom_scale + moving * rng.normal(0, cfg.odom_noise_mps)
                wm = w[i] * cfg.odom_scale + moving * rng.normal(0, cfg.odom_yaw_rate_noise_rps)
                dto = (i - last_odom_i) * dt
                last_odom_i = i
                odom_pose += [
                    vm * math.cos(odom_pose[2]) * dto,
                    vm * math.sin(odom_pose[2]) * dto,
                    wm * dto,
                ]
                m = odometry(
                    t_ns,
                    (odom_pose[0], odom_pose[1], 0.0),
                    (0.0, 0.0, math.sin(odom_pose[2] / 2), math.cos(odom_pose[2] / 2)),
                    (vm, 0.0, 0.0),
                    (0.0, 0.0, wm),
                )
                m.twist.covariance = tw_cov.copy()
                bag.write(cfg.odom_topic, t_ns, m)
            else:
                q = (0.0, 0.0, math.sin(yaw[i] / 2), math.cos(yaw[i] / 2))
                bag.write(
                    cfg.ground_truth_topic,
                    t_ns,
                    odometry(t_ns, (x[i], y[i], 0.0), q, (v[i], 0.0, 0.0), (0.0, 0.0, w[i])),
                )
    return Path(out)
