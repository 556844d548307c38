"""One simulated AutoRally with its sensors: the single code path for `simulate` and `drive`.

``CarRig.step(cmd, duration_s)`` applies a chassis command for ``duration_s`` (integrated at the
vehicle's fixed step, 400 Hz by default) and returns the sensor messages produced in that interval
``[t, t + duration)``, in time order, as ``(topic, t_ns, msg)`` ready for AtomicBagWriter and the
online localizer. The command itself is echoed as ``/<sender>/chassisCommand`` at the interval
start (call ``step`` every 25 ms for AutoRally's 40 Hz). Sensor stamps are integration-step times.
A sensor with a delivery latency (the GPS's ``gps.latency_s``, the camera's ``camera.latency_s``)
keeps its measurement stamp in the header and is returned at its delivery time (``t_ns`` of the
tuple, the bag's record time), possibly from a later ``step``: the car-side stack sees it late.

On uneven ground (``ground``, sim/terrain.py, one per run shared by its cars) the planar chassis
model gets the slope's gravity (of the tyres' contact plane) and the surface's friction factor
every ``GROUND_EVERY`` steps; the body's height, roll and pitch ride on the suspension
(``terrain.suspension_*_hz``; sim/terrain.py ``Suspension``, advanced every vehicle step from the
contact plane under the new planar state) or follow the contact plane quasi-statically (0 Hz), so
the state (``state``), the pose (``world_T_base``, ``world_T_base_at``: the camera's 6-DoF pose),
``/ground_truth/state`` and the IMU's true specific force and body rate are 6-DoF, all of the
body. Flat uniform ground (the ideal world) keeps the planar path exactly.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections import deque
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

from twopoint import autorally as ar
from twopoint.autorally import ChassisCommand
from twopoint.bags import chassis_command
from twopoint.poses import planar_matrix
from twopoint.sim import sensors as S
from twopoint.sim.actuation import Actuator, DrawnActuation, draw_actuation
from twopoint.sim.terrain import (
    BodyKinematics,
    Ground,
    Suspension,
    body_kinematics,
    body_pose_matrix,
    pose_matrix,
)
from twopoint.sim.vehicle import Vehicle, VehicleParams, VehicleState
from twopoint.sim.world import ActuationConfig
from twopoint.track import Track

Message = tuple[str, int, Any]
GROUND_EVERY = 2  # steps the slope and friction under the car are held (5 ms at 400 Hz)


@dataclass
class InitialState:
    """Where a car starts: base_link position (ENU, m), heading (rad), forward speed (m/s)."""

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0
    vx_mps: float = 0.0

    @classmethod
    def on_track(
        cls, track: Track, s_m: float, lateral_m: float = 0.0, vx_mps: float = 0.0
    ) -> InitialState:
        """At arc length ``s_m``, ``lateral_m`` left of the centerline, heading along it."""
        p = track.offset_point(s_m, lateral_m)
        return cls(float(p[0]), float(p[1]), float(track.heading(s_m)), vx_mps)


class CameraSource(Protocol):
    """What the rig needs from a camera: messages for one frame (see sensors.CameraSensor)."""

    def messages(
        self, t_ns: int, world_T_base: np.ndarray, others: list[np.ndarray]
    ) -> list[Message]: ...


class CarRig:
    """A car (vehicle model + sensors) on a track; see module docstring."""

    def __init__(
        self,
        track: Track,
        params: VehicleParams,
        sensors: S.SensorConfig,
        rng: np.random.Generator,
        initial: InitialState,
        camera: CameraSource | None = None,
        t0_ns: int = S.T0_NS,
        camera_thread: bool = True,
        actuation: ActuationConfig | None = None,
        ground: Ground | None = None,
        drawn_actuation: DrawnActuation | None = None,
        steering_gain: float = 1.0,
    ) -> None:
        self.track = track
        # uneven ground / dirt patches (sim/terrain.py); None: flat uniform ground, planar truth
        self.ground = ground if ground is not None and not ground.trivial else None
        self.cfg = sensors
        g_imu, g_gps, g_wheel = rng.spawn(3)
        (g_act,) = rng.spawn(1)  # after the sensors' streams, which it leaves as they were
        act_cfg = actuation if actuation is not None else ActuationConfig()
        # a drawn car brings its own (sim/car_identity.py); the run's stream is drawn either way
        per_run = draw_actuation(act_cfg, g_act)
        self.drawn_actuation = drawn_actuation if drawn_actuation is not None else per_run
        tau = params.servo_tau_s * self.drawn_actuation.servo_tau_scale
        self.params = params if tau == params.servo_tau_s else replace(params, servo_tau_s=tau)
        self.actuator = Actuator(act_cfg, self.drawn_actuation, params.max_steer_deg, steering_gain)
        self.vehicle = Vehicle(
            self.params, initial.x_m, initial.y_m, initial.yaw_rad, initial.vx_mps
        )
        self.camera = camera
        # render + encode frames on a worker thread while the physics of the interval runs
        # (OpenCV releases the GIL); frames stay in order and deterministic: one worker
        self._pool = (
            ThreadPoolExecutor(1, "camera") if camera is not None and camera_thread else None
        )
        self.t0_ns = t0_ns
        self.dt_ns = round(params.dt_s * 1e9)
        self.step_i = 0
        self.imu = S.Imu(sensors.imu, g_imu)
        self.gps = S.Gps(sensors.gps, g_gps, t0_ns)
        self.wheels = S.WheelSpeeds(sensors.wheels, g_wheel)
        self._sched = {
            "imu": S.Schedule(sensors.imu.rate_hz, t0_ns),
            "gt": S.Schedule(sensors.ground_truth_hz, t0_ns),
            "wheels": S.Schedule(sensors.wheels.rate_hz, t0_ns),
            "chassis": S.Schedule(sensors.chassis_state_hz, t0_ns),
            "gps": S.Schedule(sensors.gps.rate_hz, t0_ns),
            "camera": S.Schedule(sensors.camera_hz if camera is not None else 0.0, t0_ns),
        }
        # the body's heave, roll and pitch on its suspension over uneven ground (None: rigid)
        self.suspension: Suspension | None = None
        if self.ground is not None and self.ground.suspended:
            self.suspension = Suspension(self.ground, self.params.dt_s)
            self.suspension.reset(*self._contact_plane())
        # (t_ns, x, y, yaw) and with a suspension the body's (z, roll, pitch)
        self._history: deque[tuple[float, ...]] = deque(maxlen=256)
        # messages measured but not yet delivered: (delivery ns, order, frame job or messages)
        self._late: list[tuple[int, int, Future[list[Message]] | list[Message]]] = []
        self._late_seq = itertools.count()
        self._camera_delivered_ns = 0
        self._record_pose()

    # ----- state ---------------------------------------------------------------------------------
    @property
    def t_ns(self) -> int:
        return self.t0_ns + self.step_i * self.dt_ns

    @property
    def state(self) -> VehicleState:
        """Ground-truth state now (``t_s`` counts from the rig's t0), 6-DoF on uneven ground."""
        st = self._planar_state()
        if self.ground is not None and not self.ground.flat:
            kin = self.kinematics()
            st.z_m, st.roll_rad, st.pitch_rad = kin.z_m, kin.roll_rad, kin.pitch_rad
            st.v_body_mps, st.w_body_rps = kin.v_body_mps, kin.w_body_rps
            st.imu_truth = (kin.imu_specific_force, kin.imu_rate)
        return st

    def _planar_state(self) -> VehicleState:
        """The state without the 6-DoF parts (what wheels and chassis need; cheaper)."""
        st = self.vehicle.state
        st.t_s = self.step_i * self.dt_ns * 1e-9
        return st

    def kinematics(self) -> BodyKinematics:
        """6-DoF pose, body twist and the IMU's true measurements now (uneven ground)."""
        assert self.ground is not None
        x, y, yaw, vx, vy, r, _ = self.vehicle.s
        k1, _ = self.vehicle.derivative()
        c, s_ = math.cos(yaw), math.sin(yaw)
        vel = (vx * c - vy * s_, vx * s_ + vy * c)
        # d/dt of the world velocity: the body-frame rates plus the rotation of the frame
        axb, ayb = k1[3] - r * vy, k1[4] + r * vx
        acc = (axb * c - ayb * s_, axb * s_ + ayb * c)
        body = self.suspension.states() if self.suspension is not None else None
        return body_kinematics(
            self.ground, x, y, yaw, vel, acc, r, k1[5], self.cfg.imu.mount_m, body=body
        )

    def _contact_plane(
        self,
    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """The ground's contact plane (z, roll, pitch) under the car now and its rates."""
        assert self.ground is not None
        x, y, yaw, vx, vy, r, _ = self.vehicle.s
        c, s_ = math.cos(yaw), math.sin(yaw)
        return self.ground.contact_plane(x, y, yaw, vx * c - vy * s_, vx * s_ + vy * c, r)

    def _pose(self, x: float, y: float, yaw: float, *body: float) -> np.ndarray:
        if body:  # the sprung body's z, roll, pitch
            return body_pose_matrix(x, y, yaw, *body)
        if self.ground is None or self.ground.flat:
            return planar_matrix(x, y, yaw)
        return pose_matrix(self.ground, x, y, yaw)

    def world_T_base(self) -> np.ndarray:
        x, y, yaw = self.vehicle.s[0], self.vehicle.s[1], self.vehicle.s[2]
        if self.suspension is not None:
            return self._pose(x, y, yaw, *self.suspension.q)
        return self._pose(x, y, yaw)

    def world_T_base_at(self, t_ns: int) -> np.ndarray:
        """Pose at ``t_ns`` from the recent history (linear interpolation; clamped at its ends)."""
        h = self._history
        if t_ns >= h[-1][0]:
            return self._pose(*h[-1][1:])
        if t_ns <= h[0][0]:
            return self._pose(*h[0][1:])
        for i in range(len(h) - 1, 0, -1):
            ta, tb = h[i - 1][0], h[i][0]
            if ta <= t_ns <= tb:
                a, b = h[i - 1], h[i]
                f = (t_ns - ta) / (tb - ta)
                dyaw = math.atan2(math.sin(b[3] - a[3]), math.cos(b[3] - a[3]))
                body = [u + f * (v - u) for u, v in zip(a[4:], b[4:], strict=True)]
                return self._pose(
                    a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2]), a[3] + f * dyaw, *body
                )
        return self._pose(*h[-1][1:])

    def _record_pose(self) -> None:
        s = self.vehicle.s
        if self.suspension is None:
            self._history.append((self.t_ns, s[0], s[1], s[2]))
        else:
            q = self.suspension.q
            self._history.append((self.t_ns, s[0], s[1], s[2], q[0], q[1], q[2]))

    # ----- stepping ------------------------------------------------------------------------------
    def step(
        self, cmd: ChassisCommand, duration_s: float, others: Sequence[CarRig | np.ndarray] = ()
    ) -> list[Message]:
        """Issue ``cmd`` now and run ``duration_s`` (whole integration steps); sensor messages.

        The command takes effect through the actuator (:mod:`twopoint.sim.actuation`): after the
        run's actuation delay, through the steering mechanics; the previous one holds until then.
        ``others`` are the other cars the camera sees: rigs (their pose at each frame time from
        their history; step them first) or fixed 4x4 world_T_base poses.
        """
        out: list[Message] = []
        t_ns = self.t_ns
        out.append((ar.command_topic(cmd.sender), t_ns, chassis_command(t_ns, cmd)))
        self.actuator.issue(t_ns, cmd)
        n = max(1, round(duration_s / self.params.dt_s))
        sched = self._sched
        # (index in out, frame job or messages, delivery ns or None to keep the stamps)
        pending: list[tuple[int, Future[list[Message]] | list[Message], int | None]] = []
        late = self._late
        odom_topic = self.cfg.wheels.odometry_topic
        for _ in range(n):
            t_ns = self.t_ns
            effective = self.actuator.due(t_ns)
            if effective is not None:
                self.vehicle.set_command(effective)
            if self.ground is not None and self.step_i % GROUND_EVERY == 0:
                self._apply_ground()
            st: VehicleState | None = None
            if sched["imu"].due(t_ns):
                st = self.state
                out.append((ar.TOPIC_IMU, t_ns, self.imu.message(t_ns, st)))
            if sched["gt"].due(t_ns):
                st = st or self.state
                out.append((ar.TOPIC_GROUND_TRUTH, t_ns, S.ground_truth_message(t_ns, st)))
            if sched["wheels"].due(t_ns):
                wst = st or self._planar_state()  # planar suffices (GPS below gets the 6-DoF)
                out.append((ar.TOPIC_WHEELS, t_ns, self.wheels.message(t_ns, wst)))
                if odom_topic:
                    out.append((odom_topic, t_ns, self.wheels.odometry_message(t_ns)))
            if sched["chassis"].due(t_ns):
                received = self.actuator.received or cmd
                out.append((ar.TOPIC_CHASSIS_STATE, t_ns, S.chassis_state_message(t_ns, received)))
            if sched["gps"].due(t_ns):
                st = st or self.state
                fix = (ar.TOPIC_GPS, t_ns, self.gps.message(t_ns, st))
                if self.gps.latency_ns > 0:
                    heapq.heappush(late, (t_ns + self.gps.latency_ns, next(self._late_seq), [fix]))
                else:
                    out.append(fix)
            if self.camera is not None and sched["camera"].due(t_ns):
                poses = [o.world_T_base_at(t_ns) if isinstance(o, CarRig) else o for o in others]
                delay_ns = self._camera_delay_ns()
                frame: Future[list[Message]] | list[Message]
                if self._pool is None:
                    frame = self.camera.messages(t_ns, self.world_T_base(), poses)
                else:
                    frame = self._pool.submit(
                        self.camera.messages, t_ns, self.world_T_base(), poses
                    )
                if delay_ns > 0:  # frames stay in order
                    deliver = max(t_ns + delay_ns, self._camera_delivered_ns)
                    self._camera_delivered_ns = deliver
                    heapq.heappush(late, (deliver, next(self._late_seq), frame))
                elif isinstance(frame, list):
                    out.extend(frame)
                else:
                    pending.append((len(out), frame, None))
            self.vehicle.step(self.params.dt_s)
            if self.suspension is not None:
                self.suspension.advance(*self._contact_plane())
            self.step_i += 1
            self._record_pose()
            while late and late[0][0] < self.t_ns:  # delivered before the next step's time
                deliver, _, item = heapq.heappop(late)
                pending.append((len(out), item, deliver))
        for index, item, deliver in reversed(pending):
            msgs = item if isinstance(item, list) else item.result()
            if deliver is not None:
                msgs = [(topic, deliver, m) for topic, _, m in msgs]
            out[index:index] = msgs
        return out

    def _apply_ground(self) -> None:
        """The ground under the car now: gravity along the slope and the friction factor."""
        g = self.ground
        assert g is not None
        x, y, yaw = self.vehicle.s[0], self.vehicle.s[1], self.vehicle.s[2]
        gx, gy = 0.0, 0.0
        if self.suspension is not None:  # the contact plane under the car now (sprung body)
            gx, gy = g.gravity_body(self.suspension.u[1], self.suspension.u[2])
        elif not g.flat:
            att = g.attitude(x, y, yaw)
            gx, gy = g.gravity_body(att.roll_rad, att.pitch_rad)
        self.vehicle.set_ground(gx, gy, g.mu_scale(x, y))

    def _camera_delay_ns(self) -> int:
        """The next frame's delivery after its exposure (0 for cameras without a latency)."""
        delay = getattr(self.camera, "delivery_delay_ns", None)
        return int(delay()) if delay is not None else 0
