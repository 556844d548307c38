"""Between a chassis command and the wheels: delay, steering trim, servo deadband, linkage backlash.

A command issued at t reaches the chassis at t + delay (compute, serial link, the chassis's own
loop); until then the previous one holds. The steering it carries then passes the servo's
deadband (a change smaller than the deadband does not move the servo), the linkage's backlash (a
play operator: the wheels follow the servo only once the play is taken up) and the trim (an
offset of the straight-ahead wheel angle); a drawn car's linkage scales the servo's angle by its
steering gain before the trim (sim/car_identity.py). The servo's time constant is the vehicle's, scaled by
a per-run factor. Delay, trim and the tau factor are drawn per run from the rig's generator.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from twopoint.autorally import ChassisCommand
from twopoint.errors import TwopointError
from twopoint.sim.world import ActuationConfig


@dataclass(frozen=True)
class DrawnActuation:
    """One car's actuation, as drawn for a run (SI units, wheel angles in rad)."""

    delay_s: float
    trim_rad: float
    servo_tau_scale: float


def _uniform(rng: np.random.Generator, lo_hi: list[float], key: str) -> float:
    if len(lo_hi) != 2 or not lo_hi[0] <= lo_hi[1]:
        raise TwopointError(f"actuation.{key}={lo_hi}: expected [lo, hi] with lo <= hi")
    lo, hi = float(lo_hi[0]), float(lo_hi[1])
    u = float(rng.random())  # always drawn, so the stream does not depend on lo == hi
    return lo + (hi - lo) * u


def draw_actuation(cfg: ActuationConfig, rng: np.random.Generator) -> DrawnActuation:
    """This run's delay, trim and servo-tau factor."""
    delay = _uniform(rng, cfg.delay_s, "delay_s") + cfg.extra_delay_s
    if delay < 0:
        raise TwopointError(f"actuation: delay {delay} s must be >= 0")
    trim = math.radians(cfg.trim_sigma_deg) * float(rng.standard_normal())
    tau = _uniform(rng, cfg.servo_tau_scale, "servo_tau_scale")
    if tau <= 0:
        raise TwopointError(f"actuation.servo_tau_scale={cfg.servo_tau_scale}: must be positive")
    return DrawnActuation(delay, trim, tau)


class Actuator:
    """Delay line and steering mechanics of one car (commands in AutoRally units, +1 right)."""

    def __init__(
        self,
        cfg: ActuationConfig,
        drawn: DrawnActuation,
        max_steer_deg: float,
        steering_gain: float = 1.0,
    ) -> None:
        if not steering_gain > 0:
            raise TwopointError(f"steering gain {steering_gain}: must be positive")
        self.cfg, self.drawn = cfg, drawn
        self.gain = float(steering_gain)  # servo -> wheel angle (a drawn car's linkage)
        self.delay_ns = round(drawn.delay_s * 1e9)
        max_steer = math.radians(max_steer_deg)
        self._trim = drawn.trim_rad / max_steer  # command units
        self._deadband = math.radians(cfg.deadband_deg) / max_steer
        self._half_play = 0.5 * math.radians(cfg.backlash_deg) / max_steer
        self._queue: deque[tuple[int, ChassisCommand]] = deque()
        self._servo = 0.0  # where the servo is told to go (after the deadband)
        self._wheels = 0.0  # where the linkage puts the wheels (after the backlash)
        self.received: ChassisCommand | None = None  # the last command the chassis received

    def issue(self, t_ns: int, cmd: ChassisCommand) -> None:
        """A command sent at ``t_ns``."""
        self._queue.append((t_ns + self.delay_ns, cmd))

    def due(self, t_ns: int) -> ChassisCommand | None:
        """The command that takes effect at ``t_ns`` (after the mechanics), or None if none new."""
        cmd = None
        while self._queue and self._queue[0][0] <= t_ns:
            cmd = self._queue.popleft()[1]
        if cmd is None:
            return None
        self.received = cmd
        return replace(cmd, steering=self._mechanics(cmd.steering))

    def _mechanics(self, steering: float) -> float:
        u = min(max(steering, -1.0), 1.0)
        if abs(u - self._servo) > self._deadband:
            self._servo = u
        if self._servo - self._wheels > self._half_play:
            self._wheels = self._servo - self._half_play
        elif self._wheels - self._servo > self._half_play:
            self._wheels = self._servo + self._half_play
        wheels = self._wheels if self.gain == 1.0 else self.gain * self._wheels
        return min(max(wheels - self._trim, -1.0), 1.0)
