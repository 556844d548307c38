"""Car-side controllers behind one interface: ``step(features, speed_mps, t_ns) -> ChassisCommand``.

Each controller owns its steering law, the AutoRally steering map (saturation and the servo's
rate limit) and the speed PID; it is built from its config group entry (``configs/controller/``)
by ``hydra.utils.instantiate`` with the vehicle model, the control period and the target speed.
It also tells the stack how far ahead the pose must be predicted (its share of the machine's lag)
and, where it models the wheel, the yaw rate the commanded wheel angle will settle to.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

from omegaconf import MISSING

from twopoint.autorally import ChassisCommand
from twopoint.control.features import CenterlineFeatureConfig, Features
from twopoint.control.pursuit import PurePursuitConfig, pursuit_steer_rad
from twopoint.control.speed import SpeedPid, SpeedPidConfig
from twopoint.control.stanley import StanleyConfig, stanley_steer_rad
from twopoint.control.steering import (
    ServoPrecomp,
    SteeringGainConfig,
    SteeringMap,
    steering_gain_rad,
    yaw_response,
)
from twopoint.control.tpvdcm import Tpvdcm, TpvdcmParams
from twopoint.control.vehicle_model import VehicleModelConfig
from twopoint.errors import TwopointError


# ----- configs (one file each in configs/controller/) -------------------------------------------
@dataclass
class ControllerConfig:
    """Base of the ``controller`` group: ``_target_`` is the class, ``name`` the command sender."""

    _target_: str = MISSING
    name: str = MISSING


@dataclass
class TpvdcmControllerConfig(ControllerConfig):
    """The driver model (Table I), its discretisation and the torque -> wheel angle gain."""

    _target_: str = "twopoint.control.controllers.TpvdcmController"
    name: str = "tpvdcm"
    model: TpvdcmParams = field(default_factory=TpvdcmParams)
    discretization: str = "foh"  # the angles are samples of a continuously changing pose
    steering: SteeringGainConfig = field(default_factory=SteeringGainConfig)


@dataclass
class PurePursuitControllerConfig(ControllerConfig):
    _target_: str = "twopoint.control.controllers.PurePursuitController"
    name: str = "pure_pursuit"
    params: PurePursuitConfig = field(default_factory=PurePursuitConfig)


@dataclass
class StanleyControllerConfig(ControllerConfig):
    _target_: str = "twopoint.control.controllers.StanleyController"
    name: str = "stanley"
    params: StanleyConfig = field(default_factory=StanleyConfig)


# ----- the interface -------------------------------------------------------------------------------
class Controller(ABC):
    """Steering law + steering map + speed PID; see the module docstring."""

    def __init__(
        self,
        name: str,
        *,
        vehicle: VehicleModelConfig,
        dt_s: float,
        speed_mps: float,
        speed_pid: SpeedPidConfig,
        gain_rad_per_torque: float = 0.0,
    ) -> None:
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise TwopointError(f"control period {dt_s} s: must be positive")
        self.name = name
        self.vehicle = vehicle
        self.dt_s = dt_s
        self.speed_mps = speed_mps
        self.steer_map = SteeringMap(
            vehicle.max_steer_deg,
            vehicle.servo_rate_rps,
            dt_s,
            gain_rad_per_torque,
            vehicle.steering_gain,
            vehicle.steering_offset_rad,
        )
        self.pid = SpeedPid(speed_pid)
        self.delay_s = (
            vehicle.actuation_delay_s
        )  # actuation delay assumed now (nominal, or estimated)
        self.torque = 0.0  # the driver model's last output (0 for the geometric baselines)
        self.delta_rad = 0.0  # the last wheel angle asked for (before saturation)

    @abstractmethod
    def wheel_angle_rad(self, features: Features, speed_mps: float) -> float:
        """The front-wheel angle (rad, left positive) this law wants now."""

    def step(self, features: Features, speed_mps: float, t_ns: int) -> ChassisCommand:
        """The command for this tick (``speed_mps``: measured wheel speed, nan if none yet)."""
        v = speed_mps if math.isfinite(speed_mps) else 0.0
        self.delta_rad = self.wheel_angle_rad(features, v)
        steering = self.steer_map.angle_to_command(self.delta_rad)
        self.sent(steering)
        throttle = self.pid.step(speed_mps, self.dt_s, self.speed_mps)
        return ChassisCommand(steering=steering, throttle=throttle, sender=self.name)

    def sent(self, steering: float) -> None:  # noqa: B027 (a hook: most laws need no state)
        """Hook: the steering command actually sent this tick."""

    def set_actuation_delay(self, delay_s: float) -> None:
        """A new estimate of the actuation delay (s) for the compensation."""
        self.delay_s = delay_s

    def prediction_horizon_s(self) -> float:
        """How far past the tick the pose should be predicted: actuation, half the hold, the servo."""
        return self.delay_s + 0.5 * self.dt_s + self.vehicle.servo_tau_s

    def steady_yaw_rate(self, speed_mps: float) -> tuple[float, float] | None:
        """(yaw rate the commanded wheel settles to (rad/s), chassis yaw lag (s)), if modelled."""
        return None

    def info(self) -> dict[str, Any]:
        """Figures of the controller for the run's metrics."""
        return {"controller": self.name}


