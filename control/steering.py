"""From the driver model's torque to an AutoRally steering command, and the chassis model it needs.

``delta = G T`` (rad, left positive) with the gain ``G`` of :func:`steering_gain_rad`: in the
steady state of a circle driven on the centerline the TPVDCM then commands the circle's kinematic
angle (times the understeer factor of :func:`yaw_response`). :class:`ServoPrecomp` inverts the
servo's lag; :class:`SteeringMap` turns the angle into a command, saturated and rate limited.
The derivation of G, its stability margin and the lag budget are in docs/steering.md.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from twopoint.control.vehicle_model import VehicleModelConfig
from twopoint.errors import TwopointError


@dataclass
class SteeringGainConfig:
    """How the TPVDCM's torque becomes a wheel angle, and which machine lags are compensated."""

    gain_radius_m: float = 0.0  # R of the derivation; 0 = small-curvature limit
    gain_rad_per_torque: float = 0.0  # explicit G; 0 = derive it
    gain_scale: float = 1.0  # extra factor on the derived G (1: the derivation as it stands)
    servo_precomp: bool = True  # invert the servo lag: wheel at delta by the next tick
    understeer: bool = True  # scale G by the chassis's 1 + K_us v^2 at the target speed
    predict_through_steering: bool = True  # latency compensation: yaw rate from the wheel model


@dataclass(frozen=True)
class YawResponse:
    """Linear single-track yaw response of the chassis at one speed (small angles)."""

    understeer_factor: float  # (v/L) / (r_ss/delta) = 1 + K_us v^2: extra wheel angle per curvature
    lag_s: float  # low-frequency phase lag of r/delta as a time (tyre and yaw dynamics), s


def single_track_ab(vehicle: VehicleModelConfig, speed_mps: float) -> tuple[np.ndarray, np.ndarray]:
    """The linear single-track model ``d/dt (vy, r) = A (vy, r) + B delta`` at ``speed_mps``
    (vy: lateral velocity of the CoG in base_link, m/s; r: yaw rate, rad/s; delta: front-wheel
    angle, rad, left positive). Axle stiffness = stiffness per unit load x static axle load."""
    p, v = vehicle, speed_mps
    L = p.lf_m + p.lr_m
    g = 9.80665 * p.mass_kg / L
    cf = p.cornering_stiffness_front_per_load * g * p.lr_m
    cr = p.cornering_stiffness_rear_per_load * g * p.lf_m
    m, iz, a, b = p.mass_kg, p.yaw_inertia_kgm2, p.lf_m, p.lr_m
    A = np.array(
        [
            [-(cf + cr) / (m * v), -(a * cf - b * cr) / (m * v) - v],
            [-(a * cf - b * cr) / (iz * v), -(a * a * cf + b * b * cr) / (iz * v)],
        ]
    )
    return A, np.array([cf / m, a * cf / iz])


def yaw_response(vehicle: VehicleModelConfig, speed_mps: float) -> YawResponse:
    """The chassis's yaw-rate response to the wheel angle, linearised about straight running.

    Cornering stiffness per axle is the per-load stiffness times the static axle load; the
    lateral/yaw state (vy, r) obeys the linear single-track model. The steady gain against the
    kinematic ``v/L`` gives the understeer factor; the phase of ``r/delta`` at 0.5 Hz, divided by the
    frequency, the lag (nearly constant below 2 Hz: 37-38 ms at 4 m/s).
    """
    A, B = single_track_ab(vehicle, max(speed_mps, 0.5))
    v, L = max(speed_mps, 0.5), vehicle.lf_m + vehicle.lr_m
    r_ss = float(-np.linalg.solve(A, B)[1])
    w = 2.0 * math.pi * 0.5
    r_w = np.linalg.solve(1j * w * np.eye(2) - A, B)[1]
    return YawResponse((v / L) / r_ss, float(-np.angle(r_w) / w))


