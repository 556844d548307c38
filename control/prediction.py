"""Latency compensation: the localizer's latest pose carried forward to when the command acts.

The driver model should see only its own delay T_P, as a human does, not T_P plus the robot's.
The pose (at its own stamp, <= the tick) is predicted ``horizon_s`` past the tick, plus its age, at
the estimate's velocity and a yaw rate ``r``: the gyro's last reading or, when the controller
models the wheel (``steady_yaw_rate``), the mean over the horizon h of a rate relaxing from the
gyro's r0 to the steady rate r_ss of the commanded wheel angle with the chassis lag T:
``r_ss + (r0 - r_ss) T/h (1 - exp(-h/T))``. The lag budget is in docs/steering.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from twopoint.poses import planar_of


class PoseEstimate(Protocol):
    """What an estimator's ``latest()`` returns (e.g. twopoint.localization.online.EstimatedPose)."""

    t_ns: int
    world_T_base: np.ndarray
    velocity_world: np.ndarray


class Estimator(Protocol):
    """An online localizer: fed the car's messages, asked for its latest pose."""

    def add(self, topic: str, t_ns: int, msg: Any) -> None: ...

    def latest(self) -> PoseEstimate | None: ...


@dataclass(frozen=True)
class PoseReading:
    """An estimate at its own stamp (ENU, m, rad) and its prediction to the command time."""

    t_ns: int
    x_m: float
    y_m: float
    yaw_rad: float
    pred_x_m: float
    pred_y_m: float
    pred_yaw_rad: float


def predict_pose(
    estimate: PoseEstimate,
    t_tick_ns: int,
    horizon_s: float,
    gyro_z_rps: float,
    steady_yaw_rate: Callable[[float], tuple[float, float] | None] | None = None,
) -> PoseReading:
    """The estimate and its prediction to ``t_tick_ns + horizon_s`` (no prediction if horizon <= 0)."""
    x, y, yaw = planar_of(estimate.world_T_base)
    t_ns, r = int(estimate.t_ns), gyro_z_rps
    vxw, vyw = float(estimate.velocity_world[0]), float(estimate.velocity_world[1])
    h = horizon_s + (t_tick_ns - t_ns) * 1e-9 if horizon_s > 0 else 0.0
    model = steady_yaw_rate(math.hypot(vxw, vyw)) if steady_yaw_rate is not None else None
    if model is not None and h > 0.0:
        r_ss, lag = model
        r = r_ss + (r - r_ss) * lag / h * (1.0 - math.exp(-h / lag)) if lag > 0 else r_ss
    # constant speed and turn rate over the horizon (second order)
    px = x + vxw * h - 0.5 * r * vyw * h * h
    py = y + vyw * h + 0.5 * r * vxw * h * h
    return PoseReading(t_ns, x, y, yaw, px, py, yaw + r * h)
