"""`twopoint calibrate vehicle`: a drawn car's steering offset, understeer and delay recovered from
a simulated human drive (against the run's truth.json, which the calibration never reads), the
refusals, the overrides' loader, and a calibrated steering map that steers the car where it means."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml
from cli_helpers import error_line, files_under, twopoint

from twopoint.autorally import ChassisCommand
from twopoint.calibration.vehicle import rear_stiffness_for, understeer_of
from twopoint.control.steering import SteeringMap
from twopoint.control.vehicle_model import VehicleModelConfig, load_vehicle_overrides
from twopoint.errors import TwopointError

# the calibration drive: a human lapping paper_oval at deliberately varied speeds (2.4-5.2 m/s)
DRIVE = {"driver__human_speed_mps": 3.8, "driver__human_speed_sigma_mps": 1.2}
CAR = "2"
SEED = 2


@pytest.fixture(scope="module")
def drive(sim_bag: Callable[..., Path]) -> Path:
    """90 s of a human driving drawn car 2 (seed 2: the benchmark's run), camera off."""
    return sim_bag("solo", 90.0, SEED, world="field", car_id=CAR, camera__enabled=False, **DRIVE)


@pytest.fixture(scope="module")
def calibrated(drive: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("vehcal") / "vehicle.yaml"
    res = twopoint(None, "calibrate", "vehicle", f"bag={drive}", f"out={out}", timeout=300)
    assert res.returncode == 0, res.stderr
    return out


def test_recovers_the_drawn_cars_offset_understeer_and_delay(drive: Path, calibrated: Path) -> None:
    truth = json.loads((drive.parent / "truth.json").read_text())
    assert str(truth["car_id"]) == CAR
    t = truth["vehicle"]
    fit = json.loads(calibrated.with_suffix(".json").read_text())
    f = fit["fit"]
    assert abs(f["steering_offset_rad"] - t["steering_offset_rad"]) <= 0.005
    k_true = t["understeer_gradient_rad_per_mps2"]
    assert abs(f["understeer_gradient_rad_per_mps2"] - k_true) <= 0.10 * abs(k_true)
    assert abs(fit["actuation_delay_s"] - t["actuation_delay_s"]) <= 0.010
    # the gain: no acceptance figure, but it must be the car's and not the nominal 1 by default
    assert abs(f["steering_gain"] - t["steering_gain"]) <= 0.03
    # the overrides load into the car-side model and carry the same figures
    veh = load_vehicle_overrides(calibrated)
    assert veh.steering_offset_rad == pytest.approx(f["steering_offset_rad"], abs=1e-6)
    assert understeer_of(veh) == pytest.approx(f["understeer_gradient_rad_per_mps2"], rel=1e-3)
    assert (
        veh.cornering_stiffness_front_per_load
        == VehicleModelConfig().cornering_stiffness_front_per_load
    )
    assert veh.actuation_delay_s == pytest.approx(fit["actuation_delay_s"])
    assert fit["segments_used"] >= 8 and f["residual_rms_rps"] < 0.05
    assert calibrated.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "Not fitted" in calibrated.read_text()  # the file says what it leaves alone


def _refused(tmp_path: Path, bag: Path, needle: str) -> None:
    out = tmp_path / "out" / "vehicle.yaml"
    res = twopoint(None, "calibrate", "vehicle", f"bag={bag}", f"out={out}", timeout=300)
    line = error_line(res, "calibrate vehicle")
    assert needle in line, line
    assert files_under(tmp_path / "out") == []


def _slice(tmp_path: Path, bag: Path, *args: str) -> Path:
    out = tmp_path / "slice.bag"
    res = twopoint(None, "bag", "slice", f"bag={bag}", f"out={out}", *args)
    assert res.returncode == 0, res.stderr
    return out


def test_refuses_a_bag_without_steering_commands(drive: Path, tmp_path: Path) -> None:
    cut = _slice(
        tmp_path, drive, "drop_topics=[/joystick/chassisCommand,/chassisState]", "end_s=20"
    )
    _refused(tmp_path, cut, "no steering commands")


def test_refuses_a_drive_without_enough_steady_turns(drive: Path, tmp_path: Path) -> None:
    # the first 6 s: the car at rest, then driving off
    _refused(tmp_path, _slice(tmp_path, drive, "end_s=6"), "steady segments")


def test_refuses_a_drive_at_one_speed(sim_bag: Callable[..., Path], tmp_path: Path) -> None:
    # a survey lap at a steady 2.5 m/s: the understeer cannot be told from the gain
    bag = sim_bag("survey", 30.0, SEED, world="field", car_id=CAR, camera__enabled=False)
    out = tmp_path / "out" / "vehicle.yaml"
    res = twopoint(None, "calibrate", "vehicle", f"bag={bag}", f"out={out}", timeout=300)
    line = error_line(res, "calibrate vehicle")
    assert "speed" in line or "steady segments" in line, line
    assert files_under(tmp_path / "out") == []


def test_loader_refuses_unknown_keys_and_bad_values(tmp_path: Path) -> None:
    p = tmp_path / "v.yaml"
    p.write_text(yaml.safe_dump({"steering_gain": 1.05, "steering_offset_rad": -0.01}))
    veh = load_vehicle_overrides(p)
    assert (veh.steering_gain, veh.steering_offset_rad) == (1.05, -0.01)
    assert veh.mass_kg == VehicleModelConfig().mass_kg
    for body, needle in (
        ({"steering_gian": 1.0}, "steering_gian: unknown key"),
        ({"steering_gain": "fast"}, "steering_gain: 'fast' is not a finite number"),
        ({"servo_tau_s": -0.01}, "servo_tau_s: -0.01 is out of range"),
        ({"actuation_delay_s": float("nan")}, "actuation_delay_s: nan is not a finite number"),
        ([1, 2], "expected a mapping"),
    ):
        p.write_text(yaml.safe_dump(body))
        with pytest.raises(TwopointError) as e:
            load_vehicle_overrides(p)
        msg = str(e.value)
        assert msg.startswith(f"{p}: ") and needle in msg and "\n" not in msg, msg


def test_rear_stiffness_gives_the_gradient() -> None:
    veh = VehicleModelConfig()
    for k in (-0.0005, 0.0, 0.0016, 0.004):
        from dataclasses import replace

        rear = rear_stiffness_for(k, veh.cornering_stiffness_front_per_load)
        assert understeer_of(replace(veh, cornering_stiffness_rear_per_load=rear)) == pytest.approx(
            k
        )


def _wheel_errors(smap: SteeringMap, gain: float, offset_rad: float) -> np.ndarray:
    """The simulated car's wheel angle against the wanted one, open loop: wanted angles held
    1 s each, through the steering map, the simulator's actuator (delay, deadband, backlash, the
    car's linkage gain and trim) and its servo; the error once the servo has settled (rad)."""
    from twopoint.sim.actuation import Actuator, DrawnActuation
    from twopoint.sim.vehicle import Vehicle, VehicleParams
    from twopoint.sim.world import ActuationConfig

    p = VehicleParams()
    act = Actuator(
        ActuationConfig(deadband_deg=0.2, backlash_deg=0.3),
        DrawnActuation(delay_s=0.03, trim_rad=offset_rad, servo_tau_scale=1.0),
        p.max_steer_deg,
        steering_gain=gain,
    )
    car = Vehicle(p, 0.0, 0.0, 0.0, 3.0)
    wanted = [0.0, 0.05, -0.05, 0.12, -0.12, 0.02, -0.2, 0.2, 0.0, 0.08]
    dt, period = p.dt_s, 0.025
    errs = []
    t_ns = 0
    for want in wanted:
        for k in range(round(1.0 / dt)):
            if k % round(period / dt) == 0:
                act.issue(t_ns, ChassisCommand(smap.angle_to_command(want), 0.15, 0.0, "test"))
            cmd = act.due(t_ns)
            if cmd is not None:
                car.set_command(cmd)
            car.step(dt)
            t_ns += round(dt * 1e9)
        errs.append(car.state.steer_rad - want)
    return np.asarray(errs)


def test_a_calibrated_steering_map_steers_the_car_where_it_means() -> None:
    gain, offset = 1.1, 0.01
    nominal = SteeringMap(21.0, 8.0, 0.025)
    calibrated = SteeringMap(21.0, 8.0, 0.025, steering_gain=gain, steering_offset_rad=offset)
    e_nom = _wheel_errors(nominal, gain, offset)
    e_cal = _wheel_errors(calibrated, gain, offset)
    rms_nom, rms_cal = math.sqrt(np.mean(e_nom**2)), math.sqrt(np.mean(e_cal**2))
    # uncalibrated: the trim (10 mrad) plus 10 % of each angle; calibrated: the backlash's play
    assert rms_nom > 0.009
    assert rms_cal < 0.3 * rms_nom and np.max(np.abs(e_cal)) < 0.004


def test_without_a_command_topic_it_takes_the_chassis_state(drive: Path, tmp_path: Path) -> None:
    # /chassisState reports the command as the chassis applied it: the actuation delay is already
    # behind it, so the fit finds the servo's and the chassis's lag but next to no delay
    cut = _slice(tmp_path, drive, "drop_topics=[/joystick/chassisCommand]")
    out = tmp_path / "cs" / "vehicle.yaml"
    res = twopoint(None, "calibrate", "vehicle", f"bag={cut}", f"out={out}", timeout=300)
    assert res.returncode == 0, res.stderr
    fit = json.loads(out.with_suffix(".json").read_text())
    truth = json.loads((drive.parent / "truth.json").read_text())["vehicle"]
    assert fit["source_topic"] == "/chassisState"
    assert fit["actuation_delay_s"] < truth["actuation_delay_s"] - 0.02
    assert abs(fit["fit"]["steering_offset_rad"] - truth["steering_offset_rad"]) <= 0.005


def _steady_yaw_per_speed(car_id: str, u: float, speed: float) -> float:
    """The drawn car's steady yaw rate over speed (1/m) at steering command ``u``, through the
    simulator's own actuator (its gain, trim, deadband, play) and chassis."""
    from twopoint.config import compose
    from twopoint.sim.actuation import Actuator
    from twopoint.sim.car_identity import draw_car
    from twopoint.sim.vehicle import Vehicle

    w = compose("simulate", ["world=field", f"car_id={car_id}"])
    drawn = draw_car(car_id, w.car_draw, w.vehicle, w.actuation, 640, 512)
    assert drawn.actuation is not None
    p = drawn.vehicle
    act = Actuator(w.actuation, drawn.actuation, p.max_steer_deg, drawn.steering_gain)
    car = Vehicle(p, 0.0, 0.0, 0.0, speed)
    t_ns, dt_ns = 0, round(p.dt_s * 1e9)
    for _ in range(int(6.0 / p.dt_s)):
        act.issue(t_ns, ChassisCommand(steering=u, throttle=0.35 + 0.5 * (speed - car.s[3])))
        cmd = act.due(t_ns)
        if cmd is not None:
            car.set_command(cmd)
        car.step(p.dt_s)
        t_ns += dt_ns
    return float(car.s[5] / car.s[3])


def test_the_calibrated_model_predicts_the_drawn_cars_turns_better_than_the_nominal(
    calibrated: Path,
) -> None:
    """The car-side model differs from the simulated chassis by construction; calibrated (the
    fixture's ``calibrate vehicle`` of this car) it predicts the car's steady yaw rate per command
    closer than the nominal model, at every speed and both ways."""
    from twopoint.control.steering import yaw_response

    nominal, cal = VehicleModelConfig(), load_vehicle_overrides(calibrated)
    worst = {"nominal": 0.0, "calibrated": 0.0}
    for speed in (3.0, 4.0, 5.0):
        for u in (-0.15, 0.15):
            seen = _steady_yaw_per_speed(CAR, u, speed)
            for name, m in (("nominal", nominal), ("calibrated", cal)):
                delta = (
                    m.steering_gain * (-u * math.radians(m.max_steer_deg)) + m.steering_offset_rad
                )
                yr = yaw_response(m, speed)
                want = delta / ((m.lf_m + m.lr_m) * yr.understeer_factor)
                worst[name] = max(worst[name], abs(want - seen) / abs(seen))
    # car 2 (seed 2): nominal off by 13-26 %, calibrated by 4-8 % (the rest is mostly the
    # linkage's play, which holds the wheel 2.6 mrad short of the servo: 4 % of these turns)
    assert worst["calibrated"] < 0.5 * worst["nominal"], worst
    assert worst["calibrated"] < 0.10, worst
