"""Shared pieces of the factor graph: keys, IMU preintegration, GPS and wheel-speed factors.

States at fixed times ``t_k = k * period`` (absolute ns grid): X(k) Pose3 world_T_base (ENU),
V(k) world velocity of base_link (m/s), B(k) IMU bias (accelerometer m/s^2, gyro rad/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X

from twopoint.localization.config import EstimatorConfig, SensorsConfig
from twopoint.localization.contact import ContactModel
from twopoint.localization.factors import (
    body_velocity_factor,
    tilt_factor,
    yaw_factor,
    yaw_rate_factor,
)
from twopoint.poses import rpy_matrix

__all__ = ["B", "V", "X", "GraphModel", "cross3"]

# a still state's velocity (m/s, every axis): the wheels' resolution at rest, not their driving sigma
ZERO_VELOCITY_SIGMA_MPS = 0.01


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for 3-vectors (np.cross is slow on single vectors)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


@dataclass
class GraphModel:
    """Constants derived once from the sensor and estimator configs."""

    sensors: SensorsConfig
    estimator: EstimatorConfig

    def __post_init__(self) -> None:
        imu = self.sensors.imu
        if self.estimator.rate_hz <= 0:
            raise ValueError("estimator.rate_hz must be positive")
        self.period_ns = round(1e9 / self.estimator.rate_hz)
        if imu.base_rpy_imu_rad is None:
            raise ValueError(
                "sensors.imu.base_rpy_imu_rad is null: estimate the mounting first "
                "(twopoint.localization.mounting.resolve_mounting)"
            )
        self.base_R_imu = rpy_matrix(imu.base_rpy_imu_rad)
        self.base_p_imu = np.asarray(imu.base_p_imu_m, dtype=float)
        # the IMU's lever arm in its own axes, for the Euler term (None: not corrected)
        self.lever_imu: np.ndarray | None = (
            self.base_R_imu.T @ self.base_p_imu
            if imu.euler_lever_correction and np.any(self.base_p_imu != 0.0)
            else None
        )
        self.lever = np.asarray(self.sensors.gps.base_p_antenna_m, dtype=float)
        self.contact_model = ContactModel.from_config(self.sensors.wheel)
        w = self.sensors.wheel
        self.wheel_sigmas = np.array(
            [w.sigma_forward_mps, w.sigma_lateral_mps, w.sigma_vertical_mps], dtype=float
        )
        p = gtsam.PreintegrationCombinedParams.MakeSharedU(imu.gravity_mps2)
        i3 = np.eye(3)
        self.accel_sigmas = np.asarray(imu.accel_sigma_axes or [imu.accel_sigma] * 3, dtype=float)
        self.gyro_sigmas = np.asarray(imu.gyro_sigma_axes or [imu.gyro_sigma] * 3, dtype=float)
        p.setAccelerometerCovariance(np.diag(self.accel_sigmas**2))
        p.setGyroscopeCovariance(np.diag(self.gyro_sigmas**2))
        p.setIntegrationCovariance(i3 * imu.integration_sigma**2)
        p.setBiasAccCovariance(i3 * imu.accel_bias_rw**2)
        p.setBiasOmegaCovariance(i3 * imu.gyro_bias_rw**2)
        p.setBodyPSensor(gtsam.Pose3(gtsam.Rot3(self.base_R_imu), self.base_p_imu))
        self.pim_params = p
        # standing still: the gyro's mean over a state interval is its bias (white noise over it)
        self.zero_rate_sigmas_rps = (
            self.gyro_sigmas * math.sqrt(self.estimator.rate_hz)
            if imu.zero_rate_update
            else np.zeros(3)
        )

    # ----- grid -----------------------------------------------------------------------------
    def state_index(self, t_ns: int) -> int:
        """Index of the grid state nearest ``t_ns`` (ties go to the later state)."""
        return (int(t_ns) + self.period_ns // 2) // self.period_ns

    def state_time(self, k: int) -> int:
        return int(k) * self.period_ns

    # ----- measurements ---------------------------------------------------------------------
    def base_gyro(self, gyro_imu: np.ndarray) -> np.ndarray:
        """Angular velocity in base_link (rad/s) from an IMU-frame gyro reading."""
        return self.base_R_imu @ gyro_imu

    def wheel_measurement(self, speed_mps: float, omega_base: np.ndarray) -> np.ndarray:
        """Body-frame velocity of base_link implied by the no-slip point's forward speed (the
        point at that speed: :mod:`contact`)."""
        c = self.contact_model.at(speed_mps)
        return np.array([speed_mps, 0.0, 0.0]) - cross3(omega_base, c)

    def antenna_velocity(
        self, rot: np.ndarray, vel: np.ndarray, omega_base: np.ndarray
    ) -> np.ndarray:
        """World velocity of the antenna (m/s)."""
        return vel + rot @ cross3(omega_base, self.lever)

    # ----- factors --------------------------------------------------------------------------
    def wheel_factor(self, k: int, measured: np.ndarray) -> gtsam.CustomFactor:
        return body_velocity_factor(X(k), V(k), measured, self.wheel_sigmas)

    def yaw_rate_factor(
        self, k: int, omega_base: np.ndarray, measured_rps: float
    ) -> gtsam.CustomFactor:
        """The odometry yaw rate (rad/s) against the raw mean base gyro ``omega_base`` on B(k)."""
        return yaw_rate_factor(
            B(k),
            self.base_R_imu[2],
            float(omega_base[2]),
            measured_rps,
            self.sensors.wheel.yaw_rate_sigma_rps,
        )

    def zero_rate_factor(self, k: int, omega_imu: np.ndarray) -> gtsam.NonlinearFactor:
        """Standing still: the gyro bias on B(k) equals the interval's mean raw gyro (IMU frame)."""
        sig = np.r_[[1e3] * 3, self.zero_rate_sigmas_rps]
        return gtsam.PriorFactorConstantBias(
            B(k),
            gtsam.imuBias.ConstantBias(np.zeros(3), np.asarray(omega_imu, dtype=float)),
            gtsam.noiseModel.Diagonal.Sigmas(sig),
        )

    def zero_velocity_factor(self, k: int) -> gtsam.NonlinearFactor:
        """Standing still: V(k) = 0 on every axis (the wheel factor's lateral sigma alone let a
        robot at rest drift sideways at 0.06 m/s on the accelerometers)."""
        return gtsam.PriorFactorVector(
            V(k), np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, ZERO_VELOCITY_SIGMA_MPS)
        )

    def base_attitude(self, world_R_imu: np.ndarray) -> np.ndarray:
        """world_R_base from the IMU's own orientation world_R_imu (its reference frame)."""
        return np.asarray(world_R_imu, dtype=float) @ self.base_R_imu.T

    def orientation_factors(self, k: int, world_R_base: np.ndarray) -> list[gtsam.CustomFactor]:
        """The IMU orientation's factors on X(k): yaw, and tilt when its sigma is positive."""
        imu = self.sensors.imu
        yaw = float(np.arctan2(world_R_base[1, 0], world_R_base[0, 0]))
        out = [yaw_factor(X(k), yaw, imu.orientation_yaw_sigma_rad)]
        if imu.orientation_tilt_sigma_rad > 0:
            out.append(tilt_factor(X(k), world_R_base, imu.orientation_tilt_sigma_rad))
        return out

    def gps_factor(
        self, k: int, antenna_enu: np.ndarray, sigma: np.ndarray
    ) -> gtsam.NonlinearFactor:
        scale = self.sensors.gps.sigma_scale
        noise = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigma, dtype=float) * scale)
        k_huber = self.sensors.gps.huber_k
        if k_huber > 0:
            noise = gtsam.noiseModel.Robust.Create(
                gtsam.noiseModel.mEstimator.Huber.Create(k_huber), noise
            )
        return gtsam.GPSFactorArm(X(k), np.asarray(antenna_enu, dtype=float), self.lever, noise)

    def gate_m(self, sigma: np.ndarray, since_accepted_s: float) -> float:
        """Horizontal gate radius (m) for a fix of per-axis ``sigma``."""
        g = self.sensors.gps
        base = max(g.gate_m, g.gate_sigmas * float(np.hypot(sigma[0], sigma[1])))
        return base + g.gate_growth_mps * max(0.0, since_accepted_s)
