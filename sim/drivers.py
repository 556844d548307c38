"""Simulated drivers: they see ground truth (they stand in for the human with the joystick).

All drivers hold the car at rest with the brake for ``rest_s`` first (the localizer initialises on
it), then steer by pure pursuit towards a look-ahead point on a path parallel to the centerline and
hold a speed with a PI loop on throttle.

- SurveyDriver: on the centerline, slow (2.5 m/s), short look-ahead; in the field world with a
  person's wander about it (``people.survey_lateral_sigma_m``, ``people.survey_wander_tau_s``).
- HumanDriver: lateral offset and speed wander slowly (Ornstein-Uhlenbeck processes, seeded),
  the offset clipped so that the whole car stays on the surface.
- FollowDriver: near the centerline, speed set to keep a wandering gap (2.5-4.5 m along the
  track) behind a leading car.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from twopoint.autorally import GRAVITY_MPS2, ChassisCommand
from twopoint.pursuit import pure_pursuit_steer_rad
from twopoint.sim.vehicle import VehicleParams, VehicleState
from twopoint.track import Track


@dataclass
class DriverConfig:
    rest_s: float = 1.5  # at rest, brake on, before driving off
    survey_speed_mps: float = 2.5
    human_speed_mps: float = 4.0
    human_speed_sigma_mps: float = 0.4
    human_lateral_sigma_m: float = 0.35
    wander_tau_s: float = 4.0  # correlation time of the speed and offset wander
    edge_margin_m: float = 0.6  # centre of the car at least this far from the edge
    lookahead_s: float = 0.4  # look-ahead = lookahead_min_m + lookahead_s * speed
    lookahead_min_m: float = 0.8
    max_lateral_accel_mps2: float = 4.5  # speed cap sqrt(a / curvature) ahead of curves
    speed_kp: float = 0.6  # throttle per m/s of speed error
    speed_ki: float = 0.3
    follow_gap_min_m: float = 2.5
    follow_gap_max_m: float = 4.5
    follow_gap_kp: float = 0.6  # m/s of speed per m of gap error
    follow_lateral_sigma_m: float = 0.15


class _OU:
    """Ornstein-Uhlenbeck process with stationary ``sigma`` and correlation time ``tau_s``."""

    def __init__(
        self, rng: np.random.Generator, sigma: float, tau_s: float, x0: float = 0.0
    ) -> None:
        self.rng, self.sigma, self.tau = rng, sigma, tau_s
        self.x = x0

    def step(self, dt_s: float) -> float:
        a = math.exp(-dt_s / self.tau)
        self.x = a * self.x + self.sigma * math.sqrt(1.0 - a * a) * float(
            self.rng.standard_normal()
        )
        return self.x


class TrackCursor:
    """Projection onto the resampled centerline polyline, searched near the last hit (fast)."""

    WINDOW = 10  # segments either side of the last hit (0.5 m at 5 cm spacing)

    def __init__(self, track: Track) -> None:
        self.track = track
        self.xy = track.xy_m.tolist()
        self.width = track.width_m.tolist()
        self.abs_curvature = np.abs(track.curvature(track.s_m)).tolist()
        self.n = len(self.xy)
        self.ds = track.length_m / self.n
        self.i: int | None = None

    def project(self, x: float, y: float) -> tuple[float, float, float]:
        """(arc length, lateral offset left positive, surface width) of the point (x, y)."""
        if self.i is None:
            self.i = int(float(self.track.project(np.array([[x, y]])).s_m[0]) / self.ds) % self.n
        xy, n = self.xy, self.n
        best = (math.inf, 0, 0.0, 0.0)
        for k in range(self.i - self.WINDOW, self.i + self.WINDOW + 1):
            a = xy[k % n]
            b = xy[(k + 1) % n]
            ex, ey = b[0] - a[0], b[1] - a[1]
            qx, qy = x - a[0], y - a[1]
            L2 = ex * ex + ey * ey
            t = min(max((qx * ex + qy * ey) / L2, 0.0), 1.0)
            dx, dy = qx - t * ex, qy - t * ey
            d2 = dx * dx + dy * dy
            if d2 < best[0]:
                best = (d2, k, t, ex * qy - ey * qx)
        d2, k, t, cross = best
        if abs(k - self.i) == self.WINDOW:  # lost (teleported?): start over from a full search
            self.i = None
            return self.project(x, y)
        self.i = k % n
        lat = math.copysign(math.sqrt(d2), cross)
        s = ((k % n) + t) * self.ds
        return s, lat, self.width[k % n]

    def max_curvature(self, s_m: float, ahead_m: float) -> float:
        """Largest |curvature| (1/m) on the centerline over [s_m, s_m + ahead_m]."""
        i = int(s_m / self.ds) % self.n
        k = min(max(1, int(ahead_m / self.ds)), self.n)
        c = self.abs_curvature
        if i + k <= self.n:
            return max(c[i : i + k])
        return max(max(c[i:]), max(c[: i + k - self.n]))

    def point(self, s_m: float, lateral_m: float) -> tuple[float, float]:
        """The point ``lateral_m`` left of the centerline polyline at arc length ``s_m``."""
        u = (s_m / self.ds) % self.n
        i = int(u)
        f = u - i
        a = self.xy[i % self.n]
        b = self.xy[(i + 1) % self.n]
        ex, ey = b[0] - a[0], b[1] - a[1]
        L = math.hypot(ex, ey)
        return a[0] + f * ex - ey / L * lateral_m, a[1] + f * ey + ex / L * lateral_m


class PathDriver:
    """Pure pursuit on a lateral offset from the centerline plus a PI speed loop."""

    def __init__(
        self, track: Track, params: VehicleParams, cfg: DriverConfig, sender: str = "joystick"
    ) -> None:
        self.track, self.p, self.cfg, self.sender = track, params, cfg, sender
        self._integral = 0.0
        self.s_m = 0.0  # arc length of the car's projection, updated every command
        self._cog = TrackCursor(track)
        self._rear = TrackCursor(track)

    # subclasses choose the lateral offset and the speed
    def targets(self, st: VehicleState, dt_s: float) -> tuple[float, float]:
        raise NotImplementedError

    def command(self, st: VehicleState, dt_s: float) -> ChassisCommand:
        """The command for the next ``dt_s`` given the ground-truth state."""
        self.s_m, _, width_m = self._cog.project(st.x_m, st.y_m)
        lateral_m, speed_mps = self.targets(st, dt_s)
        if st.t_s < self.cfg.rest_s:
            return ChassisCommand(0.0, 0.0, 1.0, self.sender)
        half = 0.5 * width_m - self.cfg.edge_margin_m
        lateral_m = min(max(lateral_m, -half), half)
        # slow down ahead of tight curves (the reach: 1 s of driving plus 1 m)
        kappa = self._cog.max_curvature(self.s_m, 1.0 + max(st.vx_mps, 0.0))
        speed_mps = min(speed_mps, math.sqrt(self.cfg.max_lateral_accel_mps2 / max(kappa, 1e-6)))
        steer = self._steer(st, lateral_m)
        throttle, brake = self._speed(st, speed_mps, dt_s)
        return ChassisCommand(steer, throttle, brake, self.sender)

    def _steer(self, st: VehicleState, lateral_m: float) -> float:
        p = self.p
        c, s = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
        rx, ry = st.x_m - c * p.lr_m, st.y_m - s * p.lr_m  # rear axle
        look = self.cfg.lookahead_min_m + self.cfg.lookahead_s * max(st.vx_mps, 0.0)
        s_rear, _, _ = self._rear.project(rx, ry)
        tx, ty = self._rear.point(s_rear + look, lateral_m)
        dx, dy = tx - rx, ty - ry
        bx, by = c * dx + s * dy, -s * dx + c * dy
        delta = pure_pursuit_steer_rad((bx, by), p.wheelbase_m)
        return min(max(-delta / math.radians(p.max_steer_deg), -1.0), 1.0)

    def _speed(self, st: VehicleState, v_ref: float, dt_s: float) -> tuple[float, float]:
        p, cfg = self.p, self.cfg
        v = st.vx_mps
        err = v_ref - v
        resist = p.rolling_resistance * p.mass_kg * GRAVITY_MPS2 + p.drag_coeff_nspm * v * v
        ff = resist / (p.motor_force_n * max(1.0 - v / p.motor_vmax_mps, 0.05))
        u = ff + cfg.speed_kp * err + cfg.speed_ki * self._integral
        if -1.0 < u < 1.0:  # anti-windup: integrate only while unsaturated, and boundedly
            self._integral = min(max(self._integral + err * dt_s, -2.0), 2.0)
        u = min(max(u, -1.0), 1.0)
        if u >= 0.0:
            return u, 0.0
        return 0.0, min(-u, 1.0)


class SurveyDriver(PathDriver):
    """Centerline, slow; a person's wander about it (an OU offset) when ``lateral_sigma_m`` > 0."""

    def __init__(
        self,
        track: Track,
        params: VehicleParams,
        cfg: DriverConfig,
        rng: np.random.Generator | None = None,
        lateral_sigma_m: float = 0.0,
        wander_tau_s: float = 3.0,
    ) -> None:
        super().__init__(track, params, cfg)
        self.lat: _OU | None = None
        if lateral_sigma_m > 0:
            if rng is None:
                raise ValueError("SurveyDriver: a wander needs an rng")
            self.lat = _OU(
                rng, lateral_sigma_m, wander_tau_s, lateral_sigma_m * float(rng.standard_normal())
            )

    def targets(self, st: VehicleState, dt_s: float) -> tuple[float, float]:
        lat = 0.0 if self.lat is None else self.lat.step(dt_s)
        return lat, self.cfg.survey_speed_mps


