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

Understeer. The derivation assumes the kinematic angle; the simulated chassis (linear single
track with the magic formula's cornering stiffness ``mu D C B Fz`` per axle, :func:`yaw_response`)
needs ``delta = (L/R)(1 + K_us v^2)``, 4.6 % more at 4 m/s. With ``understeer`` (default) G is
multiplied by that factor at the target speed, so the steady state is again on the centerline.

Stability (why no extra scale is needed any more). With the angles linearised about a curve,
``theta(l) ~ l k/2 - e/l - psi``, a factor ``s`` on G leaves a steady offset
``e = 2.5 (s - 1)/s * k`` m at curvature k, so G must not be scaled down. The lead-lag gives
theta_near a high-frequency gain ``K_c T_L/T_I = 156``; what the loop can afford on top of the
model's own T_P and T_N is set by the machine's lag, which is removed where it is avoidable:

- discretisation: the loop runs the model with ``discretization=foh`` (triangle hold): the angles are
  samples of a continuously changing pose, and the zero-order hold treats them as steps, which is
  half a period (12.5 ms) of extra delay; FOH removes it (the model's own ZOH default is kept for
  held inputs);
- the servo's 40 ms lag: :class:`ServoPrecomp` inverts the servo model (deadbeat to the next tick);
- the actuation delay, the hold and the chassis's yaw lag (38 ms at 4 m/s, tyres and yaw inertia,
  from :func:`yaw_response`): the pose is predicted past its stamp through the commanded steering
  (control/loop.py, :class:`~twopoint.control.loop.PoseSource`).

Measured in the simulator (online pose, surveyed centerline, seed 0, tight_peanut, 4 m/s), with all
three the loop holds without a limit cycle up to a factor ~1.4 on G and cycles at 1.6 (gain margin
about 3 dB at s = 1), against 0.85-0.9 before (zero-order hold, constant-rate prediction, no servo
compensation: G had to be scaled to 0.85, whose offset was most of the error on tight_peanut).
``gain_scale`` (default 1) is kept only as a knob for such margin scans.

The command is then ``steering = -delta / max_steer``, clipped to [-1, 1] and rate limited to what
the servo can do (8 rad/s of wheel angle on AutoRally), so the command never asks for more than the
car can give.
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
    servo_precomp: bool = True  # invert the servo lag (TPVDCM): wheel at delta by the next tick
    understeer: bool = True  # scale G by the chassis's 1 + K_us v^2 at the target speed
    predict_through_steering: bool = True  # latency compensation: yaw rate from the wheel model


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
        self,
        tau_s: float,
        dt_s: float,
        actuation_delay_s: float,
        rate_rps: float,
        substeps: int = 20,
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
