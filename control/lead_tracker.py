"""The leading car tracked on the ground: a Kalman filter (coordinated turn) whose measurement is its box.

State: the leading car's base_link position, velocity and yaw rate (X, Y, VX, VY, W) in the
``odom`` frame of the car's dead reckoning (:mod:`twopoint.control.odometry`), predicted as a
coordinated turn (the velocity turns at W; a car in a curve is not a constant-velocity target)
with white acceleration noise ``accel_sigma_mps2`` and yaw-acceleration noise
``yaw_accel_sigma_rps2``; its heading is that of its velocity (the ego's own heading while the
track is slower than ``heading_min_speed_mps``, as when it has just started).

Measurement: the detection box itself. The predicted box is the AutoRally body's bounding box at
the tracked pose (the projection of :func:`twopoint.camera.car_box_px`, with which the labels were
made) seen from the ego's pose at the frame's exposure, clipped to the image; the innovation is the
four edges' differences. Each edge has a standard deviation of ``sigma_px`` plus ``sigma_rel`` of
the box's size, and both rows share ``pitch_sigma_px`` (the camera pitches on the suspension and
the ground, which moves the whole box up or down: read as range through the bottom row alone, that
is metres at 5 m), both columns ``bearing_sigma_px``; an edge at the image border (the car partly
out of view) says nothing and is left out. The Jacobian in (X, Y) is numerical. Modelling the
box, rather than carrying one pixel's ray to the ground, keeps the estimate unbiased when the
leading car turns (its box then spans its side too, and the box's bottom-centre is no longer its
rear) and uses the box's size for the range.

A detection farther than the chi-square quantile ``gate_probability`` (dof = edges used) from the
prediction is refused and counted (a false box on the roadside, a second car); the track lives on
through missed or refused detections until ``timeout_s`` (the runtime's ``lead_timeout_s``) after
its last accepted one, and after ``reset_after`` refusals in a row the next detection restarts it.
A (re)start places the car where the box's bottom-centre ray meets the ground at its rear and
refines the position on the box (Gauss-Newton).

Read-out: where the leading car's rear will be when the command acts, in base_link's frame
predicted to then - its bearing is theta_far, its forward distance the gap keeper's range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from twopoint.autorally import AXLE_HEIGHT_M, BODY_BOX_MIN_BASE_M
from twopoint.camera import CameraModel, car_boxes_px, undistort_pixels
from twopoint.control.odometry import compose, relative_pose
from twopoint.poses import planar_matrix

REAR_M = float(BODY_BOX_MIN_BASE_M[0])  # the body's rear face in its base_link (x, m; negative)
Pose2 = tuple[float, float, float]


@dataclass
class LeadTrackerConfig:
    """Noise, gate and lifetime of :class:`LeadTracker` (px, m/s^2, m/s)."""

    sigma_px: float = 3.0  # each box edge
    sigma_rel: float = 0.05  # plus this share of the box's width (x edges) or height (y edges)
    # shared by both edges of an axis (the box's size is free of them): the camera's pitch on the
    # suspension and the ground moves both rows; what moves the whole box sideways, both columns
    pitch_sigma_px: float = 15.0
    bearing_sigma_px: float = 8.0
    border_px: float = 2.0  # a detected edge this near the image border is the image's
    accel_sigma_mps2: float = 3.0  # the leading car's unmodelled acceleration (driver, braking)
    yaw_accel_sigma_rps2: float = 2.0  # how fast its yaw rate changes (curve entries, weaving)
    initial_yaw_rate_sigma_rps: float = 0.5  # the first detection says nothing of its turning
    initial_speed_sigma_mps: float = 3.0  # the first detection says nothing of its velocity
    heading_min_speed_mps: float = 1.0  # slower tracks take the ego's heading
    gate_probability: float = 0.999  # a correct detection is refused this rarely
    reset_after: int = 4  # this many detections refused in a row: the next one restarts it


def ground_point_m(u_px: float, v_px: float, camera: CameraModel) -> tuple[float, float] | None:
    """Where the ray of pixel (u, v) meets flat ground, (x forward, y left) m in base_link; None
    when it does not reach the ground ahead."""
    ray = np.r_[undistort_pixels(camera, np.array([[u_px, v_px]]))[0], 1.0]
    R, o = camera.base_T_cam[:3, :3], camera.base_T_cam[:3, 3]
    d = R @ ray
    if d[2] >= -1e-6:
        return None
    t = (-AXLE_HEIGHT_M - o[2]) / d[2]
    x, y = float(o[0] + t * d[0]), float(o[1] + t * d[1])
    return (x, y) if x > 0 else None


class LeadTracker:
    """See the module docstring. Times are the frames' exposure stamps (ns); poses are base_link's
    (x_m, y_m, yaw_rad) in odom."""

    def __init__(
        self, camera: CameraModel, cfg: LeadTrackerConfig | None = None, timeout_s: float = 0.5
    ) -> None:
        self.camera = camera
        self.cfg = cfg or LeadTrackerConfig()
        self.timeout_s = timeout_s
        self.s = np.zeros(5)  # X, Y, VX, VY, W in odom (m, m/s, rad/s)
        self.P = np.eye(5)
        self.t_ns: int | None = None  # the state's time
        self.last_ok_ns: int | None = None  # the last accepted detection's exposure
        self.refused_in_row = 0
        self.detections = self.refused = self.restarts = 0
        self._ego_yaw = 0.0  # the ego's heading at the newest detection (the slow track's heading)
        self._gate = {k: float(chi2.ppf(self.cfg.gate_probability, k)) for k in range(1, 5)}

    def alive(self, t_ns: int) -> bool:
        """Whether the track is still held at ``t_ns`` (an accepted detection within the timeout)."""
        return self.last_ok_ns is not None and (t_ns - self.last_ok_ns) * 1e-9 <= self.timeout_s

    @staticmethod
    def _turn(s: np.ndarray, h: float) -> np.ndarray:
        """The state moved on by ``h`` s as a coordinated turn."""
        x, y, vx, vy, w = s
        wh = w * h
        if abs(wh) < 1e-6:
            a, b = h, 0.5 * w * h * h  # sin(wh)/w, (1 - cos(wh))/w to first order
        else:
            a, b = math.sin(wh) / w, (1.0 - math.cos(wh)) / w
        c, sn = math.cos(wh), math.sin(wh)
        return np.array(
            [x + a * vx - b * vy, y + b * vx + a * vy, c * vx - sn * vy, sn * vx + c * vy, w]
        )

    def _predicted(self, t_ns: int) -> tuple[np.ndarray, np.ndarray]:
        assert self.t_ns is not None
        h = (t_ns - self.t_ns) * 1e-9
        x = self._turn(self.s, h)
        F = np.zeros((5, 5))
        for j in range(5):
            d = np.zeros(5)
            d[j] = 1e-4
            F[:, j] = (self._turn(self.s + d, h) - x) / 1e-4
        qa, qw = self.cfg.accel_sigma_mps2**2, self.cfg.yaw_accel_sigma_rps2**2
        G = np.array([[0.5 * h * h, 0], [0, 0.5 * h * h], [h, 0], [0, h]])
        Q = np.zeros((5, 5))
        Q[:4, :4] = qa * G @ G.T
        Q[4, 4] = qw * h * h
        return x, F @ self.P @ F.T + Q

    def _heading(self, s: np.ndarray) -> float:
        if math.hypot(s[2], s[3]) >= self.cfg.heading_min_speed_mps:
            return math.atan2(s[3], s[2])
        return self._ego_yaw

    def _boxes(self, xy: np.ndarray, yaw: float, ego: Pose2) -> np.ndarray | None:
        """The predicted boxes (k, 4: x0, y0, x1, y1) clipped to the image of the car at the
        positions ``xy`` (k, 2) with heading ``yaw``, or None when one is behind the camera."""
        cars = np.stack([planar_matrix(x, y, yaw) for x, y in xy])
        b = car_boxes_px(self.camera, planar_matrix(*ego), cars)
        if b is None:
            return None
        w, h = float(self.camera.width), float(self.camera.height)
        return np.clip(b, 0.0, [w, h, w, h])

    def _edges(self, box: np.ndarray) -> np.ndarray:
        """Which of a detected box's edges are the car's (not at the image border)."""
        m, w, h = self.cfg.border_px, float(self.camera.width), float(self.camera.height)
        return np.array([box[0] > m, box[1] > m, box[2] < w - m, box[3] < h - m])

    def _linearised(
        self, xy: np.ndarray, yaw: float, ego: Pose2, box: np.ndarray, used: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Innovation, Jacobian in (X, Y) and noise covariance of the used edges; None when the
        predicted car is behind the camera."""
        eps = 0.01  # m
        bs = self._boxes(xy[None, :] + np.array([[0.0, 0.0], [eps, 0.0], [0.0, eps]]), yaw, ego)
        if bs is None:
            return None
        b0 = bs[0]
        J = (bs[1:] - b0).T / eps
        size = np.array([box[2] - box[0], box[3] - box[1]] * 2)
        sig = self.cfg.sigma_px + self.cfg.sigma_rel * np.abs(size)
        R = np.diag(sig**2)
        R += self.cfg.pitch_sigma_px**2 * np.outer([0, 1, 0, 1], [0, 1, 0, 1])
        R += self.cfg.bearing_sigma_px**2 * np.outer([1, 0, 1, 0], [1, 0, 1, 0])
        return (box - b0)[used], J[used], R[np.ix_(used, used)]

    def _start(self, t_ns: int, box: np.ndarray, ego: Pose2, used: np.ndarray) -> bool:
        """(Re)start from one box: the bottom-centre's ground point as the rear, refined on the box."""
        gp = ground_point_m(0.5 * (box[0] + box[2]), box[3], self.camera)
        if gp is None:
            return False
        yaw = ego[2]  # until the track has a velocity: the ego's heading
        rear = compose(ego, (gp[0], gp[1], 0.0))
        xy = np.array(compose(rear, (-REAR_M, 0.0, 0.0))[:2])
        info = np.eye(2) * 1e-6
        for _ in range(3):
            lin = self._linearised(xy, yaw, ego, box, used)
            if lin is None:
                return False
            nu, J, R = lin
            Ri = np.linalg.inv(R)
            info = J.T @ Ri @ J + np.eye(2) * 1e-6
            xy = xy + np.linalg.solve(info, J.T @ Ri @ nu)
        self.s = np.r_[xy, 0.0, 0.0, 0.0]
        self.P = np.diag(
            [0.0, 0.0]
            + [self.cfg.initial_speed_sigma_mps**2] * 2
            + [self.cfg.initial_yaw_rate_sigma_rps**2]
        )
        self.P[:2, :2] = np.linalg.inv(info)
        self.t_ns = self.last_ok_ns = t_ns
        self.refused_in_row = 0
        self.restarts += 1
        return True

    def update(self, t_ns: int, box_xyxy_px: tuple[float, float, float, float], ego: Pose2) -> bool:
        """A detection box of the frame exposed at ``t_ns``, with the ego's odom pose then; False
        when the gate refused it (or it cannot be placed on the ground)."""
        self.detections += 1
        self._ego_yaw = ego[2]
        box = np.asarray(box_xyxy_px, dtype=float)
        used = self._edges(box)
        if used.sum() < 2:
            self.refused += 1
            return False
        fresh = not self.alive(t_ns) or self.refused_in_row >= self.cfg.reset_after
        if fresh or self.t_ns is None:
            ok = self._start(t_ns, box, ego, used)
            if not ok:
                self.refused += 1
            return ok
        x, P = self._predicted(max(t_ns, self.t_ns))
        lin = self._linearised(x[:2], self._heading(x), ego, box, used)
        if lin is None:
            self.refused += 1
            self.refused_in_row += 1
            return False
        nu, J, R = lin
        H = np.c_[J, np.zeros((len(nu), 3))]
        S = H @ P @ H.T + R
        if float(nu @ np.linalg.solve(S, nu)) > self._gate[len(nu)]:
            self.refused += 1
            self.refused_in_row += 1
            return False
        K = np.linalg.solve(S, H @ P).T
        self.s = x + K @ nu
        IKH = np.eye(5) - K @ H
        P = IKH @ P @ IKH.T + K @ R @ K.T
        self.P = 0.5 * (P + P.T)
        self.t_ns = self.last_ok_ns = max(t_ns, self.t_ns)
        self.refused_in_row = 0
        return True

    def position_in(self, t_ns: int, base_pose: Pose2) -> np.ndarray:
        """The leading car's rear (ground point, centre of its rear face) predicted to ``t_ns``, in
        the frame of ``base_pose`` (base_link's odom pose at that time): (x forward, y left) m."""
        x, _ = self._predicted(t_ns)
        rear = compose((x[0], x[1], self._heading(x)), (REAR_M, 0.0, 0.0))
        return np.array(relative_pose(base_pose, rear)[:2])

    def summary(self) -> dict[str, float]:
        return {
            "lead_detections": self.detections,
            "lead_refused": self.refused,
            "lead_track_restarts": self.restarts,
        }
