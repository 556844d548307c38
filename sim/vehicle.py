"""Simulated AutoRally chassis: dynamic single-track model blending to kinematic at low speed.

Frames: world is local ENU (x east, y north); the body frame is base_link (x forward, y left),
horizontally at the centre of gravity. State: ``x_m, y_m`` (base_link in world), ``yaw_rad``
(CCW from east), ``vx_mps, vy_mps`` (CoG velocity in base_link), ``yaw_rate_rps``, ``steer_rad``
(front wheel angle, left positive).

Model (fixed step, Heun / RK2, default 400 Hz, plain floats for speed):

- lateral: Pacejka magic-formula tyres per axle (sim/tyres.py), loads with longitudinal load
  transfer ``m ax h / L``, friction ellipse for combined slip;
- longitudinal: all-wheel drive (AutoRally is 4WD), motor force ``throttle F_max (1 - v / v_max)``
  falling with speed, negative throttle brakes through the motor, ``frontBrake`` brakes the front
  axle; aerodynamic drag ``c_d v |v|`` and rolling resistance ``c_rr m g``. Resistances and brakes
  use a smooth sign (tanh(v / 5 cm/s)) so that the car stops and stays at rest without reversing;
  the car never reverses (vx >= 0);
- below ``kin_speed_lo_mps`` the kinematic bicycle model holds (``r = vx tan(delta) / L``,
  ``vy = lr r``), above ``kin_speed_hi_mps`` the dynamic one; linear blend in between;
- uneven ground (sim/terrain.py, set by the rig): gravity along the slope ``g sin(pitch)``,
  ``-g sin(roll) cos(pitch)`` adds to the body-x / body-y accelerations (``grade_x``, ``grade_y``;
  held by brake and motor at rest with the throttle off); ``mu_scale`` multiplies the tyres' mu
  (dirt patches) and divides the slip stiffness; both from the tyres' contact plane. The planar
  single-track model stays: the body's height, roll and pitch (on its suspension or rigid on the
  contact plane, sim/terrain.py) do not act back on it (no load transfer from them);
- steering servo: first-order lag ``servo_tau_s`` with a rate limit ``servo_rate_rps``;
  ``delta_cmd = -steering * max_steer`` (AutoRally: steering +1 turns right).

Yaw inertia: not published for AutoRally; 1.2 kg m^2 is the estimate of a 22 kg box of
1.0 x 0.6 m with the mass concentrated towards the middle: m (l^2 + w^2) / 12 = 2.5 kg m^2 for a
uniform slab, about half of it for the real mass distribution (battery, motor and computer box
near the centre).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from twopoint import autorally as ar
from twopoint.autorally import GRAVITY_MPS2, ChassisCommand
from twopoint.sim.tyres import TyreParams, combined_forces_n


@dataclass
class VehicleParams:
    """AutoRally figures (DESIGN.md) and the model's estimated coefficients (SI units)."""

    mass_kg: float = ar.MASS_KG
    yaw_inertia_kgm2: float = 1.2  # estimate, see module docstring
    lf_m: float = ar.LF_M  # CoG to front axle
    lr_m: float = ar.LR_M  # CoG to rear axle
    cog_height_m: float = 0.12
    track_width_m: float = ar.TRACK_WIDTH_M
    wheel_radius_m: float = ar.AXLE_HEIGHT_M  # wheel diameter 0.19 m
    max_steer_deg: float = ar.MAX_STEER_DEG
    servo_rate_rps: float = ar.SERVO_RATE_RPS
    servo_tau_s: float = ar.SERVO_TAU_S
    motor_force_n: float = 90.0  # total drive force at standstill, full throttle
    motor_vmax_mps: float = 20.0  # speed at which the motor force reaches zero
    motor_brake_force_n: float = 60.0  # at throttle -1
    front_brake_force_n: float = 80.0  # at frontBrake 1
    drive_front_fraction: float = 0.5
    drag_coeff_nspm: float = 0.15  # N / (m/s)^2
    rolling_resistance: float = 0.03  # c_rr (dirt)
    slip_stiffness: float = 20.0  # longitudinal force / (load * slip ratio)
    kin_speed_lo_mps: float = 1.0
    kin_speed_hi_mps: float = 2.5
    kin_relax_s: float = 0.05
    dt_s: float = 0.0025  # 400 Hz
    tyre_front: TyreParams = field(default_factory=lambda: TyreParams(B=5.7))
    tyre_rear: TyreParams = field(default_factory=lambda: TyreParams(B=6.4))

    @property
    def wheelbase_m(self) -> float:
        return self.lf_m + self.lr_m


