"""Speed hold: a PID on the measured wheel speed, throttle out in [-1, 1], with anti-windup.

The measurement is the mean of the four wheel speeds (m/s, /wheelSpeeds). A feed-forward term
``throttle_ff_per_mps * target`` carries most of the steady throttle, so the integrator only trims.
Anti-windup by conditional integration: the integrator does not grow while the output is
saturated in the direction the error would push it, and it is clamped to ``[-i_limit, i_limit]``.
The derivative acts on the measurement (no kick when the target changes), low-pass filtered.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class SpeedPidConfig:
    """Gains in throttle units per m/s (and per m, per m/s^2)."""

    target_mps: float = 4.0
    kp: float = 0.25
    ki: float = 0.4
    kd: float = 0.0
    throttle_ff_per_mps: float = 0.03
    i_limit: float = 0.5  # integrator contribution bound (throttle units)
    d_filter_s: float = 0.05  # derivative low-pass time constant
    max_throttle: float = 1.0
    min_throttle: float = -1.0


class SpeedPid:
    """Stateful PID: :meth:`step` (measured speed, dt) -> throttle."""

    def __init__(self, cfg: SpeedPidConfig) -> None:
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0
        self._last_meas: float | None = None
        self._d = 0.0
        self.throttle = 0.0

    def step(self, speed_mps: float, dt_s: float, target_mps: float | None = None) -> float:
        """Throttle for the measured ``speed_mps`` after ``dt_s`` seconds."""
        c = self.cfg
        target = c.target_mps if target_mps is None else target_mps
        if not math.isfinite(speed_mps):  # no measurement: hold the last output
            return self.throttle
        err = target - speed_mps
        if self._last_meas is not None and dt_s > 0.0 and c.kd:
            raw = -(speed_mps - self._last_meas) / dt_s
            alpha = dt_s / (c.d_filter_s + dt_s)
            self._d += alpha * (raw - self._d)
        self._last_meas = speed_mps
        ff = c.throttle_ff_per_mps * target
        unsat = ff + c.kp * err + self.integral + c.kd * self._d
        out = min(c.max_throttle, max(c.min_throttle, unsat))
        pushing_out = (unsat > c.max_throttle and err > 0) or (unsat < c.min_throttle and err < 0)
        if not pushing_out:
            self.integral = min(c.i_limit, max(-c.i_limit, self.integral + c.ki * err * dt_s))
        self.throttle = out
        return out
