"""``twopoint ros sim``: the simulated AutoRally as a ROS1 robot, driven by chassis commands.

``twopoint ros sim world=field track=paper_oval scenario=solo laps=5 seed=0 out=<dir>`` sets
``/use_sim_time``, then runs the closed loop of ``twopoint drive`` (:func:`run_loop`, the same
cars, world and scoring) with the car-side stack replaced by the ROS link :class:`RosRobot`: every
message the simulated car's sensors produce is published on its AutoRally topic at its record time
on the ROS clock (``/clock``, paced to ``rate`` x real time: camera, CameraInfo, IMU, GPS, wheel
speeds, chassis state, and ``/ground_truth/state``, which a car node must ignore), and the chassis
applies the newest ``/<sender>/chassisCommand`` it has received (any sender; found by polling the
master), through the world's actuation delay, like ``twopoint drive``'s. A command older than
:data:`STALE_S` is ignored, as AutoRally's chassis does: the car then brakes.

Start it first (it sets ``/use_sim_time``), then the car (``twopoint ros car``); it waits
``wait_s`` for a command publisher before the clock starts. When the laps are done it writes
``metrics.json`` (the keys of ``twopoint drive``), ``run.bag`` (every message and the commands
applied), ``trace.csv`` and the plots to ``out=``. It lives in the harness: it combines the
simulator with ROS and the drive's scoring.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from twopoint.autorally import ChassisCommand
from twopoint.control.stack import Tick
from twopoint.errors import TwopointError
from twopoint.experiments.drive import DriveConfig, drive

SCENARIOS = ("solo", "follow")
STALE_S = 0.2  # the chassis ignores commands older than this (s, DESIGN: interfaces)
DISCOVER_EVERY_S = 0.5  # wall-clock period of the master poll for command publishers


@dataclass
class RosSimConfig(DriveConfig):
    """``twopoint ros sim`` (see the module docstring): the drive's world, track and loop."""

    scenario: str = "solo"  # solo | follow (a leading car the camera sees)
    rate: float = 1.0  # ROS clock speed against real time
    wait_s: float = 60.0  # wall-clock wait for a chassisCommand publisher before the clock starts
    name: str = "twopoint_sim"  # the ROS node name


class RosMessages:
    """rosbags messages (the simulator's) -> rospy messages of the same type, field by field."""

    def __init__(self, rospy: Any) -> None:
        import roslib.message

        from twopoint.deploy.ros.messages import autorally_msgs

        self.rospy, self.get_class = rospy, roslib.message.get_message_class
        ar = autorally_msgs()
        self.classes: dict[str, Any] = {f"autorally_msgs/{n}": getattr(ar, n) for n in ar_names()}

    def cls(self, msgtype: str) -> Any:
        name = msgtype.replace("/msg/", "/")
        if name not in self.classes:
            c = self.get_class(name)
            if c is None:
                raise TwopointError(f"{name}: no rospy message class (install its ROS package)")
            self.classes[name] = c
        return self.classes[name]

    def convert(self, m: Any) -> Any:
        return self._fill(m, self.cls(m.__msgtype__)())

    def _fill(self, src: Any, out: Any) -> Any:
        for name, typ in zip(out.__slots__, out._slot_types, strict=True):
            setattr(out, name, self._value(getattr(src, name), typ, getattr(out, name)))
        return out

    def _value(self, v: Any, typ: str, cur: Any) -> Any:
        base = typ.split("[", 1)[0]
        if base in ("time", "duration"):
            k = self.rospy.Time if base == "time" else self.rospy.Duration
            return k(int(v.sec), int(v.nanosec))
        if typ.endswith("]"):
            if base in ("uint8", "char"):
                return bytes(np.asarray(v, dtype=np.uint8))
            if base in ("float32", "float64"):
                return [float(x) for x in v]
            if base in ("bool", "string"):
                return list(v)
            if "/" not in base and base != "Header":
                return [int(x) for x in v]
            item = self.cls(base if "/" in base else "std_msgs/Header")
            return [self._fill(x, item()) for x in v]
        if base in ("float32", "float64"):
            return float(v)
        if base == "bool":
            return bool(v)
        if base == "string":
            return str(v)
        if "/" in base or base == "Header":
            return self._fill(v, cur)
        return int(v)


