"""The closed loop: the simulated car, its sensors and the car-side stack at 40 Hz.

Each control tick at time t (a multiple of 1/rate_hz from the rig's t0):

1. the car-side stack (:class:`twopoint.control.stack.CarStack`) gives a command from what it has
   received so far (pose from the online localizer, features, controller);
2. the command reaches the chassis after the world's actuation delay (``actuation.delay_s``,
   drawn per run; the previous command holds until then) through the steering mechanics
   (:mod:`twopoint.sim.actuation`);
3. the messages the car's sensors produced in [t, t + 1/rate) go to the stack, as a ROS node on the
   car would receive them. ``/ground_truth/state`` is withheld (the car has no such topic), except
   for ``pose_source=ground_truth`` (debugging), where a ground-truth "estimator" reads it.

Only the harness sees the simulator's state: it scores the run on the TRUE track
(:mod:`twopoint.experiments.metrics`) and logs the truth beside what the stack did. The stack's
parameters come from its own config; the world's actuation delay may differ from the one the
stack assumes (``car.vehicle.actuation_delay_s``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from twopoint.autorally import (
    AXLE_HEIGHT_M,
    TOPIC_GROUND_TRUTH,
    TOPIC_IMAGE_COMPRESSED,
    TOPIC_POSE_ESTIMATE,
    ChassisCommand,
)
from twopoint.bags import odometry
from twopoint.control.features import Feature, Features, wrap_pi
from twopoint.control.prediction import PoseReading
from twopoint.control.stack import CarStack, FeatureSource
from twopoint.errors import TwopointError
from twopoint.poses import odometry_pose, planar_of, quat_from_yaw
from twopoint.sim.car_identity import add_distractors, truth_record, world_car
from twopoint.sim.rig import CarRig, InitialState
from twopoint.sim.scenario import Car, build_cars
from twopoint.sim.terrain import Ground
from twopoint.sim.world import WorldConfig, sensor_config
from twopoint.track import Track

POSE_SOURCES = ("online", "ground_truth")


@dataclass
class PerturbConfig:
    """Sensing imperfections added to the angles (for robustness runs)."""

    noise_deg: float = 0.0  # sigma of white noise added to theta_near and theta_far
    drop_fraction: float = 0.0  # fraction of control frames whose features are lost
    # vision modes: fraction of camera frames lost on the way to the car's node (drawn per frame
    # from the run's seed; a lost frame is neither seen by the runtime nor written to the bag)
    frame_drop_fraction: float = 0.0


@dataclass
class LoopConfig:
    """How long the loop runs and what it shows the car-side stack."""

    laps: int = 5
    speed: float = 4.0  # target speed, m/s
    duration_s: float = 0.0  # > 0: stop after this much sim time instead of after ``laps``
    pose_source: str = "online"  # online | ground_truth (debugging only)
    max_time_factor: float = 2.0  # give up after factor * laps * length / speed (+ 20 s)
    ground_truth_to_car: bool = False  # also hand /ground_truth/state to the stack (tests only)
    start_s_m: float = -1.0  # arc length of the start on the true track; < 0: straightest part
    progress: bool = True
    perturb: PerturbConfig = field(default_factory=PerturbConfig)


class PerturbedSource:
    """A feature source with white angle noise and dropped frames (a dropped frame is invalid)."""

    def __init__(self, source: FeatureSource, cfg: PerturbConfig, rng: np.random.Generator) -> None:
        self.source, self.cfg, self.rng = source, cfg, rng
        self.noise_rad = math.radians(cfg.noise_deg)

    def receive(self, topic: str, t_ns: int, msg: Any) -> None:
        self.source.receive(topic, t_ns, msg)

    def features(self, t_ns: int, pose: PoseReading | None) -> Features:
        f = self.source.features(t_ns, pose)
        dropped = self.cfg.drop_fraction > 0 and self.rng.random() < self.cfg.drop_fraction
        near, far = f.near, f.far
        if self.noise_rad > 0:
            near = Feature(
                near.theta_rad + self.noise_rad * float(self.rng.standard_normal()), near.valid
            )
            far = Feature(
                far.theta_rad + self.noise_rad * float(self.rng.standard_normal()), far.valid
            )
        if dropped:
            near, far = Feature(near.theta_rad, False), Feature(far.theta_rad, False)
        return Features(near, far, f.pose, f.path)


@dataclass(frozen=True)
class GroundTruthPose:
    """Debugging "estimator": the simulator's /ground_truth/state as the pose (never on the car)."""

    t_ns: int
    world_T_base: np.ndarray
    velocity_world: np.ndarray