class ServoPrecomp:
    """Inverse of the steering servo: the command that brings the modelled wheel to ``delta``.

    The servo is a first-order lag ``tau_s`` with a rate limit (the vehicle model's figures); a
    command issued at a tick acts ``delay_s`` later (any delay: commands still in flight are kept
    in a queue) and holds until the next one acts. Without compensation the wheel follows the
    driver's angle with a lag ``tau_s`` on top of the hold - phase the TPVDCM loop does not have to
    lose. This keeps a model of the wheel angle (run with the commands really sent) and returns the
    angle to command now so that, in the linear range, the modelled wheel is at ``delta`` one
    period ``h = dt`` after the command acts (deadbeat)::

        d_a = the modelled wheel when the new command acts (through the commands in flight)
        u   = (delta - d_a e^(-h/tau)) / (1 - e^(-h/tau))

    (The trunk targeted the next tick, ``h = dt - t_a``, which only suits a delay well below one
    period.) The saturation and rate
    limit of :class:`SteeringMap` still apply to ``u``; :meth:`sent` feeds the model the command
    actually sent, so the model does not wind up at full lock. :meth:`set_delay` takes a new
    delay estimate for the commands sent from then on.
    """

    def __init__(
        self,
        tau_s: float,
        dt_s: float,
        actuation_delay_s: float,
        rate_rps: float,
        substeps: int = 20,
    ) -> None:
        if not (tau_s > 0.0 and dt_s > 0.0 and actuation_delay_s >= 0.0):
            raise TwopointError(
                f"servo precompensation: tau_s={tau_s}, dt_s={dt_s}, "
                f"delay {actuation_delay_s} s out of range"
            )
        self.tau_s, self.dt_s = tau_s, dt_s
        self.rate = rate_rps if rate_rps > 0.0 else math.inf
        self.n = substeps
        self.t_s = 0.0  # model time of the current tick
        self.wheel_rad = 0.0  # modelled wheel angle at the current tick
        self.prev_rad = 0.0  # wheel angle the command acting now asked for
        self._queue: deque[tuple[float, float]] = deque()  # (acts at, angle) still in flight
        self.set_delay(actuation_delay_s)

    def set_delay(self, delay_s: float) -> None:
        """Delay of the commands sent from now on (s, >= 0)."""
        self.delay_s = max(float(delay_s), 0.0)

    def wheel_at_command(self) -> float:
        """Modelled wheel angle when the command issued now takes effect (rad)."""
        t, d, acting = self.t_s, self.wheel_rad, self.prev_rad
        t_end = self.t_s + self.delay_s
        for t_act, angle in self._queue:  # linear segments (the rate limit rarely binds here)
            if t_act >= t_end:
                break
            d = acting + (d - acting) * math.exp(-max(t_act - t, 0.0) / self.tau_s)
            t, acting = max(t_act, t), angle
        return acting + (d - acting) * math.exp(-(t_end - t) / self.tau_s)

    def angle(self, delta_rad: float) -> float:
        """The wheel angle to command now (before saturation) for ``delta_rad`` one hold later."""
        d_a = self.wheel_at_command()
        # deadbeat one full period after the command acts (a shorter target would ask the servo
        # for a step it cannot make: the inverse's gain 1/(1 - e^(-h/tau)) grows as h -> 0)
        b = math.exp(-self.dt_s / self.tau_s)
        return (delta_rad - d_a * b) / (1.0 - b)

    def _run(self, d: float, target: float, t_s: float) -> float:
        h = t_s / self.n
        for _ in range(self.n):  # the servo ODE, rate limit included
            d += h * min(max((target - d) / self.tau_s, -self.rate), self.rate)
        return d

    def sent(self, commanded_rad: float) -> None:
        """Advance the wheel model over one period with the angle actually commanded."""
        self._queue.append((self.t_s + self.delay_s, commanded_rad))
        t, t_next = self.t_s, self.t_s + self.dt_s
        d = self.wheel_rad
        while self._queue and self._queue[0][0] <= t_next + 1e-12:
            t_act, angle = self._queue.popleft()
            if t_act > t:
                d = self._run(d, self.prev_rad, t_act - t)
                t = t_act
            self.prev_rad = angle
        if t_next > t:
            d = self._run(d, self.prev_rad, t_next - t)
        self.wheel_rad, self.t_s = d, t_next


