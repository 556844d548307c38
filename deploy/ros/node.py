"""``twopoint ros car``: the on-vehicle runtime as a ROS1 node.

Subscribes to the AutoRally topics the runtime reads: the camera (``/left_camera/image_color/
compressed`` JPEG, or raw ``/left_camera/image_color``), ``/imu/imu``, ``/wheelSpeeds`` and
``/chassisState`` (who steers the chassis and how: the latency compensation's motion source,
``runtime.motion``); never ``/ground_truth/state``, which only a simulator has. A timer on the ROS
clock (``/use_sim_time`` respected: a played bag or ``twopoint ros sim`` drives it) calls
:meth:`VisionRuntime.step` at 40 Hz and publishes ``/<sender>/chassisCommand``
(autorally_msgs/chassisCommand). The runtime's watchdog brakes when the newest frame is older than
``runtime.watchdog_s``; before the first frame it brakes too. A frame that does not decode is
skipped with a throttled warning.

Settings come from the command line (``bundle=``, ``mode=``, ...) or, where set, from the node's
private ROS parameters of the same names (``~bundle``, ``~mode``, ``~speed``, ``~threads``,
``~motion``, ``~log``: what ``deploy/ros/car.launch`` sets). ``log=<csv>``: the per-frame log
(:data:`LOG_COLUMNS`), written when the node shuts down.
"""

from __future__ import annotations

import csv
import math
import signal
import threading
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from twopoint.atomic import atomic_path
from twopoint.autorally import (
    TOPIC_CHASSIS_STATE,
    TOPIC_IMAGE_COMPRESSED,
    TOPIC_IMAGE_RAW,
    TOPIC_IMU,
    TOPIC_WHEELS,
    command_topic,
)
from twopoint.errors import TwopointError

LOG_COLUMNS = (
    "stamp_ns",  # the frame's exposure (header stamp, ROS time)
    "received_ns",  # ROS time when the node received it
    "published_ns",  # ROS time of the command that first used it (its header stamp)
    "exposure_to_publish_ms",  # received - exposure (ROS clock) + receipt -> publish (wall clock)
    "receive_to_publish_ms",  # wall clock, this node's share: decode, nets, wait for tick, control
    "compute_ms",  # decode + lane net + features + detector (inline) + control step
    "steering",
    "watchdog",
)
WARN_PERIOD_S = 5.0  # the undecodable-frame warning at most this often
# rospy reads a connection in chunks of buff_size: smaller than a frame, old frames pile up in the
# socket and queue_size=1 drops nothing (the node then works on seconds-old frames)
IMAGE_BUFF = 1 << 24


@dataclass
class RosCarConfig:
    """``twopoint ros car bundle=<dir> mode=<lanecost|follow> [speed=4.0] [threads=1]``."""

    bundle: str = ""  # the vehicle bundle (twopoint bundle build); or the ~bundle ROS parameter
    mode: str = "lanecost"  # lanecost | follow
    speed: float = 4.0  # the speed target (m/s)
    threads: int = 1  # onnxruntime threads per network
    motion: str = "auto"  # latency compensation's motion: auto | commands | recorded
    log: str = ""  # the per-frame latency log (CSV) written at shutdown; "" = none
    duration_s: float = 0.0  # > 0: shut down after this much ROS time from the first tick
    name: str = "twopoint_car"  # the ROS node name


def _ns(stamp: Any) -> int:
    return int(stamp.secs) * 1_000_000_000 + int(stamp.nsecs)


def with_ros_params(cfg: RosCarConfig, get_param: Any, has_param: Any) -> RosCarConfig:
    """``cfg`` with each field replaced by the private ROS parameter of its name, where set."""
    for f in fields(RosCarConfig):
        if f.name != "name" and has_param(f"~{f.name}"):
            v = get_param(f"~{f.name}")
            setattr(cfg, f.name, type(getattr(cfg, f.name))(v))
    if not cfg.bundle:
        raise TwopointError(
            "bundle=<dir> (or the ~bundle ROS parameter): the vehicle bundle to run"
        )
    return cfg


def write_log(path: str | Path, rows: list[tuple[Any, ...]]) -> None:
    """The per-frame log as CSV (:data:`LOG_COLUMNS`), written atomically."""
    with atomic_path(Path(path)) as tmp, tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(LOG_COLUMNS)
        w.writerows(rows)