class GroundTruthEstimator:
    """Reads /ground_truth/state; ``latest()`` is the last one (pose_source=ground_truth only)."""

    def __init__(self) -> None:
        self._last: GroundTruthPose | None = None

    def add(self, topic: str, t_ns: int, msg: Any) -> None:
        if topic != TOPIC_GROUND_TRUTH:
            return
        self._last = GroundTruthPose(t_ns, *odometry_pose(msg))

    def latest(self) -> GroundTruthPose | None:
        return self._last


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
        "lead_x_m",
        "lead_y_m",
    )
    rows: list[tuple[float, ...]] = field(default_factory=list)

    def array(self, name: str) -> np.ndarray:
        i = self.columns.index(name)
        return np.array([r[i] for r in self.rows], dtype=float)


def straightest_s(track: Track) -> float:
    """Arc length of the straightest point (smallest |curvature|, averaged over 3 m)."""
    k = np.abs(track.curvature(track.s_m))
    n = max(1, round(3.0 / track.spacing_m))
    smooth = np.convolve(np.r_[k[-n:], k, k[:n]], np.ones(n) / n, mode="same")[n:-n]
    return float(track.s_m[int(np.argmin(smooth))])


@dataclass
class LoopResult:
    """A run's per-tick trace, the commands the stack sent and its bookkeeping."""

    trace: Trace
    estimator_init_s: float  # sim time at which the pose first became available (nan: never)
    laps_done: int
    commands: list[ChassisCommand] = field(default_factory=list)  # one per tick, as sent
    wall_s: float = 0.0
    stats: dict[str, Any] = field(default_factory=dict)
    truth: dict[str, Any] = field(default_factory=dict)  # the car as drawn (sim/car_identity.py)