@dataclass
class VehicleState:
    """Ground-truth state at ``t_s`` (see module docstring for frames).

    ``ax_mps2, ay_mps2`` are the CoG acceleration in base_link (not specific force), ``yaw_acc_rps2``
    the yaw acceleration; wheel speeds are the wheels' rim speeds (m/s) incl. longitudinal slip.
    """

    t_s: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    yaw_rate_rps: float = 0.0
    steer_rad: float = 0.0
    ax_mps2: float = 0.0
    ay_mps2: float = 0.0
    yaw_acc_rps2: float = 0.0
    lf_mps: float = 0.0
    rf_mps: float = 0.0
    lb_mps: float = 0.0
    rb_mps: float = 0.0
    # 6-DoF on uneven ground (sim/terrain.py; the flat world's values by default): base_link height,
    # roll and pitch (ZYX Euler, FLU), the body twist, and the IMU's true specific force and rate
    z_m: float = ar.AXLE_HEIGHT_M
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    v_body_mps: tuple[float, float, float] | None = None  # None: (vx, vy, 0)
    w_body_rps: tuple[float, float, float] | None = None  # None: (0, 0, yaw rate)
    imu_truth: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None


def _ssign(v: float) -> float:
    """Smooth sign: tanh(v / 5 cm/s)."""
    return math.tanh(v * 20.0)


