"""The motion that latency compensation predicts with in an open-loop replay: the recorded one
(wheel speeds, gyro, /chassisState steering), not the runtime's own commands (issue 18)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from twopoint.camera import CameraModel
from twopoint.control.features import Feature, Features
from twopoint.control.stack import build_controller
from twopoint.control.steering import yaw_response
from twopoint.deploy.config import VehicleConfig
from twopoint.deploy.onnx_models import LaneCostOnnx
from twopoint.deploy.runtime import VisionRuntime
from twopoint.errors import TwopointError
from twopoint.models.common.onnx_export import export_onnx
from twopoint.models.lanecost.module import LaneCostModule

T0 = 1_600_000_000_000_000_000
V = 4.0


@pytest.fixture(scope="module")
def lane_onnx(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(0)
    p = tmp_path_factory.mktemp("net") / "lanecost.onnx"
    export_onnx(LaneCostModule(net={"channels": 4, "depth": 3}).eval(), p)
    return p


def _runtime(lane_onnx: Path, motion: str) -> VisionRuntime:
    veh = VehicleConfig()
    veh.runtime.motion = motion
    c = build_controller(veh.controller, veh.car, V)
    rt = VisionRuntime(veh, c, LaneCostOnnx(lane_onnx), CameraModel.autorally())
    rt.on_wheel_speeds(T0, V, V, V, V)
    rt.on_imu(T0, 0.0)
    # the controller turns hard left: its own commands predict a left yaw
    for k in range(20):
        c.step(Features(Feature(0.4, True), Feature(0.4, True)), V, T0 + k * 25_000_000)
    return rt


def test_replay_predicts_with_the_recorded_steering_not_its_commands(lane_onnx: Path) -> None:
    rt = _runtime(lane_onnx, "auto")
    a, b = T0, T0 + 60_000_000  # a frame 60 ms old at the tick
    own = rt.stack.relative_motion(a, b)[2]
    assert own > 0.02  # the commands' prediction turns left
    assert rt.motion_source == "commands"  # no chassis report yet: the car's own commands act
    assert rt.relative_motion(a, b)[2] == pytest.approx(own)
    # a played bag: the chassis says a person steers, straight
    rt.on_chassis_state(T0, 0.0, "joystick")
    assert rt.motion_source == "recorded"
    dx, dy, dyaw = rt.relative_motion(a, b)
    assert abs(dyaw) < 1e-9 and abs(dy) < 1e-9
    h = rt.stack.horizon_s + 0.06
    assert dx == pytest.approx(V * h, rel=1e-6)
    # the recorded car steers left (-0.5: AutoRally +1 is right): a left yaw below the steady rate's
    rt.on_chassis_state(T0, -0.5, "joystick")
    dyaw = rt.relative_motion(a, b)[2]
    veh = VehicleConfig().car.vehicle
    r_ss = (
        V
        * math.tan(0.5 * math.radians(veh.max_steer_deg))
        / (veh.wheelbase_m * yaw_response(veh, V).understeer_factor)
    )
    assert 0.2 * r_ss * h < dyaw < r_ss * h
    # the chassis obeys this controller: its commands again
    rt.on_chassis_state(T0, -0.5, rt.controller.name)
    assert rt.motion_source == "commands"
    rt.close()


def test_motion_setting(lane_onnx: Path) -> None:
    rt = _runtime(lane_onnx, "recorded")
    assert rt.motion_source == "recorded"  # before any chassis report: gyro held, no wheel model
    assert abs(rt.relative_motion(T0, T0 + 50_000_000)[2]) < 1e-9
    rt.close()
    with pytest.raises(TwopointError, match="runtime.motion=sideways"):
        _runtime(lane_onnx, "sideways")
