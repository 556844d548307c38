"""From the driver model's torque to an AutoRally steering command.

The TPVDCM outputs a steering-wheel torque ``T`` in its own units; on the car it has to become a
command in [-1, 1] (+1 turns RIGHT). We map ``T`` to a front-wheel angle ``delta = G T`` (rad,
left positive) and choose ``G`` so that the model, in the steady state of a circle of radius ``R``
driven exactly on the centerline, commands the kinematic (Ackermann) angle of that circle.

Derivation. On a circle of radius R, with the car on it and heading along the tangent, the point
``l`` ahead on the heading axis lies at ``sqrt(R^2 + l^2)`` from the centre; its nearest
centerline point is radially inward, at the arc angle ``phi = atan(l/R)`` from the car. The chord to
it makes the inscribed angle ``phi/2`` with the tangent, so ``theta(l) = atan(l/R)/2``. In the
steady state every lag and the delay are at their DC gain, the lead-lag's is ``K_c``, hence
``T_ss = K_a atan(l_f/R)/2 + K_c atan(l_n/R)/2``. The kinematic angle is ``atan(L/R)``, so

    G(R) = atan(L/R) / (K_a atan(l_f/R)/2 + K_c atan(l_n/R)/2)

and, for gentle curves (R -> inf), ``G = 2 L / (K_a l_f + K_c l_n)`` (0.0114 rad per unit torque for
L = 0.57 m and Table I). ``gain_radius_m`` picks R (0 for that limit).

Stability margin. That G is consistent at DC but, on this car at 4 m/s, too high for the loop: the
lead-lag gives theta_near a high-frequency gain K_c T_L/T_I = 156, and with T_P, T_N, the servo lag
(0.04 s) and the 40 Hz hold, the linearised loop (kinematic bicycle, heading and lateral error fed
back through both angles) has a gain margin of -2 dB; in the simulator it is a full-lock limit
cycle at about 1.4 Hz. Two things bring it back: the drive loop compensates the machine's latency
(actuation, hold, servo: the pose is predicted 0.0575 s past its stamp, control/loop.py), and
``gain_scale`` (default 0.85) multiplies the derived G: the largest factor, in steps of 0.05, at
which the simulated car drives paper_oval and the tighter tight_peanut without a sustained
oscillation (online pose; also with angle noise and dropped frames); at 0.9 it is a limit cycle;
without the latency compensation the factor has to be 0.55. The price is a steady outward offset in
curves: with the angles ``theta(l) ~ l k/2 - e/l`` the steady state is ``G (50 k - 20 e) = L k``,
i.e. ``e = 2.5 (s - 1)/s * k`` metres for scale s at curvature k (about -0.09 m at R = 5 m for
s = 0.85). The command is then
``steering = -delta / max_steer``, clipped to [-1, 1] and rate limited to what the servo can do
(8 rad/s of wheel angle on AutoRally), so the command never asks for more than the car can give.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twopoint.errors import TwopointError
from twopoint.sim.vehicle import VehicleParams


@dataclass
class SteeringMapConfig:
    """Torque -> command mapping (SI units; AutoRally figures as defaults)."""

    wheelbase_m: float = 0.57
    max_steer_deg: float = 21.0
    servo_rate_rps: float = 8.0  # wheel-angle rate the command may ask for; 0 disables the limit
    gain_radius_m: float = 0.0  # R of the derivation; 0 = small-curvature limit
    gain_rad_per_torque: float = 0.0  # explicit G; 0 = derive it
    gain_scale: float = 1.0  # extra factor on the derived G (1: the derivation as it stands)
    servo_precomp: bool = True  # command the servo model so the wheel reaches delta by the next tick
    understeer: bool = True  # scale G by the chassis's 1 + K_us v^2 at the target speed
    predict_through_steering: bool = False  # latency compensation: yaw rate from the wheel model
    chassis_lag: bool = True  # the latency compensation includes the chassis's yaw lag


@dataclass(frozen=True)
class YawResponse:
    """Linear single-track yaw response of the chassis at one speed (small angles)."""

    understeer_factor: float  # (v/L) / (r_ss/delta) = 1 + K_us v^2: extra wheel angle per curvature
    lag_s: float  # low-frequency phase lag of r/delta as a time (tyre and yaw dynamics), s


def yaw_response(vehicle: VehicleParams, speed_mps: float) -> YawResponse:
    """The chassis's yaw-rate response to the wheel angle, linearised about straight running.

    Cornering stiffness per axle is the magic formula's slope ``mu D C B Fz`` (sim/tyres.py) with the
    static loads; the lateral/yaw state (vy, r) obeys the usual linear bicycle. The steady gain
    against the kinematic ``v/L`` gives the understeer factor; the phase of ``r/delta`` at 0.5 Hz,
    divided by the frequency, the lag (nearly constant below 2 Hz: 37-38 ms at 4 m/s).
    """
    p, v = vehicle, max(speed_mps, 0.5)
    L = p.lf_m + p.lr_m
    g = 9.80665 * p.mass_kg / L
    tf, tr = p.tyre_front, p.tyre_rear
    cf = tf.mu * tf.D * tf.C * tf.B * g * p.lr_m
    cr = tr.mu * tr.D * tr.C * tr.B * g * p.lf_m
    m, iz, a, b = p.mass_kg, p.yaw_inertia_kgm2, p.lf_m, p.lr_m
    A = np.array(
        [
            [-(cf + cr) / (m * v), -(a * cf - b * cr) / (m * v) - v],
            [-(a * cf - b * cr) / (iz * v), -(a * a * cf + b * b * cr) / (iz * v)],
        ]
    )
    B = np.array([cf / m, a * cf / iz])
    r_ss = float(-np.linalg.solve(A, B)[1])
    w = 2.0 * math.pi * 0.5
    r_w = np.linalg.solve(1j * w * np.eye(2) - A, B)[1]
    return YawResponse((v / L) / r_ss, float(-np.angle(r_w) / w))


class ServoPrecomp:
    """Inverse of the steering servo: the command that brings the modelled wheel to ``delta``.

    The servo is a first-order lag ``tau_s`` with a rate limit (sim/vehicle.py, AutoRally's figures);
    a command issued at a tick acts ``actuation_delay_s`` later and holds for the rest of the period
    ``dt_s`` (the previous command holds until then). Without compensation the wheel follows the
    driver's angle with a lag ``tau_s`` on top of the hold - phase the TPVDCM loop does not have to
    lose. This keeps a model of the wheel angle (run with the commands really sent) and returns the
    angle to command now so that, in the linear range, the modelled wheel is at ``delta`` at the next
    tick (deadbeat)::

        d_a = c_prev + (d - c_prev) e^(-t_a/tau)          (wheel when the new command arrives)
        u   = (delta - d_a e^(-(dt - t_a)/tau)) / (1 - e^(-(dt - t_a)/tau))

    The saturation and rate limit of :class:`SteeringMap` still apply to ``u``; :meth:`sent` feeds
    the model the command actually sent, so the model does not wind up at full lock.
    """

    def __init__(
        self, tau_s: float, dt_s: float, actuation_delay_s: float, rate_rps: float, substeps: int = 20
    ) -> None:
        if not (tau_s > 0.0 and dt_s > actuation_delay_s >= 0.0):
            raise TwopointError(f"servo precompensation: tau_s={tau_s}, dt_s={dt_s} out of range")
        self.tau_s, self.dt_s, self.t_a = tau_s, dt_s, actuation_delay_s
        self.rate = rate_rps if rate_rps > 0.0 else math.inf
        self.n = substeps
        self.wheel_rad = 0.0  # modelled wheel angle at the current tick
        self.prev_rad = 0.0  # wheel angle the previous command asked for

    def wheel_at_command(self) -> float:
        """Modelled wheel angle when the command issued now takes effect (rad)."""
        a = math.exp(-self.t_a / self.tau_s)
        return self.prev_rad + (self.wheel_rad - self.prev_rad) * a

    def angle(self, delta_rad: float) -> float:
        """The wheel angle to command now (before saturation) for ``delta_rad`` at the next tick."""
        a = math.exp(-self.t_a / self.tau_s)
        d_a = self.prev_rad + (self.wheel_rad - self.prev_rad) * a
        b = math.exp(-(self.dt_s - self.t_a) / self.tau_s)
        return (delta_rad - d_a * b) / (1.0 - b)

    def _run(self, d: float, target: float, t_s: float) -> float:
        h = t_s / self.n
        for _ in range(self.n):  # the servo ODE of sim/vehicle.py, rate limit included
            d += h * min(max((target - d) / self.tau_s, -self.rate), self.rate)
        return d

    def sent(self, commanded_rad: float) -> None:
        """Advance the wheel model over one period with the angle actually commanded."""
        d = self._run(self.wheel_rad, self.prev_rad, self.t_a)
        self.wheel_rad = self._run(d, commanded_rad, self.dt_s - self.t_a)
        self.prev_rad = commanded_rad


def steering_gain_rad(
    wheelbase_m: float,
    near_m: float,
    far_m: float,
    K_a: float,
    K_c: float,
    radius_m: float = 0.0,
) -> float:
    """The torque-to-wheel-angle gain G (rad per unit torque) of the module docstring."""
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
    """Stateful torque -> AutoRally steering command (saturated, rate limited)."""

    def __init__(self, cfg: SteeringMapConfig, gain_rad_per_torque: float, dt_s: float) -> None:
        if cfg.max_steer_deg <= 0.0:
            raise TwopointError(f"max_steer_deg={cfg.max_steer_deg}: must be positive")
        self.cfg = cfg
        self.gain = gain_rad_per_torque
        self.max_steer_rad = math.radians(cfg.max_steer_deg)
        rate = cfg.servo_rate_rps / self.max_steer_rad * dt_s  # command units per step
        self.max_step = rate if cfg.servo_rate_rps > 0.0 else math.inf
        self.command = 0.0

    def angle_to_command(self, delta_rad: float) -> float:
        """Wheel angle (left positive) -> command (+1 right), saturated and rate limited."""
        want = min(1.0, max(-1.0, -delta_rad / self.max_steer_rad))
        step = min(self.max_step, max(-self.max_step, want - self.command))
        self.command += step
        return self.command

    def torque_to_angle(self, torque: float) -> float:
        """Driver torque -> wheel angle (rad, left positive), before saturation."""
        return self.gain * torque

    def __call__(self, torque: float) -> float:
        """Driver torque -> command."""
        return self.angle_to_command(self.torque_to_angle(torque))

    def reset(self, command: float = 0.0) -> None:
        self.command = command