def ar_names() -> tuple[str, ...]:
    from twopoint.deploy.ros.messages import NAMES

    return NAMES


class RosRobot:
    """The ROS side of the simulated car, in place of the car-side stack in :func:`run_loop`.

    ``receive`` queues what the sensors produced; ``tick`` publishes the queued messages at their
    record times on the paced ROS clock, then ``/clock`` at the tick, and returns the newest fresh
    command received (or a full brake).
    """

    def __init__(self, cfg: RosSimConfig, rospy: Any) -> None:
        from rosgraph_msgs.msg import Clock

        self.cfg, self.rospy = cfg, rospy
        self.dt_s = 1.0 / cfg.car.rate_hz
        self.rest_s = 0.0  # the car node rests on its own clock
        self.source: Any = None
        self.controller = _Named("ros car", cfg.speed)
        self.conv = RosMessages(rospy)
        self.clock_pub = rospy.Publisher("/clock", Clock, queue_size=100, tcp_nodelay=True)
        self.clock_msg = Clock()
        self.pubs: dict[str, Any] = {}
        self.subs: dict[str, Any] = {}
        self.queue: list[tuple[int, str, Any]] = []
        self.latest: tuple[int, ChassisCommand] | None = None  # (header stamp ns, command)
        self.t_start_ns: int | None = None
        self.wall0 = 0.0
        self.last_clock_ns = -1
        self.next_discover = 0.0
        self.stats = {"commands_received": 0, "stale_ticks": 0, "ticks": 0, "behind_max_s": 0.0}

    # ----- commands -----------------------------------------------------------------------------
    def discover(self) -> list[str]:
        """Subscribe to every ``/<sender>/chassisCommand`` the master knows; their names."""
        for topic, typ in self.rospy.get_published_topics():
            if topic.endswith("/chassisCommand") and topic not in self.subs:
                if typ != "autorally_msgs/chassisCommand":
                    continue
                cls = self.conv.cls(typ)
                self.subs[topic] = self.rospy.Subscriber(
                    topic, cls, self._on_command, queue_size=5, tcp_nodelay=True
                )
        return list(self.subs)

    def _on_command(self, m: Any) -> None:
        stamp = int(m.header.stamp.secs) * 1_000_000_000 + int(m.header.stamp.nsecs)
        self.latest = (
            stamp,
            ChassisCommand(
                steering=float(m.steering),
                throttle=float(m.throttle),
                front_brake=float(m.frontBrake),
                sender=str(m.sender),
            ),
        )
        self.stats["commands_received"] += 1

    def wait_for_car(self) -> None:
        t_end = time.monotonic() + self.cfg.wait_s
        while not self.discover():
            if time.monotonic() > t_end or self.rospy.is_shutdown():
                raise TwopointError(
                    f"ros sim: no /<sender>/chassisCommand publisher within wait_s={self.cfg.wait_s} s "
                    "(start twopoint ros car)"
                )
            time.sleep(0.2)

    # ----- the clock and the sensors --------------------------------------------------------------
    def _pace(self, t_ns: int) -> None:
        if self.t_start_ns is None:
            self.t_start_ns, self.wall0 = t_ns, time.perf_counter()
        target = self.wall0 + (t_ns - self.t_start_ns) * 1e-9 / self.cfg.rate
        wait = target - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        else:
            self.stats["behind_max_s"] = max(self.stats["behind_max_s"], -wait)
        if t_ns > self.last_clock_ns:
            self.clock_msg.clock = self.rospy.Time(t_ns // 1_000_000_000, t_ns % 1_000_000_000)
            self.clock_pub.publish(self.clock_msg)
            self.last_clock_ns = t_ns

    def receive(self, topic: str, t_ns: int, msg: Any) -> None:
        if topic.endswith("/chassisCommand"):
            return  # the rig's record of the command it applied: for the bag, not for the car
        self.queue.append((t_ns, topic, msg))

    def _publish(self, topic: str, msg: Any) -> None:
        out = self.conv.convert(msg)
        pub = self.pubs.get(topic)
        if pub is None:
            latch = topic.endswith("camera_info")
            pub = self.rospy.Publisher(topic, type(out), queue_size=50, latch=latch)
            self.pubs[topic] = pub
        pub.publish(out)

    def tick(self, t_ns: int) -> Tick:
        self.queue.sort(key=lambda q: q[0])
        for tm, topic, msg in self.queue:
            self._pace(tm)
            self._publish(topic, msg)
        self.queue.clear()
        self._pace(t_ns)
        now = time.monotonic()
        if now >= self.next_discover:
            self.discover()
            self.next_discover = now + DISCOVER_EVERY_S
        self.stats["ticks"] += 1
        latest = self.latest
        fresh = latest is not None and (t_ns - latest[0]) * 1e-9 <= STALE_S
        if not fresh:
            self.stats["stale_ticks"] += 1
            cmd = ChassisCommand(front_brake=1.0, sender="chassis")
        else:
            assert latest is not None
            cmd = latest[1]
        driving = fresh and cmd.front_brake < 1.0
        return Tick(t_ns, cmd, driving, None, None, math.nan, 0.0, 0.0)

    def info(self) -> dict[str, Any]:
        wall = time.perf_counter() - self.wall0 if self.t_start_ns is not None else math.nan
        sim_s = (self.last_clock_ns - (self.t_start_ns or 0)) * 1e-9
        return {
            "controller": self.controller.name,
            **self.stats,
            "clock_rate_target": self.cfg.rate,
            "clock_rate_achieved": sim_s / wall if wall > 0 else math.nan,
            "command_topics": sorted(self.subs),
        }

    def close(self) -> None:
        for s in self.subs.values():
            s.unregister()


@dataclass
class _Named:
    name: str
    speed_mps: float


def check_ros_sim(cfg: RosSimConfig) -> None:
    if cfg.scenario not in SCENARIOS:
        raise TwopointError(f"scenario={cfg.scenario}: expected solo or follow")
    if not (cfg.rate > 0 and math.isfinite(cfg.rate)):
        raise TwopointError(f"rate={cfg.rate}: must be a positive clock speed")
    if cfg.laps < 1 and cfg.duration_s <= 0:
        raise TwopointError(f"laps={cfg.laps}: must be >= 1 (or set duration_s)")
    if not (cfg.speed > 0 and math.isfinite(cfg.speed)):
        raise TwopointError(f"speed={cfg.speed}: must be a positive speed in m/s")


def ros_sim(cfg: RosSimConfig) -> dict[str, Any]:
    """Run the simulated car as a ROS robot until its laps are done; the metrics written."""
    from twopoint.deploy.ros.env import import_rospy

    check_ros_sim(cfg)
    rospy = import_rospy()
    import rosgraph

    if not rosgraph.is_master_online():
        raise TwopointError(
            f"no ROS master at {rosgraph.get_master_uri()} (start roscore, or set ROS_MASTER_URI)"
        )
    rospy.set_param("/use_sim_time", True)
    rospy.init_node(cfg.name, anonymous=False, disable_signals=True)
    cfg.mode = "follow" if cfg.scenario == "follow" else "lanecost"
    robot = RosRobot(cfg, rospy)
    robot.wait_for_car()
    try:
        outcome = drive(cfg, remote=robot, scene=cfg.scenario)
    finally:
        robot.close()
        rospy.signal_shutdown("ros sim done")
    import json

    return json.loads((outcome.out / "metrics.json").read_text())