class TpvdcmController(Controller):
    """The two-point visual driver control model steering AutoRally (docs/steering.md)."""

    def __init__(
        self,
        name: str,
        model: TpvdcmParams,
        discretization: str,
        steering: SteeringGainConfig,
        *,
        vehicle: VehicleModelConfig,
        dt_s: float,
        speed_mps: float,
        speed_pid: SpeedPidConfig,
        features: CenterlineFeatureConfig,
    ) -> None:
        self.yaw = yaw_response(vehicle, speed_mps)
        self.understeer = self.yaw.understeer_factor if steering.understeer else 1.0
        gain = steering.gain_rad_per_torque or steering.gain_scale * self.understeer * (
            steering_gain_rad(
                vehicle.wheelbase_m,
                features.near_m,
                features.far_m,
                model.K_a,
                model.K_c,
                steering.gain_radius_m,
            )
        )
        super().__init__(
            name,
            vehicle=vehicle,
            dt_s=dt_s,
            speed_mps=speed_mps,
            speed_pid=speed_pid,
            gain_rad_per_torque=gain,
        )
        self.cfg = steering
        self.model = Tpvdcm(model, dt_s, discretization)
        self.precomp = (
            ServoPrecomp(
                vehicle.servo_tau_s, dt_s, vehicle.actuation_delay_s, vehicle.servo_rate_rps
            )
            if steering.servo_precomp
            else None
        )
        self.hold_near = self.hold_far = 0.0

    def wheel_angle_rad(self, features: Features, speed_mps: float) -> float:
        # an invalid (lost or unclear) feature holds the last valid angle
        if features.near.valid:
            self.hold_near = features.near.theta_rad
        if features.far.valid:
            self.hold_far = features.far.theta_rad
        self.torque = self.model.step(self.hold_near, self.hold_far)
        delta = self.steer_map.torque_to_angle(self.torque)
        return self.precomp.angle(delta) if self.precomp is not None else delta

    def sent(self, steering: float) -> None:
        if self.precomp is not None:
            self.precomp.sent(self.steer_map.command_to_angle(steering))

    def prediction_horizon_s(self) -> float:
        # servo: inverted by the pre-compensation; chassis yaw lag: predicted by the yaw model
        servo = 0.0 if self.precomp is not None else self.vehicle.servo_tau_s
        chassis = self.yaw.lag_s if self.steady_yaw_rate(self.speed_mps) is not None else 0.0
        return self.delay_s + 0.5 * self.dt_s + servo + chassis

    def set_actuation_delay(self, delay_s: float) -> None:
        super().set_actuation_delay(delay_s)
        if self.precomp is not None:
            self.precomp.set_delay(delay_s)

    def steady_yaw_rate(self, speed_mps: float) -> tuple[float, float] | None:
        if self.precomp is None or not self.cfg.predict_through_steering:
            return None
        wheel = self.precomp.wheel_at_command()
        r_ss = speed_mps * math.tan(wheel) / (self.vehicle.wheelbase_m * self.yaw.understeer_factor)
        return r_ss, self.yaw.lag_s

    def info(self) -> dict[str, Any]:
        return {
            "controller": self.name,
            "steering_gain_rad_per_torque": self.steer_map.gain,
            "steering_gain_scale": self.cfg.gain_scale,
            "understeer_factor": self.understeer,
            "servo_precomp": self.precomp is not None,
            "predict_through_steering": self.steady_yaw_rate(self.speed_mps) is not None,
        }


def _need_path(features: Features, name: str) -> tuple[float, float, float]:
    if features.pose is None or features.path is None:
        raise TwopointError(
            f"controller={name}: needs a pose and a centerline (feature source 'centerline')"
        )
    return features.pose


class PathController(Controller):
    """A geometric baseline on the centerline: its law's ``params`` and the vehicle's axles."""

    def __init__(
        self,
        name: str,
        params: PurePursuitConfig | StanleyConfig,
        *,
        vehicle: VehicleModelConfig,
        dt_s: float,
        speed_mps: float,
        speed_pid: SpeedPidConfig,
        features: CenterlineFeatureConfig | None = None,
    ) -> None:
        super().__init__(name, vehicle=vehicle, dt_s=dt_s, speed_mps=speed_mps, speed_pid=speed_pid)
        self.params = params


class PurePursuitController(PathController):
    """Pure pursuit on the centerline (a baseline)."""

    def wheel_angle_rad(self, features: Features, speed_mps: float) -> float:
        x, y, yaw = _need_path(features, self.name)
        v = self.vehicle
        return pursuit_steer_rad(
            features.path, x, y, yaw, speed_mps, self.params, v.lr_m, v.wheelbase_m
        )


class StanleyController(PathController):
    """Stanley steering on the centerline (a baseline)."""

    def wheel_angle_rad(self, features: Features, speed_mps: float) -> float:
        x, y, yaw = _need_path(features, self.name)
        return stanley_steer_rad(
            features.path, x, y, yaw, speed_mps, self.params, self.vehicle.lf_m
        )