def steering_gain_rad(
    wheelbase_m: float,
    near_m: float,
    far_m: float,
    K_a: float,
    K_c: float,
    radius_m: float = 0.0,
) -> float:
    """The torque-to-wheel-angle gain G (rad per unit torque) of docs/steering.md:
    ``atan(L/R) / (K_a atan(l_f/R)/2 + K_c atan(l_n/R)/2)``, or ``2 L / (K_a l_f + K_c l_n)`` as R -> inf."""
    if radius_m <= 0.0 or math.isinf(radius_m):
        den = K_a * far_m + K_c * near_m
        if den <= 0.0:
            raise TwopointError("steering gain: K_a l_f + K_c l_n must be positive")
        return 2.0 * wheelbase_m / den
    den = 0.5 * (K_a * math.atan(far_m / radius_m) + K_c * math.atan(near_m / radius_m))
    if den <= 0.0:
        raise TwopointError("steering gain: K_a and K_c give no steady-state torque")
    return math.atan(wheelbase_m / radius_m) / den


class SteeringMap:
    """Stateful torque -> AutoRally steering command (saturated, rate limited to the servo).

    With a calibrated linkage (``steering_gain`` G, ``steering_offset_rad`` d0: the wheel angle is
    ``G (-u max_steer) + d0``) the command for a wanted angle ``delta`` is ``-(delta - d0) / (G
    max_steer)``, so that the wheels go where the controller means them to; G = 1, d0 = 0 is the
    nominal map.
    """

    def __init__(
        self,
        max_steer_deg: float,
        servo_rate_rps: float,
        dt_s: float,
        gain_rad_per_torque: float = 0.0,
        steering_gain: float = 1.0,
        steering_offset_rad: float = 0.0,
    ) -> None:
        if max_steer_deg <= 0.0:
            raise TwopointError(f"max_steer_deg={max_steer_deg}: must be positive")
        if not (steering_gain > 0.0 and math.isfinite(steering_gain)):
            raise TwopointError(f"steering_gain={steering_gain}: must be positive")
        if not math.isfinite(steering_offset_rad):
            raise TwopointError(f"steering_offset_rad={steering_offset_rad}: must be finite")
        self.gain = gain_rad_per_torque
        self.steering_gain, self.steering_offset_rad = steering_gain, steering_offset_rad
        self.max_steer_rad = math.radians(max_steer_deg)
        rate = servo_rate_rps / self.max_steer_rad * dt_s  # command units per step
        self.max_step = rate if servo_rate_rps > 0.0 else math.inf
        self.command = 0.0

    def angle_to_command(self, delta_rad: float) -> float:
        """Wheel angle (left positive) -> command (+1 right), saturated and rate limited."""
        lin = -(delta_rad - self.steering_offset_rad) / (self.steering_gain * self.max_steer_rad)
        want = min(1.0, max(-1.0, lin))
        step = min(self.max_step, max(-self.max_step, want - self.command))
        self.command += step
        return self.command

    def command_to_angle(self, command: float) -> float:
        """Command (+1 right) -> the wheel angle it gives (rad, left positive), calibration in."""
        return -command * self.steering_gain * self.max_steer_rad + self.steering_offset_rad

    def torque_to_angle(self, torque: float) -> float:
        """Driver torque -> wheel angle (rad, left positive), before saturation."""
        return self.gain * torque

    def __call__(self, torque: float) -> float:
        """Driver torque -> command."""
        return self.angle_to_command(self.torque_to_angle(torque))

    def reset(self, command: float = 0.0) -> None:
        self.command = command
