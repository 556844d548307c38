"""The closed loop: the simulated car, its sensors, the localizer and a controller at 40 Hz.

Each control tick at time t (a multiple of 1/rate_hz from the rig's t0):

1. the pose is the localizer's latest estimate (``OnlineEstimator.latest()``: the last optimised
   state predicted with the IMU up to the last IMU message received, i.e. <= t); before it is
   initialised the car stays braked at rest, then rolls straight; ``pose_source=ground_truth``
   uses the rig's true pose at t instead (debugging only);
2. theta_near / theta_far from that pose and the SURVEYED centerline (never the true track);
   optional sensing noise and frame drops (a dropped or invalid frame holds the last valid angle);
3. the controller (TPVDCM, pure pursuit or Stanley) gives a wheel angle, the steering map a
   command; the speed PID gives the throttle from the last /wheelSpeeds message;
4. the command reaches the chassis ``actuation_delay_s`` after t (compute + serial link; the
   previous command holds until then) and is applied until the next tick.

Latency compensation: the driver model should see only its own delay T_P, as a human does, not
T_P plus the robot's. The machine's lag is removed in three places (see control/steering.py for the
margin they buy):

- the servo's first-order lag is inverted by :class:`~twopoint.control.steering.ServoPrecomp`
  (TPVDCM only): the command is chosen so that the modelled wheel is at the driver's angle at the
  next tick;
- the pose of step 1 is carried forward (:class:`PoseSource`) from its stamp (its age, <= 5 ms)
  past the tick by the rest of the machine's delay: the actuation delay, half a control period
  (the hold) and the chassis's yaw lag (tyres and yaw inertia, ``yaw_response``: 38 ms at 4 m/s),
  0.0555 s at the defaults (``predict_s`` < 0), plus ``localizer_lag_s`` for a localizer whose heading lags its stamp (the online
  estimator's does not, measured in this loop);
- over that horizon the yaw rate is predicted THROUGH THE COMMANDED STEERING: it relaxes with the
  chassis's lag from the gyro's rate to the steady rate ``v tan(delta) / (L (1 + K_us v^2))`` of the
  modelled wheel angle, instead of being held constant.

Pure pursuit and Stanley keep the simpler compensation (no servo inversion: the horizon includes
the servo's 40 ms instead of the chassis's lag, at constant yaw rate).

The true track only scores the run (:mod:`twopoint.control.metrics`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from twopoint.control.features import CenterlineFeatureConfig, centerline_features, wrap_pi
from twopoint.control.pursuit import PurePursuitConfig, pursuit_steer_rad
from twopoint.control.speed import SpeedPid, SpeedPidConfig
from twopoint.control.stanley import StanleyConfig, stanley_steer_rad
from twopoint.control.steering import (
    ServoPrecomp,
    SteeringMap,
    SteeringMapConfig,
    steering_gain_rad,
    yaw_response,
)
from twopoint.control.tpvdcm import Tpvdcm, TpvdcmParams
from twopoint.errors import TwopointError
from twopoint.sim.rig import CarRig, InitialState
from twopoint.sim.sensors import SensorConfig
from twopoint.sim.track import Track
from twopoint.sim.vehicle import ChassisCommand, VehicleParams

CONTROLLERS = ("tpvdcm", "pure_pursuit", "stanley")
TOPIC_POSE_ESTIMATE = "/pose_estimate"


@dataclass
class PerturbConfig:
    """Sensing imperfections added to the angles (for robustness runs)."""

    noise_deg: float = 0.0  # sigma of white noise added to theta_near and theta_far
    drop_fraction: float = 0.0  # fraction of control frames whose features are lost


@dataclass
class TimingConfig:
    """When things happen in the loop (s)."""

    rate_hz: float = 40.0
    actuation_delay_s: float = 0.005  # command reaches the chassis this long after the tick
    rest_s: float = 1.5  # braked at rest first, as the simulated drivers (the localizer inits)
    predict_s: float = -1.0  # latency compensation past the tick (PoseSource); < 0: the machine's
    localizer_lag_s: float = 0.0  # heading lag of the online pose (s), if it has one (online only)
    start_s_m: float = -1.0  # arc length of the start on the true track; < 0: straightest part


@dataclass
class LoopConfig:
    """Everything the closed loop needs beyond the two tracks (``twopoint drive`` extends it)."""

    controller: str = "tpvdcm"  # tpvdcm | pure_pursuit | stanley
    laps: int = 5
    speed: float = 4.0  # target speed, m/s
    duration_s: float = 0.0  # > 0: stop after this much sim time instead of after ``laps``
    pose_source: str = "online"  # online | ground_truth (debugging only)
    max_time_factor: float = 2.0  # give up after factor * laps * length / speed (+ 20 s)
    progress: bool = True
    timing: TimingConfig = field(default_factory=TimingConfig)
    discretization: str = "foh"
    tpvdcm: TpvdcmParams = field(default_factory=TpvdcmParams)
    features: CenterlineFeatureConfig = field(default_factory=CenterlineFeatureConfig)
    steering: SteeringMapConfig = field(default_factory=SteeringMapConfig)
    speed_pid: SpeedPidConfig = field(default_factory=SpeedPidConfig)
    stanley: StanleyConfig = field(default_factory=StanleyConfig)
    pure_pursuit: PurePursuitConfig = field(default_factory=PurePursuitConfig)
    perturb: PerturbConfig = field(default_factory=PerturbConfig)


@dataclass
class Trace:
    """Per-tick log of a run (arrays of equal length; SI units, angles in rad)."""

    columns: tuple[str, ...] = (
        "t_s",
        "x_m",
        "y_m",
        "yaw_rad",
        "vx_mps",
        "est_x_m",
        "est_y_m",
        "est_yaw_rad",
        "theta_near_rad",
        "theta_far_rad",
        "near_valid",
        "far_valid",
        "torque",
        "delta_rad",
        "steering",
        "throttle",
        "wheel_speed_mps",
        "pose_age_s",
        "driving",
        "pose_err_m",
        "yaw_err_rad",
    )
    rows: list[tuple[float, ...]] = field(default_factory=list)

    def array(self, name: str) -> np.ndarray:
        i = self.columns.index(name)
        return np.array([r[i] for r in self.rows], dtype=float)


@dataclass
class LoopResult:
    trace: Trace
    gain_rad_per_torque: float
    estimator_init_s: float  # sim time at which the pose first became available (nan: never)
    laps_done: int
    wall_s: float = 0.0
    stats: dict[str, Any] = field(default_factory=dict)


def straightest_s(track: Track) -> float:
    """Arc length of the straightest point (smallest |curvature|, averaged over 3 m)."""
    k = np.abs(track.curvature(track.s_m))
    n = max(1, round(3.0 / track.spacing_m))
    smooth = np.convolve(np.r_[k[-n:], k, k[:n]], np.ones(n) / n, mode="same")[n:-n]
    return float(track.s_m[int(np.argmin(smooth))])


def _planar(world_T_base: np.ndarray) -> tuple[float, float, float]:
    T = np.asarray(world_T_base)
    return float(T[0, 3]), float(T[1, 3]), math.atan2(float(T[1, 0]), float(T[0, 0]))


@dataclass(frozen=True)
class PoseReading:
    """An estimate at its own stamp (ENU, m, rad) and its prediction to the command time."""

    t_ns: int
    x_m: float
    y_m: float
    yaw_rad: float
    pred_x_m: float
    pred_y_m: float
    pred_yaw_rad: float


class PoseSource:
    """The pose the controller sees: the online localizer's latest estimate, or ground truth.

    With ``predict_s > 0`` the pose is carried forward from its own stamp to ``t + predict_s``
    (the time the command takes effect) at the estimate's velocity and a yaw rate ``r``: the gyro's
    last one, or, with ``steer_model`` set (a function of the speed returning the steady yaw rate of
    the modelled wheel angle and the chassis's yaw lag T), the mean over the horizon h of a rate
    relaxing from the gyro's r0 to that r_ss: ``r_ss + (r0 - r_ss) T/h (1 - exp(-h/T))``. Latency
    compensation for the machine's part of the loop delay, so that the delay the driver model sees
    is its own T_P.
    """

    def __init__(
        self, kind: str, rig: CarRig, estimator: Any | None, predict_s: float = 0.0
    ) -> None:
        if kind not in ("online", "ground_truth"):
            raise TwopointError(f"pose_source={kind}: expected online or ground_truth")
        if kind == "online" and estimator is None:
            raise TwopointError("pose_source=online needs an OnlineEstimator")
        self.kind, self.rig, self.est = kind, rig, estimator
        self.predict_s = predict_s
        self.gyro_z = 0.0
        self.steer_model: Callable[[float], tuple[float, float]] | None = None

    def feed(self, messages: list[tuple[str, int, Any]]) -> None:
        for topic, t_ns, m in messages:
            if topic == "/imu/imu":
                self.gyro_z = float(m.angular_velocity.z)
            if self.est is not None:
                self.est.add(topic, t_ns, m)

    def latest(self) -> PoseReading | None:
        """The latest pose and its prediction, or None before the localizer is initialised."""
        if self.kind == "ground_truth":
            s = self.rig.vehicle.s
            x, y, yaw, vx, vy, r = s[0], s[1], s[2], s[3], s[4], s[5]
            c, sn = math.cos(yaw), math.sin(yaw)
            t_ns, vxw, vyw = self.rig.t_ns, vx * c - vy * sn, vx * sn + vy * c
        else:
            p = self.est.latest()
            if p is None:
                return None
            x, y, yaw = _planar(p.world_T_base)
            t_ns, r = int(p.t_ns), self.gyro_z
            vxw, vyw = float(p.velocity_world[0]), float(p.velocity_world[1])
        h = self.predict_s + (self.rig.t_ns - t_ns) * 1e-9 if self.predict_s > 0 else 0.0
        if self.steer_model is not None and h > 0.0:
            # through the commanded steering: the yaw rate relaxes (lag T) from the measured one to
            # the steady rate of the modelled wheel angle; r is its mean over the horizon
            r_ss, lag = self.steer_model(math.hypot(vxw, vyw))
            r = r_ss + (r - r_ss) * lag / h * (1.0 - math.exp(-h / lag)) if lag > 0 else r_ss
        # constant speed and turn rate over the horizon (second order)
        px = x + vxw * h - 0.5 * r * vyw * h * h
        py = y + vyw * h + 0.5 * r * vxw * h * h
        return PoseReading(t_ns, x, y, yaw, px, py, yaw + r * h)


def run_loop(
    true_track: Track,
    centerline: Track,
    cfg: LoopConfig,
    seed: int,
    vehicle: VehicleParams | None = None,
    sensors: SensorConfig | None = None,
    estimator_factory: Callable[[], Any] | None = None,
    sink: Callable[[str, int, Any], None] | None = None,
) -> LoopResult:
    """Drive ``cfg.laps`` laps (or ``cfg.duration_s``); every message goes to ``sink`` if given."""
    import time

    if cfg.controller not in CONTROLLERS:
        raise TwopointError(
            f"controller={cfg.controller}: expected one of {', '.join(CONTROLLERS)}"
        )
    if cfg.timing.rate_hz <= 0:
        raise TwopointError(f"rate_hz={cfg.timing.rate_hz}: must be positive")
    vehicle = vehicle or VehicleParams()
    sensors = sensors or SensorConfig()
    dt = 1.0 / cfg.timing.rate_hz
    if not 0.0 <= cfg.timing.actuation_delay_s < dt:
        raise TwopointError(
            f"actuation_delay_s={cfg.timing.actuation_delay_s}: must be in [0, {dt})"
        )
    root = np.random.default_rng(seed)
    g_sim, g_noise = root.spawn(2)
    s0 = straightest_s(true_track) if cfg.timing.start_s_m < 0 else float(cfg.timing.start_s_m)
    rig = CarRig(true_track, vehicle, sensors, g_sim, InitialState.on_track(true_track, s0))
    est = estimator_factory() if (cfg.pose_source == "online" and estimator_factory) else None
    # the machine's share of the loop delay: actuation, the hold of a 40 Hz command (half a period
    # on average), the steering servo's lag and the online pose's heading lag; the TPVDCM's own
    # delay T_P is not compensated
    lag = cfg.timing.localizer_lag_s if cfg.pose_source == "online" else 0.0
    yr = yaw_response(vehicle, cfg.speed)
    precompensated = cfg.steering.servo_precomp and cfg.controller == "tpvdcm"
    through_steering = precompensated and cfg.steering.predict_through_steering
    servo = 0.0 if precompensated else vehicle.servo_tau_s
    chassis = yr.lag_s if through_steering else 0.0  # the yaw model predicts over it
    machine = cfg.timing.actuation_delay_s + 0.5 * dt + servo + chassis + lag
    predict = cfg.timing.predict_s if cfg.timing.predict_s >= 0 else machine
    pose_src = PoseSource(cfg.pose_source, rig, est, predict)

    model = Tpvdcm(cfg.tpvdcm, dt, cfg.discretization)
    fc = cfg.features
    understeer = yr.understeer_factor if cfg.steering.understeer else 1.0
    gain = cfg.steering.gain_rad_per_torque or cfg.steering.gain_scale * understeer * (
        steering_gain_rad(
            vehicle.wheelbase_m,
            fc.near_m,
            fc.far_m,
            cfg.tpvdcm.K_a,
            cfg.tpvdcm.K_c,
            cfg.steering.gain_radius_m,
        )
    )
    steer_map = SteeringMap(cfg.steering, gain, dt)
    precomp = (
        ServoPrecomp(vehicle.servo_tau_s, dt, cfg.timing.actuation_delay_s, vehicle.servo_rate_rps)
        if precompensated
        else None
    )
    if precomp is not None and through_steering:
        wb = vehicle.wheelbase_m

        def _steer_model(v: float) -> tuple[float, float]:
            return v * math.tan(precomp.wheel_at_command()) / (wb * yr.understeer_factor), yr.lag_s

        pose_src.steer_model = _steer_model
    pid = SpeedPid(cfg.speed_pid)
    sender = cfg.controller
    noise = math.radians(cfg.perturb.noise_deg)

    L = true_track.length_m
    t_max = (
        cfg.duration_s
        if cfg.duration_s > 0
        else (cfg.timing.rest_s + 20.0 + cfg.max_time_factor * cfg.laps * L / max(cfg.speed, 0.1))
    )
    n_ticks = int(math.ceil(t_max / dt))
    trace = Trace()
    prog, s_prev, was_driving = 0.0, s0, False
    hold_near = hold_far = 0.0
    wheel_speed = float("nan")
    prev_cmd = ChassisCommand(sender=sender, front_brake=1.0)
    init_s = float("nan")
    laps_done = 0
    pose_ages: list[float] = []
    wall0 = time.perf_counter()
    bar = tqdm(total=n_ticks, desc=f"drive {sender}", unit="tick", disable=not cfg.progress)
    for _ in range(n_ticks):
        t_ns = rig.t_ns
        t_s = rig.step_i * rig.dt_ns * 1e-9
        st = rig.vehicle.s
        pose = pose_src.latest()
        resting = t_s < cfg.timing.rest_s
        driving = pose is not None and not resting
        if pose is not None and math.isnan(init_s):
            init_s = t_s
        near = far = float("nan")
        near_ok = far_ok = False
        torque = delta = 0.0
        if driving:
            ex, ey, eyaw = pose.pred_x_m, pose.pred_y_m, pose.pred_yaw_rad
            pose_ages.append((t_ns - pose.t_ns) * 1e-9)
            fn, ff = centerline_features(centerline, ex, ey, eyaw, fc)
            near, far, near_ok, far_ok = fn.theta_rad, ff.theta_rad, fn.valid, ff.valid
            dropped = cfg.perturb.drop_fraction > 0 and g_noise.random() < cfg.perturb.drop_fraction
            if noise > 0:
                near += noise * float(g_noise.standard_normal())
                far += noise * float(g_noise.standard_normal())
            if near_ok and not dropped:
                hold_near = near
            if far_ok and not dropped:
                hold_far = far
            v = wheel_speed if math.isfinite(wheel_speed) else 0.0
            if cfg.controller == "tpvdcm":
                torque = model.step(hold_near, hold_far)
                delta = steer_map.torque_to_angle(torque)
                if precomp is not None:
                    delta = precomp.angle(delta)
            elif cfg.controller == "pure_pursuit":
                delta = pursuit_steer_rad(centerline, ex, ey, eyaw, v, cfg.pure_pursuit)
            else:
                delta = stanley_steer_rad(centerline, ex, ey, eyaw, v, cfg.stanley)
            steering = steer_map.angle_to_command(delta)
            if precomp is not None:
                precomp.sent(-steering * steer_map.max_steer_rad)
            throttle = pid.step(wheel_speed, dt, cfg.speed)
            cmd = ChassisCommand(steering=steering, throttle=throttle, sender=sender)
        elif resting or pose is None and t_s < cfg.timing.rest_s + 0.5:
            cmd = ChassisCommand(sender=sender, front_brake=1.0)
        else:  # rolling straight and slowly until the localizer has a heading
            throttle = pid.step(wheel_speed, dt, min(1.5, cfg.speed))
            cmd = ChassisCommand(steering=0.0, throttle=throttle, sender=sender)
        msgs: list[tuple[str, int, Any]] = []
        if cfg.timing.actuation_delay_s > 0:
            early = rig.step(prev_cmd, cfg.timing.actuation_delay_s)
            msgs.extend(m for m in early if not m[0].endswith("/chassisCommand"))
            msgs.extend(rig.step(cmd, dt - cfg.timing.actuation_delay_s))
        else:
            msgs.extend(rig.step(cmd, dt))
        prev_cmd = cmd
        for topic, _, m in msgs:
            if topic == "/wheelSpeeds":
                wheel_speed = 0.25 * (m.lfSpeed + m.rfSpeed + m.lbSpeed + m.rbSpeed)
        pose_src.feed(msgs)
        if sink is not None:
            for topic, tm, m in msgs:
                sink(topic, tm, m)
            if pose is not None and cfg.pose_source == "online":
                sink(TOPIC_POSE_ESTIMATE, pose.t_ns, _pose_msg(pose))
        ex_, ey_, eyaw_ = (pose.x_m, pose.y_m, pose.yaw_rad) if pose else (np.nan,) * 3
        pos_err = yaw_err = np.nan
        if pose is not None:  # against the truth at the estimate's own stamp
            tx, ty, tyaw = _planar(rig.world_T_base_at(pose.t_ns))
            pos_err = math.hypot(pose.x_m - tx, pose.y_m - ty)
            yaw_err = wrap_pi(pose.yaw_rad - tyaw)
        trace.rows.append(
            (
                t_s,
                st[0],
                st[1],
                st[2],
                st[3],
                ex_,
                ey_,
                eyaw_,
                near,
                far,
                float(near_ok),
                float(far_ok),
                torque,
                delta,
                cmd.steering,
                cmd.throttle,
                wheel_speed,
                (t_ns - pose.t_ns) * 1e-9 if pose is not None else np.nan,
                float(driving),
                pos_err,
                yaw_err,
            )
        )
        # progress along the TRUE track since the controller took over (stop condition only)
        s_now = float(true_track.project(np.array([[st[0], st[1]]])).s_m[0])
        if driving and was_driving:
            prog += (s_now - s_prev + L / 2.0) % L - L / 2.0
        s_prev, was_driving = s_now, driving
        laps_done = int(prog // L)
        bar.update(1)
        if cfg.duration_s <= 0 and laps_done >= cfg.laps:
            break
    bar.total = bar.n  # the loop stops when the laps are done, before the time cap
    bar.refresh()
    bar.close()
    if cfg.duration_s <= 0 and laps_done < cfg.laps:
        raise TwopointError(
            f"drive: only {laps_done} of {cfg.laps} laps in {t_max:.0f} s of sim time "
            f"(controller={cfg.controller}); the car is stuck or off the track"
        )
    ages = np.array(pose_ages) if pose_ages else np.array([np.nan])
    return LoopResult(
        trace=trace,
        gain_rad_per_torque=gain,
        estimator_init_s=init_s,
        laps_done=laps_done,
        wall_s=time.perf_counter() - wall0,
        stats={
            "pose_age_mean_s": float(np.mean(ages)),
            "pose_age_max_s": float(np.max(ages)),
            "predict_s": predict,
            "understeer_factor": understeer,
            "servo_precomp": precomp is not None,
            "predict_through_steering": pose_src.steer_model is not None,
        },
    )


def _pose_msg(pose: PoseReading) -> Any:
    """nav_msgs/Odometry of the estimate the controller used, at its own stamp (/pose_estimate)."""
    from twopoint.bags import odometry

    half = 0.5 * pose.yaw_rad
    return odometry(
        pose.t_ns, (pose.x_m, pose.y_m, 0.095), (0.0, 0.0, math.sin(half), math.cos(half))
    )
