"""Planar dead reckoning from the gyro and the wheel speeds, for the trackers' motion between frames.

The car's base_link pose in an ``odom`` frame of its own (x forward at the first reading, m, rad),
integrated from the IMU's yaw rate (each reading holds until the next, trapezoid in yaw) and the
mean of the four wheel speeds (the newest reading holds). Kept as a short history of poses at the
gyro's stamps so that the motion between two past instants (two frames' exposures) is read back
exactly; past the newest reading the pose is extrapolated at the newest rate and speed.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections import deque

HISTORY_S = 3.0  # poses kept this long behind the newest reading


def relative_pose(
    a: tuple[float, float, float], b: tuple[float, float, float]
) -> tuple[float, float, float]:
    """Pose ``b`` in the frame of pose ``a`` (both (x_m, y_m, yaw_rad) in one frame)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return c * dx + s * dy, -s * dx + c * dy, b[2] - a[2]


def compose(
    a: tuple[float, float, float], d: tuple[float, float, float]
) -> tuple[float, float, float]:
    """Pose ``a`` moved by ``d`` (given in a's frame)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return a[0] + c * d[0] - s * d[1], a[1] + s * d[0] + c * d[1], a[2] + d[2]


class Odometry:
    """See the module docstring. Feed :meth:`on_gyro` and :meth:`on_wheels` in time order."""

    def __init__(self) -> None:
        self.speed_mps = 0.0
        self.rate_rps = 0.0
        self._t: deque[int] = deque()
        self._pose: deque[tuple[float, float, float]] = deque()
        self.distance_m = 0.0  # path length integrated so far

    def on_wheels(self, speed_mps: float) -> None:
        """The mean of the four wheel speeds (m/s)."""
        if math.isfinite(speed_mps):
            self.speed_mps = speed_mps

    def on_gyro(self, t_ns: int, rate_rps: float) -> None:
        """The IMU's yaw rate (rad/s, z up) at ``t_ns``."""
        if not math.isfinite(rate_rps):
            return
        if not self._t:
            self._t.append(t_ns)
            self._pose.append((0.0, 0.0, 0.0))
            self.rate_rps = rate_rps
            return
        t0 = self._t[-1]
        if t_ns <= t0:
            self.rate_rps = rate_rps
            return
        dt = (t_ns - t0) * 1e-9
        x, y, yaw = self._pose[-1]
        dyaw = 0.5 * (self.rate_rps + rate_rps) * dt
        mid = yaw + 0.5 * dyaw
        d = self.speed_mps * dt
        self._t.append(t_ns)
        self._pose.append((x + d * math.cos(mid), y + d * math.sin(mid), yaw + dyaw))
        self.distance_m += abs(d)
        self.rate_rps = rate_rps
        limit = t_ns - int(HISTORY_S * 1e9)
        while len(self._t) > 2 and self._t[1] < limit:
            self._t.popleft()
            self._pose.popleft()

    @property
    def ready(self) -> bool:
        return bool(self._t)

    def pose_at(self, t_ns: int) -> tuple[float, float, float]:
        """base_link in the odom frame at ``t_ns`` (interpolated, or extrapolated past the ends)."""
        if not self._t:
            return 0.0, 0.0, 0.0
        ts = self._t
        if t_ns >= ts[-1]:
            h = (t_ns - ts[-1]) * 1e-9
            x, y, yaw = self._pose[-1]
            mid = yaw + 0.5 * self.rate_rps * h
            d = self.speed_mps * h
            return x + d * math.cos(mid), y + d * math.sin(mid), yaw + self.rate_rps * h
        i = bisect_right(ts, t_ns)
        if i == 0:  # before the history: extrapolate backwards from its first pose
            h = (t_ns - ts[0]) * 1e-9
            x, y, yaw = self._pose[0]
            return (
                x + self.speed_mps * h * math.cos(yaw),
                y + self.speed_mps * h * math.sin(yaw),
                yaw,
            )
        a, b = self._pose[i - 1], self._pose[i]
        f = (t_ns - ts[i - 1]) / (ts[i] - ts[i - 1])
        return a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])

    def motion(self, from_ns: int, to_ns: int) -> tuple[float, float, float]:
        """Where base_link at ``to_ns`` is in its own frame at ``from_ns`` (dx_m, dy_m, dyaw_rad)."""
        return relative_pose(self.pose_at(from_ns), self.pose_at(to_ns))
