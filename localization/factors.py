"""Custom factors: base_link velocity measured in the body frame (wheel speeds).

The error is ``e = R^T v - v_meas`` for a Pose3 ``world_T_base = (R, p)`` and a world-frame
velocity ``v`` (m/s). With gtsam's right perturbation ``R' = R Exp(w)``,
``de/dw = [R^T v]_x`` and ``de/dv = R^T``; the translation part of the pose has no effect.
"""

from __future__ import annotations

from functools import partial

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