class CarNode:
    """The node's state: the runtime, what each frame waits for, the log."""

    def __init__(self, cfg: RosCarConfig, rospy: Any, msgs: Any) -> None:
        from twopoint.deploy.vehicle import runtime_from_bundle

        self.cfg, self.rospy, self.msgs = cfg, rospy, msgs
        # on the car the detector runs on its own thread
        self.runtime = runtime_from_bundle(
            cfg.bundle, cfg.mode, cfg.speed, cfg.threads, False, motion=cfg.motion
        )
        self.sender = self.runtime.controller.name
        self.lock = threading.Lock()  # IMU, wheels, chassis state and the timer
        self.arrivals: dict[int, tuple[int, float]] = {}  # exposure -> (ROS receipt ns, wall s)
        self.rows: list[tuple[Any, ...]] = []
        self.skipped = 0  # frames that did not decode
        self.dropped = 0  # frames replaced by a newer one before the worker took them
        self.frame_cv = threading.Condition()
        self.pending: tuple[Any, int, float] | None = None
        self.stopping = False
        self.worker = threading.Thread(target=self.frame_worker, name="frames", daemon=True)
        self.worker.start()
        self.t0_ns: int | None = None
        self.pub = rospy.Publisher(
            command_topic(self.sender), msgs.chassisCommand, queue_size=1, tcp_nodelay=True
        )

    # ----- subscriptions ------------------------------------------------------------------------
    def on_image(self, msg: Any) -> None:
        """Keep the newest frame for the frame worker (an older one waiting is dropped)."""
        item = (msg, _ns(self.rospy.get_rostime()), time.perf_counter())
        with self.frame_cv:
            if self.pending is not None:
                self.dropped += 1
            self.pending = item
            self.frame_cv.notify()

    def frame_worker(self) -> None:
        """Decode and run the nets on the newest frame, one at a time, until shutdown."""
        while True:
            with self.frame_cv:
                while self.pending is None and not self.stopping:
                    self.frame_cv.wait(0.1)
                if self.stopping:
                    return
                item, self.pending = self.pending, None
            assert item is not None
            self.process_frame(*item)

    def process_frame(self, msg: Any, received: int, wall: float) -> None:
        try:
            rgb = self.runtime.source.decode(msg)
        except TwopointError as exc:
            self.skipped += 1
            self.rospy.logwarn_throttle(
                WARN_PERIOD_S, f"camera: frame skipped ({exc}); {self.skipped} so far"
            )
            return
        exposure = _ns(msg.header.stamp)
        with self.lock:
            self.arrivals[exposure] = (received, wall)
        # the lane net runs on the frame worker, outside the control lock
        src = self.runtime.source
        src.on_frame(
            exposure, received, rgb, (time.perf_counter() - wall) * 1e3, src.full_frame(msg)
        )

    def on_imu(self, msg: Any) -> None:
        with self.lock:
            self.runtime.on_imu(_ns(msg.header.stamp), float(msg.angular_velocity.z))

    def on_wheels(self, msg: Any) -> None:
        with self.lock:
            self.runtime.on_wheel_speeds(
                _ns(msg.header.stamp), msg.lfSpeed, msg.rfSpeed, msg.lbSpeed, msg.rbSpeed
            )

    def on_chassis_state(self, msg: Any) -> None:
        with self.lock:
            self.runtime.on_chassis_state(
                _ns(msg.header.stamp), float(msg.steering), str(msg.steeringCommander)
            )

    # ----- the control step ---------------------------------------------------------------------
    def on_timer(self, event: Any) -> None:
        # the time this callback runs, not the one it was due: rospy.Timer adds one period per
        # callback to current_expected, so a node whose callbacks run late (a frame's detector
        # holding the lock) stamped its commands ever further in the past, and a robot that drops
        # stale commands braked (ros sim in following mode: commands 2 s old after 193 s)
        t_ns = _ns(event.current_real)
        if self.t0_ns is None:
            self.t0_ns = t_ns
        with self.lock:
            n_done = len(self.runtime.source.done)
            cmd = self.runtime.step(t_ns)
            new = self.runtime.source.done[n_done:]
        out = self.msgs.chassisCommand()
        out.header.stamp = self.rospy.Time(t_ns // 1_000_000_000, t_ns % 1_000_000_000)
        out.header.frame_id = self.sender
        out.sender = self.sender
        out.steering, out.throttle, out.frontBrake = cmd.steering, cmd.throttle, cmd.front_brake
        self.pub.publish(out)
        wall = time.perf_counter()
        with self.lock:
            for r in new:
                received, rx_wall = self.arrivals.pop(r.stamp_ns, (r.stamp_ns, math.nan))
                node_ms = (wall - rx_wall) * 1e3
                self.rows.append(
                    (
                        r.stamp_ns,
                        received,
                        t_ns,
                        f"{(received - r.stamp_ns) * 1e-6 + node_ms:.3f}",
                        f"{node_ms:.3f}",
                        f"{r.latency_ms:.3f}",
                        f"{r.steering:.6f}",
                        int(r.watchdog),
                    )
                )
        if self.cfg.duration_s > 0 and (t_ns - self.t0_ns) * 1e-9 >= self.cfg.duration_s:
            self.rospy.signal_shutdown("duration_s reached")

    def close(self) -> None:
        with self.frame_cv:
            self.stopping = True
            self.frame_cv.notify()
        self.worker.join(timeout=5.0)
        self.runtime.close()
        if self.cfg.log:
            write_log(self.cfg.log, self.rows)


def run_car(cfg: RosCarConfig) -> int:
    """Run the node until ROS shuts it down; returns the number of frames logged."""
    from twopoint.deploy.ros.env import import_rospy
    from twopoint.deploy.ros.messages import autorally_msgs

    rospy = import_rospy()
    msgs = autorally_msgs()
    import rosgraph
    from sensor_msgs.msg import CompressedImage, Image, Imu

    if cfg.bundle and not Path(cfg.bundle).exists():
        raise TwopointError(f"bundle={cfg.bundle}: no such bundle")
    if not rosgraph.is_master_online():
        raise TwopointError(
            f"no ROS master at {rosgraph.get_master_uri()} (start roscore, or set ROS_MASTER_URI)"
        )
    # SIGINT / SIGTERM (Ctrl-C, roslaunch's shutdown) are the node's normal end: rospy's own
    # handlers shut it down and the command exits 0; the CLI's one-line signal exit (130/143) is
    # for commands that a signal cuts short (rospy chains to a previous handler unless ignored)
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_IGN)
    rospy.init_node(cfg.name, anonymous=False)
    cfg = with_ros_params(cfg, rospy.get_param, rospy.has_param)
    node = CarNode(cfg, rospy, msgs)
    subs = [
        rospy.Subscriber(
            TOPIC_IMAGE_COMPRESSED,
            CompressedImage,
            node.on_image,
            queue_size=1,
            buff_size=IMAGE_BUFF,
        ),
        rospy.Subscriber(TOPIC_IMAGE_RAW, Image, node.on_image, queue_size=1, buff_size=IMAGE_BUFF),
        rospy.Subscriber(TOPIC_IMU, Imu, node.on_imu, queue_size=50, tcp_nodelay=True),
        rospy.Subscriber(TOPIC_WHEELS, msgs.wheelSpeeds, node.on_wheels, queue_size=20),
        rospy.Subscriber(
            TOPIC_CHASSIS_STATE, msgs.chassisState, node.on_chassis_state, queue_size=20
        ),
    ]
    rospy.loginfo(
        f"twopoint car: ready: bundle {cfg.bundle}, mode {cfg.mode}, {cfg.speed} m/s, "
        f"{command_topic(node.sender)} at {1.0 / node.runtime.dt_s:.0f} Hz, "
        f"messages from {msgs.origin}, motion {cfg.motion}"
    )
    while rospy.get_rostime().is_zero() and not rospy.is_shutdown():  # /use_sim_time: no /clock yet
        time.sleep(0.005)
    timer = rospy.Timer(rospy.Duration(node.runtime.dt_s), node.on_timer)
    try:
        rospy.spin()
    finally:
        timer.shutdown()
        for s in subs:
            s.unregister()
        node.close()
        info = node.runtime.info()
        rospy.loginfo(
            f"twopoint car: {len(node.rows)} frames, {node.skipped} undecodable, {node.dropped} "
            f"dropped for a newer one, compute p50 "
            f"{info.get('latency_ms_p50', math.nan):.1f} ms p99 {info.get('latency_ms_p99', math.nan):.1f} ms"
        )
    return len(node.rows)
