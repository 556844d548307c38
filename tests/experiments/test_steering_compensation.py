"""The servo pre-compensation puts the simulated wheel where it means to. (The car-side yaw
model no longer equals the simulated chassis: tests/calibration/test_vehicle.py shows a calibrated
model predicts a drawn car's turns better than the nominal one.)"""

import math

import pytest

from twopoint.autorally import ChassisCommand
from twopoint.control.steering import ServoPrecomp
from twopoint.sim.vehicle import Vehicle, VehicleParams

DT_S = 0.025  # 40 Hz control period
DELAY_S = 0.005  # actuation delay of the drive loop


def _track_sine(precompensate: bool, delay_s: float) -> tuple[float, float]:
    """Max |wheel - target| while the real servo follows a 0.8 Hz, 0.15 rad sine, each command
    acting ``delay_s`` after it is sent (commands in flight when that is over a period): the
    target of a command is the wheel one period after it acts. Also the model's final error."""
    p = VehicleParams()
    car = Vehicle(p, 0.0, 0.0, 0.0, vx_mps=4.0)
    pre = ServoPrecomp(p.servo_tau_s, DT_S, delay_s, p.servo_rate_rps)
    max_steer = math.radians(p.max_steer_deg)
    n_sub = round(DT_S / p.dt_s)
    pending: list[tuple[float, float]] = []  # (acts at, steering)
    wheel_at: list[float] = []  # the real wheel every integration step
    wanted: dict[int, float] = {}  # step index -> target
    t = 0.0
    for k in range(160):
        t_target = k * DT_S + delay_s + DT_S
        target = 0.15 * math.sin(2 * math.pi * 0.8 * t_target)
        wanted[round(t_target / p.dt_s)] = target
        u = pre.angle(target) if precompensate else target
        steering = max(-1.0, min(1.0, -u / max_steer))
        pre.sent(-steering * max_steer)
        pending.append((t + delay_s, steering))
        for _ in range(n_sub):
            wheel_at.append(car.state.steer_rad)
            while pending and pending[0][0] <= t + 1e-9:
                car.set_command(ChassisCommand(steering=pending.pop(0)[1], throttle=0.0))
            car.step(p.dt_s)
            t += p.dt_s
    errs = [abs(wheel_at[i] - w) for i, w in wanted.items() if 300 < i < len(wheel_at)]
    assert len(errs) > 100
    return max(errs), abs(pre.wheel_rad - car.state.steer_rad)


@pytest.mark.parametrize("delay_s", [DELAY_S, 0.02, 0.07])
def test_servo_precompensation_puts_the_wheel_on_target(delay_s: float) -> None:
    """The trunk's 5 ms, a delay just under a period, and 2.8 periods with commands in flight."""
    (with_pre, model_err), (without, _) = _track_sine(True, delay_s), _track_sine(False, delay_s)
    assert with_pre < 2e-3  # rad
    assert without > 10 * with_pre  # the servo lag it removes is real
    assert model_err < 1e-3  # the model's wheel follows the real one
