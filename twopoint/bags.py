"""ROS1 bag I/O on the rosbags typestore API: AutoRally message types, atomic writing, reading.

Everything that writes a bag goes through :class:`AtomicBagWriter`, so a failed run never leaves a
half-written bag behind: the bag is written under a temporary name and renamed when complete.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from twopoint.atomic import partial_path
from twopoint.errors import TwopointError

AUTORALLY_MSGS = ("wheelSpeeds", "chassisCommand", "chassisState")

# Message type names as the typestore spells them.
IMU = "sensor_msgs/msg/Imu"
NAVSATFIX = "sensor_msgs/msg/NavSatFix"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
ODOMETRY = "nav_msgs/msg/Odometry"
WHEEL_SPEEDS = "autorally_msgs/msg/wheelSpeeds"
CHASSIS_COMMAND = "autorally_msgs/msg/chassisCommand"
CHASSIS_STATE = "autorally_msgs/msg/chassisState"


@cache
def typestore() -> Typestore:
    """ROS1 Noetic typestore with the AutoRally messages registered from their .msg text."""
    store = get_typestore(Stores.ROS1_NOETIC)
    types: dict[str, Any] = {}
    for name in AUTORALLY_MSGS:
        text = resources.files("twopoint").joinpath(f"msg/{name}.msg").read_text()
        types.update(get_types_from_msg(text, f"autorally_msgs/msg/{name}"))
    store.register(types)
    return store


def msg(msgtype: str, **fields: Any) -> Any:
    """Build a message of ``msgtype`` from keyword fields."""
    return typestore().types[msgtype](**fields)


def time_msg(t_ns: int) -> Any:
    """builtin_interfaces/Time from integer nanoseconds."""
    return msg(
        "builtin_interfaces/msg/Time",
        sec=int(t_ns // 1_000_000_000),
        nanosec=int(t_ns % 1_000_000_000),
    )


def header(t_ns: int, frame_id: str, seq: int = 0) -> Any:
    """std_msgs/Header at ``t_ns`` nanoseconds in ``frame_id``."""
    return msg("std_msgs/msg/Header", seq=seq, stamp=time_msg(t_ns), frame_id=frame_id)


def vector3(x: float, y: float, z: float) -> Any:
    """geometry_msgs/Vector3."""
    return msg("geometry_msgs/msg/Vector3", x=float(x), y=float(y), z=float(z))


def odometry(
    t_ns: int,
    position_m: Sequence[float],
    quat_xyzw: Sequence[float],
    linear_body_mps: Sequence[float] = (0.0, 0.0, 0.0),
    angular_body_rps: Sequence[float] = (0.0, 0.0, 0.0),
    frame_id: str = "odom",
    child_frame_id: str = "base_link",
    seq: int = 0,
) -> Any:
    """nav_msgs/Odometry: pose of ``child_frame_id`` in ``frame_id``, twist in ``child_frame_id``."""
    x, y, z = position_m
    qx, qy, qz, qw = quat_xyzw
    pose = msg(
        "geometry_msgs/msg/Pose",
        position=msg("geometry_msgs/msg/Point", x=float(x), y=float(y), z=float(z)),
        orientation=msg(
            "geometry_msgs/msg/Quaternion", x=float(qx), y=float(qy), z=float(qz), w=float(qw)
        ),
    )
    twist = msg(
        "geometry_msgs/msg/Twist",
        linear=vector3(*linear_body_mps),
        angular=vector3(*angular_body_rps),
    )
    cov = np.zeros(36)
    return msg(
        ODOMETRY,
        header=header(t_ns, frame_id, seq=seq),
        child_frame_id=child_frame_id,
        pose=msg("geometry_msgs/msg/PoseWithCovariance", pose=pose, covariance=cov),
        twist=msg("geometry_msgs/msg/TwistWithCovariance", twist=twist, covariance=cov),
    )


def stamp_ns(hdr: Any) -> int:
    """Header stamp as integer nanoseconds."""
    return int(hdr.stamp.sec) * 1_000_000_000 + int(hdr.stamp.nanosec)


class AtomicBagWriter:
    """ROS1 bag writer that writes ``<dir>/.<name>.partial`` and renames it to ``path`` on success.

    Use as a context manager; on an exception the partial file is removed and ``path`` is untouched.
    """

    def __init__(self, path: str | os.PathLike[str], overwrite: bool = False) -> None:
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise TwopointError(f"{self.path}: output exists; remove it or choose another out=")
        self._tmp = partial_path(self.path)
        self._writer: Writer | None = None
        self._connections: dict[str, Any] = {}
        self._types: dict[str, str] = {}

    def __enter__(self) -> AtomicBagWriter:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self._tmp.exists():
            self._tmp.unlink()
        self._writer = Writer(self._tmp)
        self._writer.open()
        return self

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Declare ``topic`` with ``msgtype`` (idempotent)."""
        assert self._writer is not None, "use AtomicBagWriter as a context manager"
        if topic in self._connections:
            if self._types[topic] != msgtype:
                raise TwopointError(
                    f"{topic}: declared as {self._types[topic]}, written as {msgtype}"
                )
            return
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=typestore()
        )
        self._types[topic] = msgtype

    def write(self, topic: str, t_ns: int, message: Any) -> None:
        """Serialise ``message`` and write it on ``topic`` at bag time ``t_ns``."""
        assert self._writer is not None, "use AtomicBagWriter as a context manager"
        msgtype = type(message).__msgtype__
        self.add_topic(topic, msgtype)
        data = typestore().serialize_ros1(message, msgtype)
        self._writer.write(self._connections[topic], int(t_ns), data)

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        assert self._writer is not None
        try:
            self._writer.close()
        finally:
            if exc_type is None:
                os.replace(self._tmp, self.path)
            elif self._tmp.exists():
                self._tmp.unlink()


@dataclass(frozen=True)
class BagMessage:
    """One deserialised message: topic, bag time in ns, the message object."""

    topic: str
    t_ns: int
    msg: Any


def open_bag(paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]]) -> AnyReader:
    """AnyReader over one or more bags (not yet opened); clear error if a file is missing."""
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    resolved = [Path(p) for p in paths]
    for p in resolved:
        if not p.is_file():
            raise TwopointError(f"{p}: bag not found")
    return AnyReader(resolved, default_typestore=typestore())


def bag_topics(path: str | os.PathLike[str]) -> dict[str, str]:
    """Topic -> message type of a bag."""
    with open_bag(path) as reader:
        return {c.topic: c.msgtype for c in reader.connections}


def read_messages(path: str | os.PathLike[str], topics: Sequence[str]) -> Iterator[BagMessage]:
    """Deserialised messages on ``topics`` in bag-time order.

    Raises TwopointError naming the missing topics and listing those the bag has.
    """
    with open_bag(path) as reader:
        have = {c.topic for c in reader.connections}
        missing = [t for t in topics if t not in have]
        if missing:
            raise TwopointError(
                f"{path}: missing topic(s) {', '.join(missing)}; the bag has: {', '.join(sorted(have))}"
            )
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, t_ns, raw in reader.messages(connections=conns):
            yield BagMessage(conn.topic, t_ns, reader.deserialize(raw, conn.msgtype))