def run_loop(
    true_track: Track,
    stack: CarStack,
    world: WorldConfig,
    cfg: LoopConfig,
    seed: int,
    sink: Callable[[str, int, Any], None] | None = None,
    scene: str = "",
) -> LoopResult:
    """Drive ``cfg.laps`` laps (or ``cfg.duration_s``); every message goes to ``sink`` if given.

    ``scene``: "" (no camera: centerline mode), ``solo`` (the car's camera renders the track) or
    ``follow`` (a leading car driven by the simulated human driver starts ahead; the camera sees
    it). With a scene the cars come from :func:`twopoint.sim.scenario.build_cars` (so a vision
    drive meets the same world as the recorded runs); the leading car's messages stay in the sim.
    """
    if cfg.pose_source not in POSE_SOURCES:
        raise TwopointError(f"pose_source={cfg.pose_source}: expected online or ground_truth")
    dt = stack.dt_s
    root = np.random.default_rng(seed)
    g_sim, g_noise = root.spawn(2)
    (g_ground,) = root.spawn(1)  # after the above, which it leaves as they were
    (g_drop,) = root.spawn(1)  # likewise
    drop = cfg.perturb.frame_drop_fraction
    if not 0.0 <= drop < 1.0:
        raise TwopointError(f"perturb.frame_drop_fraction={drop}: must be in [0, 1)")
    if cfg.perturb.noise_deg > 0 or cfg.perturb.drop_fraction > 0:
        stack.source = PerturbedSource(stack.source, cfg.perturb, g_noise)
    s0 = straightest_s(true_track) if cfg.start_s_m < 0 else float(cfg.start_s_m)
    lead: Car | None = None
    if scene:
        if scene not in ("solo", "follow"):
            raise TwopointError(f"scene={scene}: expected solo or follow")
        cars = build_cars(scene, true_track, world, seed, start_s_m=s0)
        rig, lead = cars[-1].rig, (cars[0] if scene == "follow" else None)
        identity = cars[-1].identity
        assert identity is not None
    else:
        identity = world_car(world)
        rig = CarRig(
            true_track,
            identity.vehicle,
            sensor_config(world),
            g_sim,
            InitialState.on_track(true_track, s0),
            actuation=world.actuation,
            ground=Ground(world.terrain, world.surface, g_ground, world.vehicle),
            drawn_actuation=identity.actuation,
            steering_gain=identity.steering_gain,
        )
    truth = truth_record(identity, world, rig.drawn_actuation)
    add_distractors(truth, world, rig.camera)  # evaluation only, as the rest of truth
    gt_to_car = cfg.ground_truth_to_car or cfg.pose_source == "ground_truth"
    L = true_track.length_m
    t_max = (
        cfg.duration_s
        if cfg.duration_s > 0
        else (stack.rest_s + 20.0 + cfg.max_time_factor * cfg.laps * L / max(cfg.speed, 0.1))
    )
    n_ticks = int(math.ceil(t_max / dt))
    trace = Trace()
    commands: list[ChassisCommand] = []
    prog, s_prev, was_driving = 0.0, s0, False
    init_s = float("nan")
    laps_done = 0
    pose_ages: list[float] = []
    wall0 = time.perf_counter()
    name = stack.controller.name
    bar = tqdm(total=n_ticks, desc=f"drive {name}", unit="tick", disable=not cfg.progress)
    for _ in range(n_ticks):
        t_ns = rig.t_ns
        t_s = rig.step_i * rig.dt_ns * 1e-9
        st = rig.vehicle.s
        tick = stack.tick(t_ns)
        cmd, pose = tick.command, tick.pose
        commands.append(cmd)
        if pose is not None and math.isnan(init_s):
            init_s = t_s
        if tick.driving and pose is not None:
            pose_ages.append((t_ns - pose.t_ns) * 1e-9)
        if lead is not None:  # the leading car steps first: the camera looks its pose up
            lead.rig.step(lead.driver.command(lead.rig.state, dt), dt)
        # the rig's actuator delays the command by the world's actuation delay
        msgs = rig.step(cmd, dt, [lead.rig] if lead is not None else ())
        if drop > 0:
            msgs = [m for m in msgs if m[0] != TOPIC_IMAGE_COMPRESSED or g_drop.random() >= drop]
        for topic, tm, m in msgs:
            if topic != TOPIC_GROUND_TRUTH or gt_to_car:
                stack.receive(topic, tm, m)
        if sink is not None:
            for topic, tm, m in msgs:
                sink(topic, tm, m)
            if pose is not None and cfg.pose_source == "online":
                sink(TOPIC_POSE_ESTIMATE, pose.t_ns, _pose_msg(pose))
        ex_, ey_, eyaw_ = (pose.x_m, pose.y_m, pose.yaw_rad) if pose else (np.nan,) * 3
        pos_err = yaw_err = np.nan
        if pose is not None:  # against the truth at the estimate's own stamp
            tx, ty, tyaw = planar_of(rig.world_T_base_at(pose.t_ns))
            pos_err = math.hypot(pose.x_m - tx, pose.y_m - ty)
            yaw_err = wrap_pi(pose.yaw_rad - tyaw)
        f = tick.features
        near = f.near.theta_rad if f is not None else np.nan
        far = f.far.theta_rad if f is not None else np.nan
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
                float(f.near.valid) if f is not None else 0.0,
                float(f.far.valid) if f is not None else 0.0,
                tick.torque,
                tick.delta_rad,
                cmd.steering,
                cmd.throttle,
                tick.wheel_speed_mps,
                (t_ns - pose.t_ns) * 1e-9 if pose is not None else np.nan,
                float(tick.driving),
                pos_err,
                yaw_err,
                lead.rig.vehicle.s[0] if lead is not None else np.nan,
                lead.rig.vehicle.s[1] if lead is not None else np.nan,
            )
        )
        # progress along the TRUE track since the controller took over (stop condition only)
        s_now = float(true_track.project(np.array([[st[0], st[1]]])).s_m[0])
        if tick.driving and was_driving:
            prog += (s_now - s_prev + L / 2.0) % L - L / 2.0
        s_prev, was_driving = s_now, tick.driving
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
            f"(controller={name}); the car is stuck or off the track"
        )
    ages = np.array(pose_ages) if pose_ages else np.array([np.nan])
    return LoopResult(
        trace=trace,
        estimator_init_s=init_s,
        laps_done=laps_done,
        commands=commands,
        wall_s=time.perf_counter() - wall0,
        stats={
            "pose_age_mean_s": float(np.mean(ages)),
            "pose_age_max_s": float(np.max(ages)),
            "actuation_delay_s": rig.drawn_actuation.delay_s,
            "steering_trim_deg": math.degrees(rig.drawn_actuation.trim_rad),
            "servo_tau_s": rig.params.servo_tau_s,
            **stack.info(),
        },
        truth=truth,
    )


def _pose_msg(pose: PoseReading) -> Any:
    """nav_msgs/Odometry of the estimate the controller used, at its own stamp (/pose_estimate)."""
    return odometry(pose.t_ns, (pose.x_m, pose.y_m, AXLE_HEIGHT_M), quat_from_yaw(pose.yaw_rad))
