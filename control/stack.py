"""The car-side driving stack: the messages a ROS node on the car receives in, a command per tick out.

``CarStack.receive(topic, t_ns, msg)`` takes what the car's sensors publish (IMU, GPS, wheel
speeds, chassis state, camera); ``CarStack.tick(t_ns)`` runs one 40 Hz control step:

1. the pose: the localizer's latest estimate, predicted past the tick by the controller's share
   of the machine's lag (:mod:`twopoint.control.prediction`); before it is initialised the car
   stays braked, then rolls straight and slowly until the localizer has a heading;
2. the features from the pluggable feature source (the surveyed centerline today; the lane net
   and the detector next);
3. the controller's command (steering law, steering map, speed PID on the wheel speeds).

The stack holds no simulator object: its parameters come from its own config (:class:`CarConfig`,
the vehicle model of :mod:`twopoint.control.vehicle_model`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from twopoint.autorally import TOPIC_IMU, TOPIC_WHEELS, ChassisCommand
from twopoint.control.controllers import Controller
from twopoint.control.delay_estimation import DelayEstimationConfig, DelayEstimator
from twopoint.control.features import (
    CenterlineFeatureConfig,
    Feature,
    Features,
    centerline_features,
)
from twopoint.control.prediction import Estimator, PoseReading, predict_pose
from twopoint.control.speed import SpeedPidConfig
from twopoint.control.steering import yaw_response
from twopoint.control.vehicle_model import VehicleModelConfig
from twopoint.errors import TwopointError
from twopoint.track import Track


@dataclass
class CarConfig:
    """Everything the car-side stack is told (its own figures, not the simulator's)."""

    rate_hz: float = 40.0  # control rate
    rest_s: float = 1.5  # braked at rest first, while the localizer initialises
    predict_s: float = -1.0  # pose prediction past the tick (s); < 0: the controller's machine lag
    localizer_lag_s: float = 0.0  # heading lag of the online pose behind its stamp, if any
    vehicle: VehicleModelConfig = field(default_factory=VehicleModelConfig)
    speed_pid: SpeedPidConfig = field(default_factory=SpeedPidConfig)
    features: CenterlineFeatureConfig = field(default_factory=CenterlineFeatureConfig)
    delay_estimation: DelayEstimationConfig = field(default_factory=DelayEstimationConfig)


def build_controller(controller: Any, car: CarConfig, speed_mps: float) -> Controller:
    """The controller of a ``controller`` group config (its ``_target_``) with the car's own
    vehicle model, control period, speed PID and look-ahead distances, holding ``speed_mps``."""
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    if not (car.rate_hz > 0 and math.isfinite(car.rate_hz)):
        raise TwopointError(f"car.rate_hz={car.rate_hz}: must be positive")
    try:
        return instantiate(
            controller,
            _convert_="object",
            vehicle=car.vehicle,
            dt_s=1.0 / car.rate_hz,
            speed_mps=speed_mps,
            speed_pid=car.speed_pid,
            features=car.features,
        )
    except InstantiationException as exc:  # the controller's own refusal, not Hydra's 4 lines
        if isinstance(exc.__cause__, TwopointError):
            raise exc.__cause__ from None
        raise


class FeatureSource(Protocol):
    """Turns what the car sees into :class:`Features` (``receive`` sees every message first)."""

    def receive(self, topic: str, t_ns: int, msg: Any) -> None: ...

    def features(self, t_ns: int, pose: PoseReading | None) -> Features: ...


class CenterlineSource:
    """Experiment 1: theta_near / theta_far from the predicted pose and a surveyed centerline."""

    def __init__(self, centerline: Track, cfg: CenterlineFeatureConfig) -> None:
        self.centerline, self.cfg = centerline, cfg

    def receive(self, topic: str, t_ns: int, msg: Any) -> None:
        return None

    def features(self, t_ns: int, pose: PoseReading | None) -> Features:
        if pose is None:
            return Features(Feature.invalid(), Feature.invalid())
        x, y, yaw = pose.pred_x_m, pose.pred_y_m, pose.pred_yaw_rad
        near, far = centerline_features(self.centerline, x, y, yaw, self.cfg)
        return Features(near, far, (x, y, yaw), self.centerline)


@dataclass(frozen=True)
class _Origin:
    """A pose estimate at the origin of its own frame (for :meth:`CarStack.relative_motion`)."""

    t_ns: int
    world_T_base: np.ndarray
    velocity_world: np.ndarray


@dataclass(frozen=True)
class Tick:
    """What one control step saw and did (for logs and plots)."""

    t_ns: int
    command: ChassisCommand
    driving: bool
    pose: PoseReading | None
    features: Features | None
    wheel_speed_mps: float
    torque: float
    delta_rad: float


class CarStack:
    """See the module docstring."""

    def __init__(
        self,
        cfg: CarConfig,
        controller: Controller,
        features: FeatureSource,
        estimator: Estimator | None,
    ) -> None:
        if not cfg.rate_hz > 0:
            raise TwopointError(f"car.rate_hz={cfg.rate_hz}: must be positive")
        self.cfg = cfg
        self.controller = controller
        self.source = features
        self.estimator = estimator
        self.dt_s = 1.0 / cfg.rate_hz
        yr = yaw_response(cfg.vehicle, controller.speed_mps)
        self.delay = DelayEstimator(
            cfg.delay_estimation,
            self.dt_s,
            cfg.vehicle.actuation_delay_s,
            cfg.vehicle.servo_tau_s,
            cfg.vehicle.wheelbase_m,
            yr.understeer_factor,
            yr.lag_s,
        )
        self.gyro_z_rps = 0.0
        self.gyro_t_ns: int | None = None
        self.wheel_speed_mps = float("nan")
        self.t0_ns: int | None = None
        self.initialised_ns: int | None = None

    def receive(self, topic: str, t_ns: int, msg: Any) -> None:
        """One message as the car's ROS node receives it (bag/record time ``t_ns``)."""
        if topic == TOPIC_IMU:
            self.gyro_z_rps = float(msg.angular_velocity.z)
            self.gyro_t_ns = t_ns
        elif topic == TOPIC_WHEELS:
            self.wheel_speed_mps = 0.25 * (msg.lfSpeed + msg.rfSpeed + msg.lbSpeed + msg.rbSpeed)
        self.source.receive(topic, t_ns, msg)
        if self.estimator is not None:
            self.estimator.add(topic, t_ns, msg)

    @property
    def rest_s(self) -> float:
        """Braked at rest this long after the first tick (s)."""
        return self.cfg.rest_s

    @property
    def horizon_s(self) -> float:
        """How far past the tick the pose is predicted now (s)."""
        if self.cfg.predict_s >= 0:
            return self.cfg.predict_s
        return self.controller.prediction_horizon_s() + self.cfg.localizer_lag_s

    def pose(self, t_ns: int) -> PoseReading | None:
        """The latest estimate and its prediction to the command time, or None before init."""
        if self.estimator is None:
            return None
        est = self.estimator.latest()
        if est is None:
            return None
        c = self.controller
        return predict_pose(est, t_ns, self.horizon_s, self.gyro_z_rps, c.steady_yaw_rate)

    def tick(self, t_ns: int) -> Tick:
        """One control step at ``t_ns``."""
        if self.t0_ns is None:
            self.t0_ns = t_ns
        t_s = (t_ns - self.t0_ns) * 1e-9
        c = self.controller
        pose = self.pose(t_ns)
        located = pose is not None or self.estimator is None  # vision only: no pose needed
        if located and self.initialised_ns is None:
            self.initialised_ns = t_ns
        resting = t_s < self.cfg.rest_s
        driving = located and not resting
        feats: Features | None = None
        torque = delta = 0.0
        if driving:
            feats = self.source.features(t_ns, pose)
            cmd = c.step(feats, self.wheel_speed_mps, t_ns)
            torque, delta = c.torque, c.delta_rad
            wheel_cmd = c.steer_map.command_to_angle(cmd.steering)
            age = (t_ns - self.gyro_t_ns) * 1e-9 if self.gyro_t_ns is not None else 0.0
            d = self.delay.record(wheel_cmd, self.gyro_z_rps, self.wheel_speed_mps, age)
            if d != c.delay_s:
                c.set_actuation_delay(d)
        elif resting or not located and t_s < self.cfg.rest_s + 0.5:
            cmd = ChassisCommand(sender=c.name, front_brake=1.0)
        else:  # rolling straight and slowly until the localizer has a heading
            throttle = c.pid.step(self.wheel_speed_mps, self.dt_s, min(1.5, c.speed_mps))
            cmd = ChassisCommand(steering=0.0, throttle=throttle, sender=c.name)
        return Tick(t_ns, cmd, driving, pose, feats, self.wheel_speed_mps, torque, delta)

    def relative_motion(self, from_ns: int, t_ns: int) -> tuple[float, float, float]:
        """Where base_link will be when a command issued at ``t_ns`` acts, in its frame at ``from_ns``.

        (dx_m forward, dy_m left, dyaw_rad) over ``t_ns - from_ns`` plus the prediction horizon, at
        the measured wheel speed and the yaw rate model of :func:`predict_pose` (the gyro's last
        rate relaxing to the commanded wheel's); the vision features use it to carry what a late
        frame saw to the moment the command takes effect.
        """
        v = self.wheel_speed_mps if math.isfinite(self.wheel_speed_mps) else 0.0
        origin = _Origin(from_ns, np.eye(4), np.array([v, 0.0, 0.0]))
        p = predict_pose(
            origin, t_ns, self.horizon_s, self.gyro_z_rps, self.controller.steady_yaw_rate
        )
        return p.pred_x_m, p.pred_y_m, p.pred_yaw_rad

    def info(self) -> dict[str, Any]:
        """Figures of the stack for the run's metrics."""
        return {
            "predict_s": self.horizon_s,
            "estimated_actuation_delay_s": self.controller.delay_s,
            "delay_fits": self.delay.fits,
            **self.controller.info(),
        }