class Vehicle:
    """Integrates the chassis model; holds the state as plain floats."""

    def __init__(
        self, params: VehicleParams, x_m: float, y_m: float, yaw_rad: float, vx_mps: float = 0.0
    ):
        self.p = params
        self.t_s = 0.0
        self.s = [x_m, y_m, yaw_rad, max(vx_mps, 0.0), 0.0, 0.0, 0.0]
        self.cmd = ChassisCommand()
        self._ax_prev = 0.0
        # the ground under the car (set by the rig each step; 0 / 1 on flat uniform ground):
        # gravity along body x, y (m/s^2) and the friction factor on the tyres' mu
        self.grade_x = 0.0
        self.grade_y = 0.0
        self.mu_scale = 1.0
        self._k1: tuple[list[float], tuple[float, float, float, float]] | None = None

    # ----- model -------------------------------------------------------------------------------
    def _deriv(
        self, s: list[float], cmd: ChassisCommand
    ) -> tuple[list[float], tuple[float, float, float, float]]:
        p = self.p
        _, _, yaw, vx, vy, r, d = s
        m = p.mass_kg
        L = p.lf_m + p.lr_m
        max_steer = math.radians(p.max_steer_deg)
        steering = min(max(cmd.steering, -1.0), 1.0)
        d_dot = (-steering * max_steer - d) / p.servo_tau_s
        d_dot = min(max(d_dot, -p.servo_rate_rps), p.servo_rate_rps)

        thr = min(max(cmd.throttle, -1.0), 1.0)
        sg = _ssign(vx)
        if thr >= 0.0:
            f_drive = thr * p.motor_force_n * max(0.0, 1.0 - vx / p.motor_vmax_mps)
        else:
            f_drive = thr * p.motor_brake_force_n * sg
        fb = min(max(cmd.front_brake, 0.0), 1.0) * p.front_brake_force_n * sg
        fx_f = p.drive_front_fraction * f_drive - fb
        fx_r = (1.0 - p.drive_front_fraction) * f_drive
        f_res = p.rolling_resistance * m * GRAVITY_MPS2 * sg + p.drag_coeff_nspm * vx * abs(vx)
        gx, gy = self.grade_x, self.grade_y
        if gx != 0.0 and thr <= 0.0 and vx < 0.05:
            gx = 0.0  # at rest with the throttle off, the brake / motor holds the car on a slope

        transfer = m * self._ax_prev * p.cog_height_m / L
        fz_f = max(m * GRAVITY_MPS2 * p.lr_m / L - transfer, 0.1 * m * GRAVITY_MPS2)
        fz_r = max(m * GRAVITY_MPS2 * p.lf_m / L + transfer, 0.1 * m * GRAVITY_MPS2)

        cos_d = math.cos(d)
        sin_d = math.sin(d)
        w = (vx - p.kin_speed_lo_mps) / (p.kin_speed_hi_mps - p.kin_speed_lo_mps)
        w = min(max(w, 0.0), 1.0)

        # kinematic bicycle (no tyre slip), relaxed onto its manifold
        vx_dot_k = (fx_f * cos_d + fx_r - f_res) / m
        if gx != 0.0:
            vx_dot_k += gx
        tan_d = sin_d / cos_d
        r_k = vx * tan_d / L
        r_dot_k = (vx_dot_k * tan_d + vx * d_dot / (cos_d * cos_d)) / L
        vx_dot = vx_dot_k
        r_dot = r_dot_k + (r_k - r) / p.kin_relax_s
        vy_dot = p.lr_m * r_dot_k + (p.lr_m * r_k - vy) / p.kin_relax_s
        if w > 0.0:
            vxs = max(vx, 0.5)
            alpha_f = d - math.atan2(vy + p.lf_m * r, vxs)
            alpha_r = -math.atan2(vy - p.lr_m * r, vxs)
            ms = self.mu_scale
            fxf, fyf = combined_forces_n(fx_f, alpha_f, fz_f, p.tyre_front, ms)
            fxr, fyr = combined_forces_n(fx_r, alpha_r, fz_r, p.tyre_rear, ms)
            fy_front = fxf * sin_d + fyf * cos_d
            vx_dot_d = (fxf * cos_d - fyf * sin_d + fxr - f_res) / m + r * vy
            vy_dot_d = (fy_front + fyr) / m - r * vx
            r_dot_d = (p.lf_m * fy_front - p.lr_m * fyr) / p.yaw_inertia_kgm2
            if gx != 0.0 or gy != 0.0:
                vx_dot_d += gx
                vy_dot_d += gy
            vx_dot = w * vx_dot_d + (1.0 - w) * vx_dot
            vy_dot = w * vy_dot_d + (1.0 - w) * vy_dot
            r_dot = w * r_dot_d + (1.0 - w) * r_dot
        if vx <= 0.0 and vx_dot < 0.0:
            vx_dot = 0.0
        cy = math.cos(yaw)
        sy = math.sin(yaw)
        return (
            [vx * cy - vy * sy, vx * sy + vy * cy, r, vx_dot, vy_dot, r_dot, d_dot],
            (fx_f, fx_r, fz_f, fz_r),
        )

    def derivative(self) -> tuple[list[float], tuple[float, float, float, float]]:
        """State derivative at the current state and command (cached until the next step)."""
        if self._k1 is None:
            self._k1 = self._deriv(self.s, self.cmd)
        return self._k1

    def set_command(self, cmd: ChassisCommand) -> None:
        self.cmd = cmd
        self._k1 = None

    def set_ground(self, grade_x: float, grade_y: float, mu_scale: float) -> None:
        """The ground under the car (held over the next step): gravity along body x, y
        (m/s^2) and the factor on the tyres' mu."""
        self.grade_x, self.grade_y, self.mu_scale = grade_x, grade_y, mu_scale
        self._k1 = None

    def step(self, dt_s: float) -> None:
        """One Heun (RK2) step of ``dt_s`` under the current command."""
        s = self.s
        k1, _ = self.derivative()
        s1 = [a + dt_s * b for a, b in zip(s, k1, strict=True)]
        if s1[3] < 0.0:
            s1[3] = 0.0
        k2, _ = self._deriv(s1, self.cmd)
        h = 0.5 * dt_s
        new = [a + h * (b + c) for a, b, c in zip(s, k1, k2, strict=True)]
        if new[3] < 0.0:
            new[3] = 0.0
        new[2] = math.atan2(math.sin(new[2]), math.cos(new[2]))
        for i in (3, 4, 5, 6):  # settle exponential decays to exact zeros (no denormals at rest)
            if abs(new[i]) < 1e-12:
                new[i] = 0.0
        # CoG acceleration along body x for the load transfer of the next step
        self._ax_prev = 0.5 * (k1[3] + k2[3]) - new[5] * new[4]
        self.s = new
        self.t_s += dt_s
        self._k1 = None

    # ----- outputs -----------------------------------------------------------------------------
    def accel_body(self) -> tuple[float, float, float]:
        """CoG acceleration in base_link (ax, ay, m/s^2) and yaw acceleration (rad/s^2) now."""
        k1, _ = self.derivative()
        _, _, _, vx, vy, r, _ = self.s
        return k1[3] - r * vy, k1[4] + r * vx, k1[5]

    def wheel_speeds(self) -> tuple[float, float, float, float]:
        """Rim speeds (m/s) of the lf, rf, lb, rb wheels from contact-point kinematics and slip."""
        p = self.p
        _, aux = self.derivative()
        fx_f, fx_r, fz_f, fz_r = aux
        _, _, _, vx, vy, r, d = self.s
        half = 0.5 * p.track_width_m
        ks = p.slip_stiffness * self.mu_scale  # less grip, more slip for the same force
        kf = min(max(fx_f / (ks * fz_f), -0.3), 0.3)
        kr = min(max(fx_r / (ks * fz_r), -0.3), 0.3)
        cos_d = math.cos(d)
        sin_d = math.sin(d)
        vyf = vy + r * p.lf_m
        lf = ((vx - r * half) * cos_d + vyf * sin_d) * (1.0 + kf)
        rf = ((vx + r * half) * cos_d + vyf * sin_d) * (1.0 + kf)
        lb = (vx - r * half) * (1.0 + kr)
        rb = (vx + r * half) * (1.0 + kr)
        return lf, rf, lb, rb

    @property
    def state(self) -> VehicleState:
        x, y, yaw, vx, vy, r, d = self.s
        ax, ay, racc = self.accel_body()
        lf, rf, lb, rb = self.wheel_speeds()
        return VehicleState(self.t_s, x, y, yaw, vx, vy, r, d, ax, ay, racc, lf, rf, lb, rb)
