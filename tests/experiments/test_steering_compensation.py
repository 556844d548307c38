"""The loop's model-based compensation matches the simulated chassis it compensates."""

import math

import pytest

from twopoint.autorally import ChassisCommand
from twopoint.control.steering import ServoPrecomp, yaw_response
from twopoint.control.vehicle_model import VehicleModelConfig
from twopoint.sim.vehicle import Vehicle, VehicleParams

DT_S = 0.025  # 40 Hz control period
DELAY_S = 0.005  # actuation delay of the drive loop


def _track_sine(precompensate: bool) -> float:
    """Max |wheel - target| at the ticks while the real servo follows a 1 Hz, 0.15 rad sine."""
    p = VehicleParams()
    car = Vehicle(p, 0.0, 0.0, 0.0, vx_mps=4.0)
    pre = ServoPrecomp(p.servo_tau_s, DT_S, DELAY_S, p.servo_rate_rps)
    max_steer = math.radians(p.max_steer_deg)
    n_sub = round(DT_S / p.dt_s)
    n_delay = round(DELAY_S / p.dt_s)
    worst = 0.0
    for k in range(120):
        target_next = 0.15 * math.sin(2 * math.pi * (k + 1) * DT_S)
        u = pre.angle(target_next) if precompensate else target_next
        steering = max(-1.0, min(1.0, -u / max_steer))
        pre.sent(-steering * max_steer)
        for i in range(n_sub):
            if i == n_delay:  # the command reaches the servo after the actuation delay
                car.set_command(ChassisCommand(steering=steering, throttle=0.0))
            car.step(p.dt_s)
        if k > 20:
            worst = max(worst, abs(car.state.steer_rad - target_next))
    return worst


def test_servo_precompensation_puts_the_wheel_on_target() -> None:
    with_pre, without = _track_sine(True), _track_sine(False)
    assert with_pre < 2e-3  # rad, at every tick
    assert without > 10 * with_pre  # the servo lag it removes is real


def test_yaw_response_matches_the_simulated_steady_turn() -> None:
    p = VehicleParams()
    v = 4.0
    yr = yaw_response(VehicleModelConfig(), v)  # the car-side model, not the simulated chassis
    car = Vehicle(p, 0.0, 0.0, 0.0, vx_mps=v)
    delta = math.radians(2.0)
    r = []
    for i in range(int(6.0 / p.dt_s)):  # hold speed with a P throttle, steer a constant angle
        vx = car.state.vx_mps
        throttle = max(-1.0, min(1.0, 2.0 * (v - vx) + 0.3))
        car.set_command(
            ChassisCommand(steering=-delta / math.radians(p.max_steer_deg), throttle=throttle)
        )
        car.step(p.dt_s)
        if i * p.dt_s > 4.0:
            r.append(car.state.yaw_rate_rps / car.state.vx_mps)
    kinematic = math.tan(delta) / p.wheelbase_m  # curvature per unit speed
    measured = kinematic / (sum(r) / len(r))
    assert yr.understeer_factor > 1.0
    assert measured == pytest.approx(yr.understeer_factor, rel=0.02)
    assert 0.01 < yr.lag_s < 0.1
