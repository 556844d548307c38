"""Custom factors: base_link velocity measured in the body frame (wheel speeds); attitude parts.

Velocity: the error is ``e = R^T v - v_meas`` for a Pose3 ``world_T_base = (R, p)`` and a
world-frame velocity ``v`` (m/s). With gtsam's right perturbation ``R' = R Exp(w)``,
``de/dw = [R^T v]_x`` and ``de/dv = R^T``; the translation part of the pose has no effect.

Attitude (an IMU's own orientation estimate): yaw ``psi = atan2(R10, R00)`` (rad) against a
measured yaw, wrapped to (-pi, pi]; tilt: the first two components of the up axis in base_link,
``g = R^T e_z``, against the measured one (about the roll and pitch errors in rad, signs aside),
``dg/dw = [g]_x``.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Any

import gtsam
import numpy as np


def skew(v: np.ndarray) -> np.ndarray:
    """[v]_x, so that skew(a) @ b == cross(a, b)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def body_velocity_error(
    pose: gtsam.Pose3, vel: np.ndarray, measured: np.ndarray, jac: bool = False
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Error R^T v - measured (3,), with the Jacobians (3x6 on the pose, 3x3 on v) when asked."""
    rt = pose.rotation().matrix().T
    v_body = rt @ vel
    err = v_body - measured
    if not jac:
        return err, None, None
    h_pose = np.zeros((3, 6))
    h_pose[:, :3] = skew(v_body)
    return err, h_pose, rt


def _error(
    measured: np.ndarray, factor: gtsam.CustomFactor, values: gtsam.Values, jacobians: list | None
) -> np.ndarray:
    keys = factor.keys()
    pose = values.atPose3(keys[0])
    vel = values.atVector(keys[1])
    err, h_pose, h_vel = body_velocity_error(pose, vel, measured, jacobians is not None)
    if jacobians is not None:
        jacobians[0] = h_pose
        jacobians[1] = h_vel
    return err


def body_velocity_factor(
    pose_key: int, vel_key: int, measured_mps: np.ndarray, sigmas_mps: np.ndarray
) -> gtsam.CustomFactor:
    """Factor tying Pose3 ``pose_key`` and world velocity ``vel_key`` to a body-frame velocity."""
    noise = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigmas_mps, dtype=float))
    return gtsam.CustomFactor(
        noise, [pose_key, vel_key], partial(_error, np.asarray(measured_mps, dtype=float))
    )


def yaw_error(
    pose: gtsam.Pose3, measured_rad: float, jac: bool = False
) -> tuple[np.ndarray, np.ndarray | None]:
    """Wrapped yaw error (1,) of world_T_base against ``measured_rad``; 1x6 Jacobian when asked."""
    r = pose.rotation().matrix()
    c0, c1 = r[0, 0], r[1, 0]
    err = np.array([math.remainder(math.atan2(c1, c0) - measured_rad, math.tau)])
    if not jac:
        return err, None
    n = c0 * c0 + c1 * c1
    # first column c = R e_x moves by R (w x e_x) = R[:, 1] w_z - R[:, 2] w_y
    h = np.zeros((1, 6))
    h[0, 1] = -(c0 * r[1, 2] - c1 * r[0, 2]) / n
    h[0, 2] = (c0 * r[1, 1] - c1 * r[0, 1]) / n
    return err, h


def tilt_error(
    pose: gtsam.Pose3, measured_up_base: np.ndarray, jac: bool = False
) -> tuple[np.ndarray, np.ndarray | None]:
    """x, y of the base_link up axis ``R^T e_z`` minus the measured one (2,); 2x6 when asked."""
    g = pose.rotation().matrix()[2, :]  # R^T e_z
    err = g[:2] - np.asarray(measured_up_base, dtype=float)[:2]
    if not jac:
        return err, None
    h = np.zeros((2, 6))
    h[:, :3] = skew(g)[:2]
    return err, h


def gyro_bias_rate_error(
    bias: gtsam.imuBias.ConstantBias,
    row: np.ndarray,
    rate_rps: float,
    jac: bool = False,
) -> tuple[np.ndarray, np.ndarray | None]:
    """``rate - row . b_gyro - measured`` (1,) for ``(row, rate)`` = (base_R_imu[2], mean base
    yaw rate of the raw gyro); Jacobian 1x6 on the bias ([accelerometer, gyro] tangent)."""
    err = np.array([float(rate_rps) - float(row @ bias.gyroscope())])
    if not jac:
        return err, None
    return err, np.r_[np.zeros(3), -row][None, :]


def _bias_error(
    row: np.ndarray,
    gyro_rate: float,
    measured: float,
    factor: gtsam.CustomFactor,
    values: gtsam.Values,
    jacobians: list | None,
) -> np.ndarray:
    err, h = gyro_bias_rate_error(
        values.atConstantBias(factor.keys()[0]), row, gyro_rate - measured, jacobians is not None
    )
    if jacobians is not None:
        jacobians[0] = h
    return err


def yaw_rate_factor(
    bias_key: int,
    row: np.ndarray,
    gyro_rate_rps: float,
    measured_rps: float,
    sigma_rps: float,
    huber_k: float = 3.0,
) -> gtsam.CustomFactor:
    """Factor on an IMU bias: the raw gyro's base yaw rate ``gyro_rate_rps`` (= ``row . gyro``)
    less ``row . b_gyro`` equals an odometry yaw rate ``measured_rps`` (rad/s)."""
    noise: gtsam.noiseModel.Base = gtsam.noiseModel.Isotropic.Sigma(1, float(sigma_rps))
    if huber_k > 0:
        noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(huber_k), noise
        )
    fn = partial(
        _bias_error, np.asarray(row, dtype=float), float(gyro_rate_rps), float(measured_rps)
    )
    return gtsam.CustomFactor(noise, [bias_key], fn)


def _attitude_error(
    fn: Any, measured: Any, factor: gtsam.CustomFactor, values: gtsam.Values, jacobians: list | None
) -> np.ndarray:
    err, h = fn(values.atPose3(factor.keys()[0]), measured, jacobians is not None)
    if jacobians is not None:
        jacobians[0] = h
    return err


def yaw_factor(pose_key: int, measured_rad: float, sigma_rad: float) -> gtsam.CustomFactor:
    """Factor tying the yaw of Pose3 ``pose_key`` (world_T_base) to a measured yaw (rad)."""
    noise = gtsam.noiseModel.Isotropic.Sigma(1, float(sigma_rad))
    return gtsam.CustomFactor(noise, [pose_key], partial(_attitude_error, yaw_error, measured_rad))


def tilt_factor(pose_key: int, world_R_base: np.ndarray, sigma_rad: float) -> gtsam.CustomFactor:
    """Factor tying the roll and pitch of Pose3 ``pose_key`` to a measured attitude (rad)."""
    up = np.asarray(world_R_base, dtype=float)[2, :].copy()
    noise = gtsam.noiseModel.Isotropic.Sigma(2, float(sigma_rad))
    return gtsam.CustomFactor(noise, [pose_key], partial(_attitude_error, tilt_error, up))
