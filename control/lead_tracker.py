"""The leading car tracked on the ground: a constant-velocity Kalman filter in the odometry frame.

A detection box becomes a point on the ground: the ray of its bottom-centre pixel meets flat
ground (``z = -AXLE_HEIGHT_M`` in base_link) at the leading car's rear; the point's covariance is
the pixel noise (``sigma_u_px``, ``sigma_v_px``) carried through that ray (a numerical Jacobian:
the range is uncertain in proportion to its square, the bearing hardly). The point, in base_link at
the frame's exposure, goes into the ``odom`` frame of the car's dead reckoning
(:mod:`twopoint.control.odometry`), where the leading car is tracked as (X, Y, VX, VY) with white
acceleration noise ``accel_sigma_mps2``. A detection farther than ``gate_chi2`` (squared
Mahalanobis, 2 dof) from the prediction is refused and counted (a false box on the roadside, a
second car); the track lives on through missed or refused detections until ``timeout_s`` (the
runtime's ``lead_timeout_s``) after its
last accepted one, and after ``reset_after`` refusals in a row the next detection restarts it.

Read-out: where the leading car will be when the command acts, in base_link's frame predicted to
then - its bearing is theta_far, its forward distance the gap keeper's range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twopoint.autorally import AXLE_HEIGHT_M
from twopoint.camera import CameraModel


@dataclass
class LeadTrackerConfig:
    """Noise, gate and lifetime of :class:`LeadTracker` (px, m/s^2, s)."""

    sigma_u_px: float = 3.0  # box centre column
    sigma_v_px: float = 3.0  # box bottom row
    accel_sigma_mps2: float = 3.0  # the leading car's unmodelled acceleration (driver, curves)
    initial_speed_sigma_mps: float = 3.0  # the first detection says nothing of its velocity
    gate_chi2: float = 13.8  # 99.9 % of a correct detection, 2 dof
    reset_after: int = 4  # this many detections refused in a row: the next one restarts it


def ground_point_m(u_px: float, v_px: float, camera: CameraModel) -> tuple[float, float] | None:
    """Where the ray of pixel (u, v) meets flat ground, (x forward, y left) m in base_link; None
    when it does not reach the ground ahead."""
    ray = np.linalg.solve(camera.K, np.array([u_px, v_px, 1.0]))
    R, o = camera.base_T_cam[:3, :3], camera.base_T_cam[:3, 3]
    d = R @ ray
    if d[2] >= -1e-6:
        return None
    t = (-AXLE_HEIGHT_M - o[2]) / d[2]
    x, y = float(o[0] + t * d[0]), float(o[1] + t * d[1])
    return (x, y) if x > 0 else None


def box_ground_point(
    box_xyxy_px: tuple[float, float, float, float], camera: CameraModel, cfg: LeadTrackerConfig
) -> tuple[np.ndarray, np.ndarray] | None:
    """The box's bottom-centre ground point (2,) in base_link and its covariance (2, 2), or None."""
    x0, _, x1, y1 = box_xyxy_px
    u, v = 0.5 * (x0 + x1), y1
    p = ground_point_m(u, v, camera)
    if p is None:
        return None
    pu, pv = ground_point_m(u + 0.5, v, camera), ground_point_m(u, v + 0.5, camera)
    if pu is None or pv is None:
        return None
    J = np.array([[pu[0] - p[0], pv[0] - p[0]], [pu[1] - p[1], pv[1] - p[1]]]) / 0.5
    C = J @ np.diag([cfg.sigma_u_px**2, cfg.sigma_v_px**2]) @ J.T
    return np.array(p), C


class LeadTracker:
    """See the module docstring. Times are the frames' exposure stamps (ns)."""

    def __init__(self, cfg: LeadTrackerConfig | None = None, timeout_s: float = 0.5) -> None:
        self.cfg = cfg or LeadTrackerConfig()
        self.timeout_s = timeout_s
        self.s = np.zeros(4)  # X, Y, VX, VY in odom (m, m/s)
        self.P = np.eye(4)
        self.t_ns: int | None = None  # the state's time
        self.last_ok_ns: int | None = None  # the last accepted detection's exposure
        self.refused_in_row = 0
        self.detections = self.refused = self.restarts = 0

    def alive(self, t_ns: int) -> bool:
        """Whether the track is still held at ``t_ns`` (an accepted detection within the timeout)."""
        return self.last_ok_ns is not None and (t_ns - self.last_ok_ns) * 1e-9 <= self.timeout_s

    def _predicted(self, t_ns: int) -> tuple[np.ndarray, np.ndarray]:
        assert self.t_ns is not None
        h = (t_ns - self.t_ns) * 1e-9
        F = np.eye(4)
        F[0, 2] = F[1, 3] = h
        q = self.cfg.accel_sigma_mps2**2
        G = np.array([[0.5 * h * h, 0], [0, 0.5 * h * h], [h, 0], [0, h]])
        return F @ self.s, F @ self.P @ F.T + q * G @ G.T

    def update(
        self,
        t_ns: int,
        point_m: np.ndarray,
        cov_m2: np.ndarray,
        odom_pose: tuple[float, float, float],
    ) -> bool:
        """A detection's ground point (base_link at its exposure ``t_ns``; covariance ``cov_m2``)
        with the car's odom pose then; False when the gate refused it."""
        self.detections += 1
        c, s = math.cos(odom_pose[2]), math.sin(odom_pose[2])
        Rot = np.array([[c, -s], [s, c]])
        z = np.array(odom_pose[:2]) + Rot @ point_m
        Rz = Rot @ cov_m2 @ Rot.T
        fresh = not self.alive(t_ns) or self.refused_in_row >= self.cfg.reset_after
        if fresh or self.t_ns is None:
            self.s = np.r_[z, 0.0, 0.0]
            v2 = self.cfg.initial_speed_sigma_mps**2
            self.P = np.block([[Rz, np.zeros((2, 2))], [np.zeros((2, 2)), v2 * np.eye(2)]])
            self.t_ns = self.last_ok_ns = t_ns
            self.refused_in_row = 0
            self.restarts += 1
            return True
        x, P = self._predicted(max(t_ns, self.t_ns))
        H = np.zeros((2, 4))
        H[0, 0] = H[1, 1] = 1.0
        nu = z - H @ x
        S = H @ P @ H.T + Rz
        if float(nu @ np.linalg.solve(S, nu)) > self.cfg.gate_chi2:
            self.refused += 1
            self.refused_in_row += 1
            return False
        K = np.linalg.solve(S, H @ P).T
        self.s = x + K @ nu
        IKH = np.eye(4) - K @ H
        P = IKH @ P @ IKH.T + K @ Rz @ K.T
        self.P = 0.5 * (P + P.T)
        self.t_ns = self.last_ok_ns = max(t_ns, self.t_ns)
        self.refused_in_row = 0
        return True

    def position_in(self, t_ns: int, base_pose: tuple[float, float, float]) -> np.ndarray:
        """The leading car's predicted ground point at ``t_ns`` in the frame of ``base_pose``
        (base_link's odom pose at that time): (x forward, y left) m."""
        x, _ = self._predicted(t_ns)
        c, s = math.cos(base_pose[2]), math.sin(base_pose[2])
        dx, dy = x[0] - base_pose[0], x[1] - base_pose[1]
        return np.array([c * dx + s * dy, -s * dx + c * dy])

    def summary(self) -> dict[str, float]:
        return {
            "lead_detections": self.detections,
            "lead_refused": self.refused,
            "lead_track_restarts": self.restarts,
        }