class HumanDriver(PathDriver):
    """Wandering lateral offset and speed (seeded)."""

    def __init__(
        self, track: Track, params: VehicleParams, cfg: DriverConfig, rng: np.random.Generator
    ) -> None:
        super().__init__(track, params, cfg)
        self.lat = _OU(rng, cfg.human_lateral_sigma_m, cfg.wander_tau_s)
        self.spd = _OU(rng, cfg.human_speed_sigma_mps, cfg.wander_tau_s)

    def targets(self, st: VehicleState, dt_s: float) -> tuple[float, float]:
        lat = self.lat.step(dt_s)
        v = self.cfg.human_speed_mps + self.spd.step(dt_s)
        return lat, min(max(v, 0.6 * self.cfg.human_speed_mps), 1.3 * self.cfg.human_speed_mps)


class FollowDriver(PathDriver):
    """Keeps a wandering gap behind the car whose ground truth ``lead()`` returns."""

    def __init__(
        self,
        track: Track,
        params: VehicleParams,
        cfg: DriverConfig,
        rng: np.random.Generator,
        lead: Callable[[], tuple[float, float]],
    ) -> None:
        super().__init__(track, params, cfg)
        self.lead = lead  # -> (arc length of the lead's projection, its speed)
        self.lat = _OU(rng, cfg.follow_lateral_sigma_m, cfg.wander_tau_s)
        mid = 0.5 * (cfg.follow_gap_min_m + cfg.follow_gap_max_m)
        self.gap = _OU(rng, 0.25 * (cfg.follow_gap_max_m - cfg.follow_gap_min_m), cfg.wander_tau_s)
        self._mid = mid
        self.gap_m = 0.0

    def targets(self, st: VehicleState, dt_s: float) -> tuple[float, float]:
        cfg = self.cfg
        s_lead, v_lead = self.lead()
        L = self.track.length_m
        gap = (s_lead - self.s_m) % L
        if gap > 0.5 * L:
            gap -= L
        self.gap_m = gap
        ref = min(max(self._mid + self.gap.step(dt_s), cfg.follow_gap_min_m), cfg.follow_gap_max_m)
        v = v_lead + cfg.follow_gap_kp * (gap - ref)
        if gap < cfg.follow_gap_min_m:  # too close: never faster than the lead, slower the closer
            v = min(v, v_lead * max(gap, 0.0) / cfg.follow_gap_min_m)
        return self.lat.step(dt_s), min(max(v, 0.0), 1.5 * cfg.human_speed_mps)
