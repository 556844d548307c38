"""The chassis model and the pure-pursuit geometry behave physically and with AutoRally's signs."""

import math

import pytest

from twopoint.autorally import ChassisCommand
from twopoint.pursuit import pure_pursuit_steer_rad
from twopoint.sim.tyres import TyreParams, combined_forces_n, lateral_force_n
from twopoint.sim.vehicle import Vehicle, VehicleParams

DT = VehicleParams().dt_s


def _run(v: Vehicle, cmd: ChassisCommand, seconds: float) -> None:
    v.set_command(cmd)
    for _ in range(round(seconds / DT)):
        v.step(DT)


def test_braked_car_stays_at_rest_with_zero_acceleration() -> None:
    v = Vehicle(VehicleParams(), 1.0, 2.0, 0.3)
    _run(v, ChassisCommand(0.4, 0.0, 1.0), 2.0)
    x, y, yaw, vx, vy, r, _ = v.s
    assert (x, y, yaw) == (1.0, 2.0, 0.3)
    assert vx == vy == r == 0.0
    assert v.accel_body() == (0.0, 0.0, 0.0)
    assert v.wheel_speeds() == (0.0, 0.0, 0.0, 0.0)


def test_positive_steering_turns_right_and_servo_is_rate_limited() -> None:
    p = VehicleParams()
    v = Vehicle(p, 0.0, 0.0, 0.0, vx_mps=3.0)
    v.set_command(ChassisCommand(1.0, 0.2, 0.0))
    for _ in range(8):  # 20 ms
        v.step(DT)
    assert v.s[6] < 0.0  # wheel angle is left positive: +1 steers right
    assert abs(v.s[6]) <= p.servo_rate_rps * 8 * DT + 1e-12
    _run(v, ChassisCommand(1.0, 0.2, 0.0), 1.0)
    assert v.s[6] == pytest.approx(-math.radians(p.max_steer_deg), abs=1e-4)
    assert v.s[5] < -1.0  # yaw rate clockwise


def test_low_speed_is_kinematic_and_high_speed_understeers() -> None:
    p = VehicleParams()
    slow = Vehicle(p, 0.0, 0.0, 0.0, vx_mps=0.8)
    _run(slow, ChassisCommand(-0.5, 0.08, 0.0), 3.0)
    _, _, _, vx, vy, r, d = slow.s
    assert vx < p.kin_speed_lo_mps
    assert r == pytest.approx(vx * math.tan(d) / p.wheelbase_m, rel=0.01)
    assert vy == pytest.approx(p.lr_m * r, rel=0.01)

    fast = Vehicle(p, 0.0, 0.0, 0.0, vx_mps=4.0)
    _run(fast, ChassisCommand(-0.5, 0.22, 0.0), 5.0)
    _, _, _, vx, vy, r, d = fast.s
    assert vx > p.kin_speed_hi_mps
    radius, kin_radius = vx / r, p.wheelbase_m / math.tan(d)
    assert kin_radius < radius < 1.3 * kin_radius  # mild understeer
    assert vy < p.lr_m * r - 0.01  # the rear tyres slip outwards: less side-slip than kinematic
    ax, ay, racc = fast.accel_body()
    assert ay == pytest.approx(vx * r, rel=0.02)  # steady turn: centripetal acceleration


def test_motor_force_falls_with_speed_and_drag_bounds_top_speed() -> None:
    p = VehicleParams()
    v = Vehicle(p, 0.0, 0.0, 0.0)
    _run(v, ChassisCommand(0.0, 1.0, 0.0), 0.2)
    a_start = v.accel_body()[0]
    _run(v, ChassisCommand(0.0, 1.0, 0.0), 30.0)
    a_late, v_late = v.accel_body()[0], v.s[3]
    assert a_start > 3.0
    assert 0.0 <= a_late < 0.05 * a_start
    assert 10.0 < v_late < p.motor_vmax_mps
    _run(v, ChassisCommand(0.0, 0.0, 1.0), 10.0)
    assert v.s[3] == pytest.approx(0.0, abs=1e-6)  # brakes to a stop, never reverses


def test_wheel_speeds_follow_contact_point_kinematics() -> None:
    p = VehicleParams()
    v = Vehicle(p, 0.0, 0.0, 0.0, vx_mps=2.0)
    _run(v, ChassisCommand(-0.6, 0.1, 0.0), 2.0)  # left turn
    lf, rf, lb, rb = v.wheel_speeds()
    _, _, _, vx, vy, r, d = v.s
    assert rf > lf > 0 and rb > lb > 0  # outside wheels faster
    assert rb - lb == pytest.approx(r * p.track_width_m, rel=0.01)
    # rear wheels roll at the body's forward speed (up to the small drive slip)
    assert 0.5 * (lb + rb) == pytest.approx(vx, rel=0.01)
    # front wheels roll faster than the rears in a turn (they run on a larger radius)
    assert 0.5 * (lf + rf) > 0.5 * (lb + rb)


def test_magic_formula_is_odd_saturating_and_friction_limited() -> None:
    t = TyreParams()
    fz = 100.0
    assert lateral_force_n(0.05, fz, t) == pytest.approx(-lateral_force_n(-0.05, fz, t))
    small = lateral_force_n(0.005, fz, t)
    assert small == pytest.approx(
        t.B * t.C * t.D * t.mu * fz * 0.005, rel=0.02
    )  # cornering stiffness
    peak = max(lateral_force_n(a / 100, fz, t) for a in range(1, 60))
    assert peak <= t.mu * fz + 1e-9
    fx, fy = combined_forces_n(0.9 * t.mu * fz, 0.3, fz, t)
    assert math.hypot(fx, fy) <= t.mu * fz + 1e-9


@pytest.mark.parametrize("radius", [3.0, 8.0, -5.0])
def test_pure_pursuit_recovers_the_arc_through_the_target(radius: float) -> None:
    L = 0.57
    theta = 0.4
    target = (abs(radius) * math.sin(theta), radius * (1.0 - math.cos(theta)))
    assert pure_pursuit_steer_rad(target, L) == pytest.approx(math.atan(L / radius), rel=1e-9)
    assert pure_pursuit_steer_rad((2.0, 0.0), L) == 0.0
