"""The ground of the field world: a seeded height field and dirt patches of varying friction.

Height ``h(x, y)`` (m, world ENU) is a sum of random plane waves (Fourier modes): the undulation
(``TerrainConfig.undulation_m`` std, wavelengths 0.6-1.6 x ``undulation_wavelength_m``) plus ruts and
bumps (``bump_m`` amplitude, i.e. std ``bump_m / sqrt 2``, around ``bump_wavelength_m``), each mode with a random direction and phase.
Friction is ``mu * k(x, y)`` with ``k = 1 + friction_variation * n(x, y)`` (``n`` a unit-std field of
the same kind, half-wavelengths around ``patch_length_m``; k clipped to [0.3, 1.7]).

The tyres follow the ground; their contact plane (:meth:`Ground.attitude`,
:meth:`Ground.contact_plane` with its rates) has the pitch of the front vs rear axle heights over
the wheelbase, the roll of left vs right wheels over the track width, and base_link
``AXLE_HEIGHT_M`` above it (along its normal) at the centre of gravity. The body either follows
that plane rigidly (quasi-static; ``TerrainConfig.suspension_*_hz`` 0) or rides on a suspension
(:class:`Suspension`: heave, roll and pitch each a mass-spring-damper excited by the contact
plane, integrated exactly per vehicle step). :func:`body_kinematics` gives the 6-DoF pose, the
body twist and the IMU's true specific force and angular rate from a planar state and the body's
states by central differences along the car's local path (second-order expansions). The chassis'
gravity along the slope comes from the contact plane (the tyres' forces lie in it), not the body.

Everything is plain NumPy on a few points, vectorised over the modes: evaluated at 400 Hz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twopoint.autorally import AXLE_HEIGHT_M, GRAVITY_MPS2
from twopoint.sim.vehicle import VehicleParams

N_UNDULATION = 16
N_BUMP = 32
N_PATCH = 24
KIN_DELTA_S = 1e-3  # half-width of the central differences of body_kinematics


def _modes(
    rng: np.random.Generator, sigma: float, wavelength_m: float, n: int, spread: tuple[float, float]
) -> tuple[np.ndarray, ...]:
    """Wave vectors (kx, ky), phases and amplitudes of ``n`` modes of total std ``sigma``."""
    lo, hi = spread
    wl = wavelength_m * np.exp(rng.uniform(math.log(lo), math.log(hi), n))
    ang = rng.uniform(0.0, 2.0 * math.pi, n)
    ph = rng.uniform(0.0, 2.0 * math.pi, n)
    k = 2.0 * math.pi / wl
    amp = np.full(n, sigma * math.sqrt(2.0 / n))
    return k * np.cos(ang), k * np.sin(ang), ph, amp


class _Field:
    """Sum of plane waves: ``f(x, y) = sum_i a_i cos(kx_i x + ky_i y + phi_i)``."""

    def __init__(self, parts: list[tuple[np.ndarray, ...]]) -> None:
        if parts:
            self.kx, self.ky, self.ph, self.amp = (
                np.concatenate(c) for c in zip(*parts, strict=True)
            )
        else:
            self.kx = self.ky = self.ph = self.amp = np.zeros(0)

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        arg = np.multiply.outer(x, self.kx)
        arg += np.multiply.outer(y, self.ky)
        arg += self.ph
        return np.cos(arg, out=arg) @ self.amp  # type: ignore[no-any-return]

    def value_rate(
        self, x: np.ndarray, y: np.ndarray, vx: np.ndarray, vy: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``f`` at points (x, y) moving with velocities (vx, vy), and its time derivative."""
        arg = np.multiply.outer(x, self.kx)
        arg += np.multiply.outer(y, self.ky)
        arg += self.ph
        rate = np.multiply.outer(vx, self.kx)
        rate += np.multiply.outer(vy, self.ky)
        rate *= np.sin(arg)
        return np.cos(arg, out=arg) @ self.amp, -(rate @ self.amp)


@dataclass
class Attitude:
    """base_link height (m, world) and the body's roll, pitch (rad, ZYX Euler, FLU body)."""

    z_m: float
    roll_rad: float
    pitch_rad: float


