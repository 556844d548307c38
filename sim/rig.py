"""One simulated AutoRally with its sensors: the single code path for `simulate` and `drive`.

``CarRig.step(cmd, duration_s)`` applies a chassis command for ``duration_s`` (integrated at the
vehicle's fixed step, 400 Hz by default) and returns the sensor messages produced in that interval
``[t, t + duration)``, in time order, as ``(topic, t_ns, msg)`` ready for AtomicBagWriter and the
online localizer. The command itself is echoed as ``/<sender>/chassisCommand`` at the interval
start (call ``step`` every 25 ms for AutoRally's 40 Hz). Sensor stamps are integration-step times.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from twopoint import autorally as ar
from twopoint.autorally import ChassisCommand
from twopoint.poses import planar_matrix
from twopoint.sim import sensors as S
from twopoint.sim.vehicle import Vehicle, VehicleParams, VehicleState
from twopoint.track import Track

Message = tuple[str, int, Any]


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
    ) -> None:
        self.track = track
        self.params = params
        self.cfg = sensors
        self.vehicle = Vehicle(params, initial.x_m, initial.y_m, initial.yaw_rad, initial.vx_mps)
        self.camera = camera
        # render + encode frames on a worker thread while the physics of the interval runs
        # (OpenCV releases the GIL); frames stay in order and deterministic: one worker
        self._pool = (
            ThreadPoolExecutor(1, "camera") if camera is not None and camera_thread else None
        )
        self.t0_ns = t0_ns
        self.dt_ns = round(params.dt_s * 1e9)
        self.step_i = 0
        g_imu, g_gps, g_wheel = rng.spawn(3)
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
        self._history: deque[tuple[int, float, float, float]] = deque(maxlen=256)
        self._record_pose()

    # ----- state ---------------------------------------------------------------------------------
    @property
    def t_ns(self) -> int:
        return self.t0_ns + self.step_i * self.dt_ns

    @property
    def state(self) -> VehicleState:
        """Ground-truth state now (``t_s`` counts from the rig's t0)."""
        st = self.vehicle.state
        st.t_s = self.step_i * self.dt_ns * 1e-9
        return st

    def world_T_base(self) -> np.ndarray:
        x, y, yaw = self.vehicle.s[0], self.vehicle.s[1], self.vehicle.s[2]
        return planar_matrix(x, y, yaw)

    def world_T_base_at(self, t_ns: int) -> np.ndarray:
        """Pose at ``t_ns`` from the recent history (linear interpolation; clamped at its ends)."""
        h = self._history
        if t_ns >= h[-1][0]:
            return planar_matrix(*h[-1][1:])
        if t_ns <= h[0][0]:
            return planar_matrix(*h[0][1:])
        for i in range(len(h) - 1, 0, -1):
            ta, tb = h[i - 1][0], h[i][0]
            if ta <= t_ns <= tb:
                a, b = h[i - 1], h[i]
                f = (t_ns - ta) / (tb - ta)
                dyaw = math.atan2(math.sin(b[3] - a[3]), math.cos(b[3] - a[3]))
                return planar_matrix(
                    a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2]), a[3] + f * dyaw
                )
        return planar_matrix(*h[-1][1:])

    def _record_pose(self) -> None:
        s = self.vehicle.s
        self._history.append((self.t_ns, s[0], s[1], s[2]))

    # ----- stepping ------------------------------------------------------------------------------
    def step(
        self, cmd: ChassisCommand, duration_s: float, others: Sequence[CarRig | np.ndarray] = ()
    ) -> list[Message]:
        """Apply ``cmd`` for ``duration_s`` (rounded to whole integration steps); sensor messages.

        ``others`` are the other cars the camera sees: rigs (their pose at each frame time from
        their history; step them first) or fixed 4x4 world_T_base poses.
        """
        out: list[Message] = []
        t_ns = self.t_ns
        out.append((ar.command_topic(cmd.sender), t_ns, S.chassis_command_message(t_ns, cmd)))
        self.vehicle.set_command(cmd)
        n = max(1, round(duration_s / self.params.dt_s))
        sched = self._sched
        pending: list[tuple[int, Future[list[Message]]]] = []
        for _ in range(n):
            t_ns = self.t_ns
            st: VehicleState | None = None
            if sched["imu"].due(t_ns):
                st = self.state
                out.append((ar.TOPIC_IMU, t_ns, self.imu.message(t_ns, st)))
            if sched["gt"].due(t_ns):
                st = st or self.state
                out.append((ar.TOPIC_GROUND_TRUTH, t_ns, S.ground_truth_message(t_ns, st)))
            if sched["wheels"].due(t_ns):
                st = st or self.state
                out.append((ar.TOPIC_WHEELS, t_ns, self.wheels.message(t_ns, st)))
            if sched["chassis"].due(t_ns):
                out.append((ar.TOPIC_CHASSIS_STATE, t_ns, S.chassis_state_message(t_ns, cmd)))
            if sched["gps"].due(t_ns):
                st = st or self.state
                out.append((ar.TOPIC_GPS, t_ns, self.gps.message(t_ns, st)))
            if self.camera is not None and sched["camera"].due(t_ns):
                poses = [o.world_T_base_at(t_ns) if isinstance(o, CarRig) else o for o in others]
                if self._pool is None:
                    out.extend(self.camera.messages(t_ns, self.world_T_base(), poses))
                else:
                    job = self._pool.submit(self.camera.messages, t_ns, self.world_T_base(), poses)
                    pending.append((len(out), job))
            self.vehicle.step(self.params.dt_s)
            self.step_i += 1
            self._record_pose()
        for index, job in reversed(pending):
            out[index:index] = job.result()
        return out
