"""The car's motion as its bag records it, for latency compensation when the commands do not act.

In an open-loop replay (``twopoint replay``, a played bag into the ROS node) the runtime's
commands reach no chassis: predicting the car's motion through them (as
:meth:`twopoint.control.stack.CarStack.relative_motion` does on the car) turns the lane seen in a
late frame by a yaw the recorded car never made, and the steering chases its own prediction
between the locks. :class:`RecordedMotion` predicts instead with what the recording says the car
does: the wheel speed, the gyro's yaw rate and the steering the chassis reports applying
(``/chassisState.steering``), the latter's steady yaw rate reached with the chassis lag (the same
yaw model, :func:`twopoint.control.prediction.predict_pose`, with the recorded wheel in place of
the commanded one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from twopoint.autorally import TOPIC_CHASSIS_STATE, TOPIC_IMU, TOPIC_WHEELS
from twopoint.control.prediction import predict_pose
from twopoint.control.steering import yaw_response
from twopoint.control.vehicle_model import VehicleModelConfig

MOTION_SOURCES = ("auto", "commands", "recorded")


@dataclass(frozen=True)
class _Origin:
    t_ns: int
    world_T_base: np.ndarray
    velocity_world: np.ndarray


class RecordedMotion:
    """Wheel speed, gyro and the chassis' reported steering; the motion they predict."""

    def __init__(self, vehicle: VehicleModelConfig) -> None:
        self.vehicle = vehicle
        self.gyro_z_rps = 0.0
        self.wheel_speed_mps = math.nan
        self.steering: float | None = None  # normalised, +1 right (nan before /chassisState)
        self.steering_commander = ""  # who the chassis says steers it
        self._yaw_cache: tuple[float, Any] | None = None

    def receive(self, topic: str, t_ns: int, msg: Any) -> None:
        if topic == TOPIC_IMU:
            self.gyro_z_rps = float(msg.angular_velocity.z)
        elif topic == TOPIC_WHEELS:
            self.wheel_speed_mps = 0.25 * (msg.lfSpeed + msg.rfSpeed + msg.lbSpeed + msg.rbSpeed)
        elif topic == TOPIC_CHASSIS_STATE:
            self.on_chassis_state(float(msg.steering), str(msg.steeringCommander))

    def on_chassis_state(self, steering: float, commander: str) -> None:
        """The chassis' report: the steering it applies (normalised) and who commands it."""
        self.steering, self.steering_commander = steering, commander

    def _yaw(self, speed_mps: float) -> Any:
        key = round(speed_mps, 1)  # the linear model's lag and understeer vary slowly with speed
        if self._yaw_cache is None or self._yaw_cache[0] != key:
            self._yaw_cache = (key, yaw_response(self.vehicle, key))
        return self._yaw_cache[1]

    def steady_yaw_rate(self, speed_mps: float) -> tuple[float, float] | None:
        """(the yaw rate the recorded wheel settles to (rad/s), chassis lag (s)); None without a
        chassis report (the gyro's rate is held)."""
        if self.steering is None or not math.isfinite(self.steering):
            return None
        yr = self._yaw(speed_mps)
        v = self.vehicle  # the calibrated linkage (calibration/vehicle.py): G (-u max) + offset
        wheel = -self.steering * v.steering_gain * math.radians(v.max_steer_deg)
        wheel += v.steering_offset_rad
        return speed_mps * math.tan(wheel) / (
            self.vehicle.wheelbase_m * yr.understeer_factor
        ), yr.lag_s

    def relative_motion(
        self, from_ns: int, t_ns: int, horizon_s: float
    ) -> tuple[float, float, float]:
        """(dx_m, dy_m, dyaw_rad) of base_link at ``t_ns + horizon_s`` in its frame at ``from_ns``."""
        v = self.wheel_speed_mps if math.isfinite(self.wheel_speed_mps) else 0.0
        origin = _Origin(from_ns, np.eye(4), np.array([v, 0.0, 0.0]))
        p = predict_pose(origin, t_ns, horizon_s, self.gyro_z_rps, self.steady_yaw_rate)
        return p.pred_x_m, p.pred_y_m, p.pred_yaw_rad