class Ground:
    """Height field and friction field of one run (see module docstring)."""

    def __init__(
        self,
        terrain: object,
        surface: object,
        rng: np.random.Generator,
        car: VehicleParams,
    ) -> None:
        """``terrain``, ``surface``: TerrainConfig, SurfaceConfig; ``car``: the VehicleParams whose
        wheel contacts (lf_m, lr_m, track_width_m) carry the body. One Ground per run, shared by
        its cars, drawn from ``rng``."""
        lf_m = float(car.lf_m)
        lr_m = float(car.lr_m)
        track_width_m = float(car.track_width_m)
        g_h, g_mu = rng.spawn(2)
        parts = []
        und = float(getattr(terrain, "undulation_m", 0.0))
        bump = float(getattr(terrain, "bump_m", 0.0))
        if und > 0:
            wl = float(getattr(terrain, "undulation_wavelength_m", 8.0))
            parts.append(_modes(g_h, und, wl, N_UNDULATION, (0.6, 1.6)))
        if bump > 0:
            wl = float(getattr(terrain, "bump_wavelength_m", 0.8))
            parts.append(_modes(g_h, bump / math.sqrt(2.0), wl, N_BUMP, (0.6, 1.6)))
        self.height = _Field(parts)
        self.friction_variation = float(getattr(surface, "friction_variation", 0.0))
        patch = float(getattr(surface, "patch_length_m", 6.0))
        self.friction = _Field(
            [_modes(g_mu, 1.0, 2.0 * patch, N_PATCH, (0.6, 1.6))]
            if self.friction_variation > 0
            else []
        )
        self.lf, self.lr, self.half_w = lf_m, lr_m, 0.5 * track_width_m
        self.wheelbase = lf_m + lr_m
        # contact points in base_link (lf, rf, lb, rb), horizontal
        self._bx = np.array([lf_m, lf_m, -lr_m, -lr_m])
        self._by = np.array([self.half_w, -self.half_w, self.half_w, -self.half_w])
        self.contacts = [(float(a), float(b)) for a, b in zip(self._bx, self._by, strict=True)]
        # the body's suspension (Hz per mode heave, roll, pitch; 0: the body follows the ground)
        hz = tuple(
            float(getattr(terrain, f"suspension_{m}_hz", 0.0)) for m in ("heave", "roll", "pitch")
        )
        if any(f > 0 for f in hz) and not all(f > 0 for f in hz):
            raise ValueError(f"terrain.suspension_*_hz: all positive or all 0 (rigid), got {hz}")
        self.suspension_hz = hz
        self.suspension_damping = float(getattr(terrain, "suspension_damping", 0.6))

    @property
    def flat(self) -> bool:
        return len(self.height.amp) == 0

    @property
    def trivial(self) -> bool:
        """Flat ground of uniform friction: the ideal world (the rig then keeps its planar path)."""
        return self.flat and self.uniform_friction

    @property
    def suspended(self) -> bool:
        """Uneven ground under a sprung body (:class:`Suspension`); else the body follows the
        ground rigidly (quasi-static contact plane)."""
        return not self.flat and self.suspension_hz[0] > 0

    @property
    def uniform_friction(self) -> bool:
        return self.friction_variation <= 0

    def mu_scale(self, x_m: float, y_m: float) -> float:
        """Friction factor on the tyres' mu at (x, y)."""
        if self.uniform_friction:
            return 1.0
        n = float(self.friction(np.array(x_m), np.array(y_m)))
        return min(max(1.0 + self.friction_variation * n, 0.3), 1.7)

    def attitudes(
        self, x: np.ndarray, y: np.ndarray, yaw: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """base_link z, roll, pitch of poses (x, y, yaw) (arrays of one shape (N,))."""
        c, s = np.cos(yaw), np.sin(yaw)
        px = x[:, None] + c[:, None] * self._bx - s[:, None] * self._by
        py = y[:, None] + s[:, None] * self._bx + c[:, None] * self._by
        h = self.height(px, py)  # (N, 4): lf, rf, lb, rb
        hf = 0.5 * (h[:, 0] + h[:, 1])
        hr = 0.5 * (h[:, 2] + h[:, 3])
        hl = 0.5 * (h[:, 0] + h[:, 2])
        hrt = 0.5 * (h[:, 1] + h[:, 3])
        pitch = np.arctan2(hr - hf, self.wheelbase)  # nose down positive
        roll = np.arctan2(hl - hrt, 2.0 * self.half_w)  # left side up positive
        h_cog = hr + (hf - hr) * (self.lr / self.wheelbase)
        z = h_cog + AXLE_HEIGHT_M * np.cos(roll) * np.cos(pitch)
        return z, roll, pitch

    def attitude4(self, h: list[float]) -> tuple[float, float, float]:
        """z, roll, pitch from the four contact heights (lf, rf, lb, rb); as :meth:`attitudes`."""
        hf = 0.5 * (h[0] + h[1])
        hr = 0.5 * (h[2] + h[3])
        pitch = math.atan2(hr - hf, self.wheelbase)
        roll = math.atan2(0.5 * (h[0] + h[2]) - 0.5 * (h[1] + h[3]), 2.0 * self.half_w)
        h_cog = hr + (hf - hr) * (self.lr / self.wheelbase)
        return h_cog + AXLE_HEIGHT_M * math.cos(roll) * math.cos(pitch), roll, pitch

    def attitude(self, x_m: float, y_m: float, yaw_rad: float) -> Attitude:
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        px = [x_m + c * bx - s * by for bx, by in self.contacts]
        py = [y_m + s * bx + c * by for bx, by in self.contacts]
        z, roll, pitch = self.attitude4(self.height(np.array(px), np.array(py)).tolist())
        return Attitude(z, roll, pitch)

    def contact_plane(
        self, x_m: float, y_m: float, yaw_rad: float, vx_w: float, vy_w: float, yaw_rate: float
    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(z, roll, pitch) of the contact plane under the planar pose (as :meth:`attitude`) and
        their time derivatives as base_link moves with world velocity (vx_w, vy_w) and yaw rate."""
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        px, py, pvx, pvy = [], [], [], []
        for bx, by in self.contacts:
            ox, oy = c * bx - s * by, s * bx + c * by
            px.append(x_m + ox)
            py.append(y_m + oy)
            pvx.append(vx_w - yaw_rate * oy)
            pvy.append(vy_w + yaw_rate * ox)
        h_a, hd_a = self.height.value_rate(np.array(px), np.array(py), np.array(pvx), np.array(pvy))
        h, hd = h_a.tolist(), hd_a.tolist()
        L, W = self.wheelbase, 2.0 * self.half_w
        dp = 0.5 * (h[2] + h[3] - h[0] - h[1])  # rear minus front
        dr = 0.5 * (h[0] + h[2] - h[1] - h[3])  # left minus right
        dp_d = 0.5 * (hd[2] + hd[3] - hd[0] - hd[1])
        dr_d = 0.5 * (hd[0] + hd[2] - hd[1] - hd[3])
        pitch, roll = math.atan2(dp, L), math.atan2(dr, W)
        pitch_d = L * dp_d / (L * L + dp * dp)
        roll_d = W * dr_d / (W * W + dr * dr)
        f = self.lr / self.wheelbase
        hr, hf = 0.5 * (h[2] + h[3]), 0.5 * (h[0] + h[1])
        hr_d, hf_d = 0.5 * (hd[2] + hd[3]), 0.5 * (hd[0] + hd[1])
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        z = hr + (hf - hr) * f + AXLE_HEIGHT_M * cr * cp
        z_d = hr_d + (hf_d - hr_d) * f - AXLE_HEIGHT_M * (sr * cp * roll_d + cr * sp * pitch_d)
        return (z, roll, pitch), (z_d, roll_d, pitch_d)

    def gravity_body(self, roll_rad: float, pitch_rad: float) -> tuple[float, float]:
        """Gravity's acceleration along body x and y (m/s^2) at this roll and pitch."""
        return (
            GRAVITY_MPS2 * math.sin(pitch_rad),
            -GRAVITY_MPS2 * math.sin(roll_rad) * math.cos(pitch_rad),
        )


class Suspension:
    """The body's heave, roll and pitch on springs and dampers over the ground's contact plane.

    Per mode (``q`` = base_link z, roll, pitch; ``u`` = the same of the contact plane,
    :meth:`Ground.contact_plane`), a mass-spring-damper excited through its base:
    ``q'' = wn^2 (u - q) + 2 zeta wn (u' - q')`` (spring and damper between the body and the
    tyres' contact plane; the tyres follow the ground). Integrated exactly per vehicle step for an
    input that is the cubic Hermite interpolant of ``(u, u')`` at the step's ends: the error
    ``e = q - u`` obeys ``e'' + 2 zeta wn e' + wn^2 e = -u''`` with ``u''`` linear over the step,
    whose transition matrix (4x4 matrix exponential) is computed once. The body's acceleration
    ``q''`` at a step time follows from the states (no differencing): the IMU's truth.
    One per car (the ground is shared).
    """

    def __init__(self, ground: Ground, dt_s: float) -> None:
        from scipy.linalg import expm

        zeta = ground.suspension_damping
        self.dt = dt_s
        self.k: list[float] = []  # wn^2
        self.c: list[float] = []  # 2 zeta wn
        self.phi: list[tuple[float, ...]] = []  # (e, e') <- (e0, e0', f0, f1) per mode
        for hz in ground.suspension_hz:
            wn = 2.0 * math.pi * hz
            k, c = wn * wn, 2.0 * zeta * wn
            M = np.array(
                [[0.0, 1.0, 0.0, 0.0], [-k, -c, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0] * 4]
            )
            E = expm(M * dt_s)[:2]
            self.k.append(k)
            self.c.append(c)
            self.phi.append(tuple(float(v) for v in E.ravel()))
        self.q = [0.0, 0.0, 0.0]
        self.qd = [0.0, 0.0, 0.0]
        self.u = [0.0, 0.0, 0.0]
        self.ud = [0.0, 0.0, 0.0]

    def reset(self, u: tuple[float, float, float], ud: tuple[float, float, float]) -> None:
        """At equilibrium on the contact plane ``u`` moving at ``ud`` (the start of a run)."""
        self.q, self.qd = list(u), list(ud)
        self.u, self.ud = list(u), list(ud)

    def advance(self, u1: tuple[float, float, float], ud1: tuple[float, float, float]) -> None:
        """One step of ``dt`` to the contact plane ``u1`` moving at ``ud1`` (after the step)."""
        h = self.dt
        for i in range(3):
            u0, v0, v1 = self.u[i], self.ud[i], ud1[i]
            du = (u1[i] - u0) / h
            a2 = (3.0 * du - 2.0 * v0 - v1) / h
            a3 = (v0 + v1 - 2.0 * du) / (h * h)
            e, ed, f0, f1 = self.q[i] - u0, self.qd[i] - v0, -2.0 * a2, -6.0 * a3
            P = self.phi[i]
            self.q[i] = u1[i] + P[0] * e + P[1] * ed + P[2] * f0 + P[3] * f1
            self.qd[i] = v1 + P[4] * e + P[5] * ed + P[6] * f0 + P[7] * f1
        self.u, self.ud = list(u1), list(ud1)

    def states(self) -> tuple[tuple[float, float, float], ...]:
        """(q, q', q'') of heave z, roll, pitch now."""
        out = []
        for i in range(3):
            q, qd = self.q[i], self.qd[i]
            qdd = self.k[i] * (self.u[i] - q) + self.c[i] * (self.ud[i] - qd)
            out.append((q, qd, qdd))
        return tuple(out)


def rotation_rpy(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """world_R_base (..., 3, 3) of ZYX Euler angles (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    R = np.empty(np.shape(roll) + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def quat_rpy(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of ZYX Euler angles."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


@dataclass
class BodyKinematics:
    """6-DoF truth at one instant: pose, body twist, and the IMU's true measurements."""

    z_m: float
    roll_rad: float
    pitch_rad: float
    v_body_mps: tuple[float, float, float]
    w_body_rps: tuple[float, float, float]
    imu_specific_force: tuple[float, float, float]  # at the IMU mount, base_link axes
    imu_rate: tuple[float, float, float]


def rotation_rpy_flat(roll: float, pitch: float, yaw: float) -> tuple[float, ...]:
    """world_R_base row-major (9 floats) of ZYX Euler angles."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    )


def _rt(R: tuple[float, ...], v: tuple[float, float, float]) -> tuple[float, float, float]:
    """R^T v."""
    return (
        R[0] * v[0] + R[3] * v[1] + R[6] * v[2],
        R[1] * v[0] + R[4] * v[1] + R[7] * v[2],
        R[2] * v[0] + R[5] * v[1] + R[8] * v[2],
    )


def body_kinematics(
    ground: Ground,
    x_m: float,
    y_m: float,
    yaw_rad: float,
    vel_world: tuple[float, float],
    acc_world: tuple[float, float],
    yaw_rate: float,
    yaw_acc: float,
    imu_mount_m: tuple[float, float, float] | list[float],
    delta_s: float = KIN_DELTA_S,
    body: tuple[tuple[float, float, float], ...] | None = None,
) -> BodyKinematics:
    """6-DoF kinematics of a car whose planar state moves with the given velocity/acceleration.

    The planar path is expanded to second order over ``t +- delta_s``; the body follows the ground
    (:meth:`Ground.attitudes`) or, with ``body`` (``(q, q', q'')`` of z, roll, pitch: the
    :class:`Suspension`'s states), its own heave, roll and pitch, expanded to second order too.
    Specific force at the IMU: ``R^T (a_imu - g)``, ``a_imu`` the second central difference of the
    mount's world position (lever-arm terms included); angular rate: ``vee(R^T dR/dt)`` by central
    difference. Plain floats; one height evaluation (12 points) without ``body``, none with it.
    """
    d = delta_s
    ts = (-d, 0.0, d)
    dxs = [vel_world[0] * t + 0.5 * acc_world[0] * t * t for t in ts]
    dys = [vel_world[1] * t + 0.5 * acc_world[1] * t * t for t in ts]
    yaws = [yaw_rad + yaw_rate * t + 0.5 * yaw_acc * t * t for t in ts]
    if body is not None:
        att = [tuple(q + qd * t + 0.5 * qdd * t * t for q, qd, qdd in body) for t in ts]
    else:
        px: list[float] = []
        py: list[float] = []
        for dx, dy, yaw in zip(dxs, dys, yaws, strict=True):
            c, s = math.cos(yaw), math.sin(yaw)
            for bx, by in ground.contacts:
                px.append(x_m + dx + c * bx - s * by)
                py.append(y_m + dy + s * bx + c * by)
        h = ground.height(np.array(px), np.array(py)).tolist()
        att = [ground.attitude4(h[4 * k : 4 * k + 4]) for k in range(3)]
    Rs = [rotation_rpy_flat(a[1], a[2], yaw) for a, yaw in zip(att, yaws, strict=True)]
    mx, my, mz = (float(v) for v in imu_mount_m)
    z1 = att[1][0]
    rel = [
        (
            dx + R[0] * mx + R[1] * my + R[2] * mz,
            dy + R[3] * mx + R[4] * my + R[5] * mz,
            a[0] - z1 + R[6] * mx + R[7] * my + R[8] * mz,
        )
        for dx, dy, a, R in zip(dxs, dys, att, Rs, strict=True)
    ]
    inv_d2 = 1.0 / (d * d)
    a_w = (
        (rel[0][0] - 2.0 * rel[1][0] + rel[2][0]) * inv_d2,
        (rel[0][1] - 2.0 * rel[1][1] + rel[2][1]) * inv_d2,
        (rel[0][2] - 2.0 * rel[1][2] + rel[2][2]) * inv_d2 + GRAVITY_MPS2,
    )
    R0, R1, R2 = Rs
    f = _rt(R1, a_w)
    # S = R1^T (R2 - R0) / (2 d); w = vee(antisymmetric part of S)
    D = [(b - a) / (2.0 * d) for a, b in zip(R0, R2, strict=True)]

    def S(i: int, j: int) -> float:
        return R1[i] * D[j] + R1[3 + i] * D[3 + j] + R1[6 + i] * D[6 + j]

    w = (
        0.5 * (S(2, 1) - S(1, 2)),
        0.5 * (S(0, 2) - S(2, 0)),
        0.5 * (S(1, 0) - S(0, 1)),
    )
    v_world = (vel_world[0], vel_world[1], (att[2][0] - att[0][0]) / (2.0 * d))
    return BodyKinematics(z1, att[1][1], att[1][2], _rt(R1, v_world), w, f, w)


def pose_matrix(ground: Ground, x_m: float, y_m: float, yaw_rad: float) -> np.ndarray:
    """4x4 world_T_base of the planar pose (x, y, yaw) on the ground (the body rigid on it)."""
    z, roll, pitch = ground.attitudes(np.array([x_m]), np.array([y_m]), np.array([yaw_rad]))
    return body_pose_matrix(x_m, y_m, yaw_rad, float(z[0]), float(roll[0]), float(pitch[0]))


def body_pose_matrix(
    x_m: float, y_m: float, yaw_rad: float, z_m: float, roll_rad: float, pitch_rad: float
) -> np.ndarray:
    """4x4 world_T_base of base_link at (x, y, z) with ZYX Euler angles (roll, pitch, yaw)."""
    T = np.eye(4)
    T[:3, :3] = rotation_rpy(np.float64(roll_rad), np.float64(pitch_rad), np.float64(yaw_rad))
    T[0, 3], T[1, 3], T[2, 3] = x_m, y_m, z_m
    return T
