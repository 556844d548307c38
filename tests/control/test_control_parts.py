"""Steering map, speed PID, Stanley, pure pursuit and the run metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twopoint.control.features import CenterlineFeatureConfig, centerline_features
from twopoint.control.pursuit import PurePursuitConfig, pursuit_steer_rad
from twopoint.control.speed import SpeedPid, SpeedPidConfig
from twopoint.control.stanley import StanleyConfig, stanley_steer_rad
from twopoint.control.steering import SteeringMap, steering_gain_rad
from twopoint.experiments.metrics import lap_times, score_run, unwrap_progress
from twopoint.track import Track

LF, LR, WB = 0.34, 0.23, 0.57  # AutoRally: CoG to front / rear axle, wheelbase (m)


def _circle(r: float, width: float = 3.0) -> Track:
    t = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    return Track(np.c_[r * np.cos(t), r * np.sin(t)], width, name="circle")


@pytest.mark.parametrize("R", [5.0, 8.0, 20.0])
def test_gain_gives_the_kinematic_angle_on_a_circle(R: float) -> None:
    """Steady state of the TPVDCM (DC gains K_a, K_c) on the centerline of a circle."""
    tr = _circle(R)
    near, far = centerline_features(tr, R, 0.0, math.pi / 2, CenterlineFeatureConfig())
    T_ss = 30.0 * far.theta_rad + 10.0 * near.theta_rad
    G = steering_gain_rad(0.57, 1.0, 3.0, 30.0, 10.0, radius_m=R)
    assert G * T_ss == pytest.approx(math.atan(0.57 / R), rel=5e-3)
    # the small-curvature limit 2L/(K_a l_f + K_c l_n) is within 10 % at R >= 5 m
    G0 = steering_gain_rad(0.57, 1.0, 3.0, 30.0, 10.0)
    assert G0 == pytest.approx(2 * 0.57 / 100.0)
    assert G0 * T_ss == pytest.approx(math.atan(0.57 / R), rel=0.10)


def test_steering_map_sign_saturation_and_rate_limit() -> None:
    dt = 0.025
    sm = SteeringMap(21.0, 8.0, dt, 0.01)
    max_step = 8.0 / math.radians(21.0) * dt
    c1 = sm.angle_to_command(math.radians(20.0))  # left 20 deg wanted: -0.952, rate-limited
    assert c1 == pytest.approx(-max_step)
    for _ in range(10):
        c = sm.angle_to_command(math.radians(20.0))
    assert c == pytest.approx(-20.0 / 21.0)
    sm.reset()
    assert sm(10.0) == pytest.approx(-0.1 / math.radians(21.0))  # torque 10 -> 0.1 rad left
    for _ in range(10):
        c = sm.angle_to_command(math.radians(-60.0))  # far past full lock to the right
    assert c == 1.0


def test_speed_pid_reaches_target_and_does_not_wind_up() -> None:
    cfg = SpeedPidConfig(target_mps=4.0)
    pid = SpeedPid(cfg)
    v, dt = 0.0, 0.025
    for _ in range(800):  # first-order car: dv/dt = 3 throttle - 0.3 v
        u = pid.step(v, dt)
        v += dt * (3.0 * u - 0.3 * v)
    assert v == pytest.approx(4.0, abs=0.02)
    # held back (wheels blocked) for 20 s at full throttle: the integrator stays bounded
    pid2 = SpeedPid(cfg)
    for _ in range(800):
        u = pid2.step(0.0, dt)
    assert u == 1.0 and abs(pid2.integral) <= cfg.i_limit + 1e-12
    # released at the target it backs off within a second instead of overshooting for long
    outs = [pid2.step(4.5, dt) for _ in range(40)]
    assert outs[-1] < 0.3


def test_stanley_and_pursuit_signs_on_a_circle() -> None:
    R = 10.0
    tr = _circle(R)
    # on the centerline heading along it: both steer left, near the kinematic angle
    for d in (
        stanley_steer_rad(tr, R, 0.0, math.pi / 2, 4.0, StanleyConfig(), LF),
        pursuit_steer_rad(tr, R, 0.0, math.pi / 2, 4.0, PurePursuitConfig(), LR, WB),
    ):
        assert 0.0 < d < 0.2
    # 0.5 m outside (x = R + 0.5): steer more to the left than on the line
    d_out = stanley_steer_rad(tr, R + 0.5, 0.0, math.pi / 2, 4.0, StanleyConfig(), LF)
    assert d_out > stanley_steer_rad(tr, R, 0.0, math.pi / 2, 4.0, StanleyConfig(), LF)
    p_out = pursuit_steer_rad(tr, R + 0.5, 0.0, math.pi / 2, 4.0, PurePursuitConfig(), LR, WB)
    assert p_out > pursuit_steer_rad(tr, R, 0.0, math.pi / 2, 4.0, PurePursuitConfig(), LR, WB)


def test_metrics_on_known_trajectories() -> None:
    R = 10.0
    tr = _circle(R)
    t = np.arange(0, 2.5 * 2 * np.pi * R / 4.0, 0.025)  # 2.5 laps at 4 m/s, 0.2 m inside
    a = 4.0 * t / (R - 0.2)
    x, y, yaw = (R - 0.2) * np.cos(a), (R - 0.2) * np.sin(a), a + np.pi / 2
    m = score_run(tr, t, x, y, yaw, np.full_like(t, 4.0))
    assert m.mean_abs_lateral_error_m == pytest.approx(0.2, abs=1e-3)
    assert m.std_abs_lateral_error_m < 1e-3
    assert m.mean_lateral_error_m > 0  # inside = left = positive
    assert m.boundary_contacts == 0
    inner_corner = R - math.hypot(R - 0.2 - 0.3, 0.5)  # lateral offset of the inner front corner
    assert m.min_clearance_m == pytest.approx(1.5 - inner_corner, abs=2e-3)
    assert m.laps_completed == 2
    lap = 2 * np.pi * R / 4.0  # lap time at the centerline arc length and 4 m/s along r = R-0.2
    assert m.lap_times_s[0] == pytest.approx(lap * (R - 0.2) / R, rel=1e-3)
    # now swing out: 1.3 m outside for a while -> the corners leave the 3 m surface
    off = (t > 5) & (t < 6)
    r2 = np.where(off, R - 1.3, R)
    m2 = score_run(tr, t, r2 * np.cos(a), r2 * np.sin(a), yaw)
    assert m2.boundary_contacts == 1 and m2.min_clearance_m < 0


def test_progress_unwraps_across_the_start_line() -> None:
    tr = _circle(10.0)
    s = tr.wrap_s(np.linspace(0, 2.2 * tr.length_m, 500))
    prog = unwrap_progress(tr, s)
    assert prog[-1] == pytest.approx(2.2 * tr.length_m, rel=1e-6)
    times = lap_times(np.linspace(0, 22.0, 500), prog, tr.length_m)
    np.testing.assert_allclose(times, [10.0, 10.0], rtol=1e-3)
