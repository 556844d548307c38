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

from twopoint.errors import TwopointError


@dataclass
class SteeringMapConfig:
    """Torque -> command mapping (SI units; AutoRally figures as defaults)."""

    wheelbase_m: float = 0.57
    max_steer_deg: float = 21.0
    servo_rate_rps: float = 8.0  # wheel-angle rate the command may ask for; 0 disables the limit
    gain_radius_m: float = 0.0  # R of the derivation; 0 = small-curvature limit
    gain_rad_per_torque: float = 0.0  # explicit G; 0 = derive it
    gain_scale: float = 0.85  # stability margin applied to the derived G (see module docstring)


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
