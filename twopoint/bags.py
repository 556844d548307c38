"""ROS1 bag I/O on the rosbags typestore API: AutoRally message types, atomic writing, reading.

Everything that writes a bag goes through :class:`AtomicBagWriter`, so a failed run never leaves a
half-written bag behind: the bag is written under a temporary name and renamed when complete.
"""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Collection, Generator, Iterator, Sequence
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection
from rosbags.rosbag1 import ReaderError, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from twopoint.atomic import ensure_parent, partial_path
from twopoint.errors import TwopointError

AUTORALLY_MSGS = ("wheelSpeeds", "chassisCommand", "chassisState", "runstop")
ROS1_MAGIC = b"#ROSBAG V2.0\n"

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


def chassis_command(t_ns: int, command: Any) -> Any:
    """autorally_msgs/chassisCommand of a :class:`twopoint.autorally.ChassisCommand` at ``t_ns``."""
    return msg(
        CHASSIS_COMMAND,
        header=header(t_ns, command.sender),
        sender=command.sender,
        throttle=float(command.throttle),
        steering=float(command.steering),
        frontBrake=float(command.front_brake),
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
        ensure_parent(self.path)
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
            if exc_type is None:
                os.replace(self._tmp, self.path)
        finally:
            # after a failure (the body's, the close's or the rename's) no partial bag stays
            with contextlib.suppress(OSError):
                self._tmp.unlink(missing_ok=True)


@dataclass(frozen=True)
class BagMessage:
    """One deserialised message: topic, bag time in ns, the message object."""

    topic: str
    t_ns: int
    msg: Any


class BagReader(AnyReader):
    """AnyReader over ROS1 bags whose read failures are TwopointError naming the bag.

    rosbags raises its own errors (and struct, zlib, bz2, lz4 ones) while opening, and lazily while
    iterating messages or deserialising them; all become one message naming the file.
    """

    def open(self) -> None:
        """Open the bags and read their index."""
        try:
            super().open()
        except Exception as exc:  # rosbags' reading code only: any failure is a bad bag
            raise _bag_error(self.paths, exc, "cannot read the bag") from exc

    def messages(
        self,
        connections: Collection[Connection] = (),
        start: int | None = None,
        stop: int | None = None,
    ) -> Generator[tuple[Connection, int, bytes], None, None]:
        """AnyReader.messages, failing with TwopointError on damaged chunk data."""
        it = super().messages(connections=connections, start=start, stop=stop)
        try:
            while True:
                try:
                    item = next(it)
                except StopIteration:
                    return
                except Exception as exc:  # only rosbags' code runs inside next()
                    raise _bag_error(self.paths, exc, "damaged message data") from exc
                yield item
        finally:
            it.close()

    def deserialize(self, rawdata: bytes, typ: str) -> Any:
        """AnyReader.deserialize, failing with TwopointError on a message that does not decode."""
        try:
            return super().deserialize(rawdata, typ)
        except Exception as exc:  # garbage bytes fail in many ways (struct, index, unicode)
            raise _bag_error(self.paths, exc, f"damaged {typ} message") from exc


def _bag_error(paths: Sequence[Path], exc: BaseException, what: str) -> TwopointError:
    """``<bag>: <what>: <rosbags' reason>``, with advice for an unindexed or truncated bag."""
    where = ", ".join(str(p) for p in paths)
    if isinstance(exc, TwopointError):
        return exc
    text = " ".join(str(exc).split())
    reason = text or type(exc).__name__
    if "not indexed" in reason:
        return TwopointError(
            f"{where}: the bag is not indexed (its recording was not closed); run `rosbag reindex {where}`"
        )
    if m := re.match(r"Bag index looks damaged: \('(?P<why>.*)',\)$", reason):
        return TwopointError(
            f"{where}: truncated or damaged bag, its index cannot be read ({m['why']}); "
            f"`rosbag reindex {where}` may recover a cut-off recording"
        )
    if text and not isinstance(exc, (ReaderError, AnyReaderError)):
        reason = f"{type(exc).__name__}: {text}"
    return TwopointError(f"{where}: {what}: {reason}")


def _check_ros1_bag(p: Path) -> None:
    """TwopointError unless ``p`` is a ROS1 bag file by name and magic (ROS2 bags get advice)."""
    ros2 = "ROS2 bags are not supported; convert with `rosbags-convert`"
    if p.is_dir():
        if (p / "metadata.yaml").is_file() or any(
            f.suffix in (".db3", ".mcap") for f in p.iterdir()
        ):
            raise TwopointError(f"{p}: {ros2}")
        raise TwopointError(f"{p}: is a directory, not a ROS1 bag")
    if not p.exists():
        raise TwopointError(f"{p}: bag not found")
    if p.suffix in (".db3", ".mcap"):
        raise TwopointError(f"{p}: {ros2}")
    try:
        with p.open("rb") as fh:
            head = fh.read(len(ROS1_MAGIC))
    except OSError as exc:
        raise TwopointError(f"{p}: cannot read the bag: {exc.strerror}") from exc
    if not head:
        raise TwopointError(f"{p}: empty file (0 bytes), not a ROS1 bag")
    if head != ROS1_MAGIC:
        if head.startswith(b"#ROSBAG V"):
            raise TwopointError(f"{p}: unsupported bag version (only ROS1 bag format 2.0 is read)")
        raise TwopointError(f"{p}: not a ROS1 bag (it does not start with '#ROSBAG V2.0')")
    if p.suffix != ".bag":
        raise TwopointError(f"{p}: a ROS1 bag must be named *.bag (rosbags reads others as ROS2)")


def open_bag(paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]]) -> BagReader:
    """Reader over one or more ROS1 bags (not yet opened); TwopointError naming a bad file.

    A missing file, a directory (ROS2 bags are refused), an empty or non-bag file fail here;
    a truncated, unindexed or damaged bag fails when the reader is opened or iterated.
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    resolved = [Path(p) for p in paths]
    if not resolved:
        raise TwopointError("no bag given")
    for p in resolved:
        _check_ros1_bag(p)
    try:
        return BagReader(resolved, default_typestore=typestore())
    except Exception as exc:  # rosbags' constructor: the files vanished or cannot be read
        raise _bag_error(resolved, exc, "cannot read the bag") from exc


def bag_topics(path: str | os.PathLike[str]) -> dict[str, str]:
    """Topic -> message type of a bag."""
    with open_bag(path) as reader:
        return {c.topic: c.msgtype for c in reader.connections}


def read_messages(path: str | os.PathLike[str], topics: Sequence[str]) -> Iterator[BagMessage]:
    """Deserialised messages on ``topics`` in bag-time order.

    Raises TwopointError naming the missing topics and listing those the bag has, and naming the
    bag if it is damaged (also part-way through).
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


@dataclass(frozen=True)
class SliceReport:
    """What :func:`slice_bag` wrote: messages per topic, the kept span (bag time, ns)."""

    messages: dict[str, int]
    dropped_topics: list[str]
    start_ns: int
    end_ns: int
    bag_start_ns: int


def slice_bag(
    src: str | os.PathLike[str],
    dst: str | os.PathLike[str],
    start_s: float,
    end_s: float | None = None,
    drop_topics: Sequence[str] = (),
    overwrite: bool = False,
) -> SliceReport:
    """Copy the messages of ``src`` with bag times in [start, end] (s from its first message) to ``dst``.

    The raw serialised bytes are copied, so messages are bit-identical; every kept connection keeps
    its topic, type, message definition, md5sum, callerid and latching; messages stay in bag-time
    order (ties in the reader's order). ``drop_topics`` must name topics of the bag. ``end_s`` None:
    to the end. The bag is written atomically (``dst`` appears only when complete).
    """
    if start_s < 0 or not np.isfinite(start_s):
        raise TwopointError(f"start_s={start_s}: needs a time >= 0 (s from the bag start)")
    if end_s is not None and not end_s > start_s:
        raise TwopointError(f"end_s={end_s}: must be later than start_s={start_s}")
    if Path(dst).resolve() == Path(src).resolve():
        raise TwopointError(f"out={dst}: is the input bag; choose another out=")
    with open_bag(src) as reader:
        topics = {c.topic for c in reader.connections}
        unknown = [t for t in drop_topics if t not in topics]
        if unknown:
            raise TwopointError(
                f"{src}: drop_topics names {', '.join(unknown)}, not in the bag; "
                f"it has: {', '.join(sorted(topics))}"
            )
        t0 = int(reader.start_time)
        lo = t0 + round(start_s * 1e9)
        hi = int(reader.end_time) if end_s is None else t0 + round(end_s * 1e9)
        if lo > int(reader.end_time):
            span = (int(reader.end_time) - t0) * 1e-9
            raise TwopointError(f"{src}: start_s={start_s} is past the bag's end ({span:.3f} s)")
        keep = [c for c in reader.connections if c.topic not in set(drop_topics)]
        counts: dict[str, int] = {}
        with AtomicBagWriter(dst, overwrite=overwrite) as out:
            assert out._writer is not None
            conns: dict[int, Connection] = {}
            made: dict[tuple[Any, ...], Connection] = {}
            for c in keep:
                ext = c.ext
                key = (
                    c.topic,
                    c.msgtype,
                    c.digest,
                    getattr(ext, "callerid", None),
                    getattr(ext, "latching", None),
                )
                if key not in made:
                    made[key] = out._writer.add_connection(
                        c.topic,
                        c.msgtype,
                        msgdef=c.msgdef.data,
                        md5sum=c.digest,
                        callerid=key[3],
                        latching=key[4],
                    )
                conns[c.id] = made[key]
            # rosbags' stop is exclusive: hi + 1 keeps a message stamped at end_s
            for conn, t_ns, raw in reader.messages(connections=keep, start=lo, stop=hi + 1):
                out._writer.write(conns[conn.id], t_ns, raw)
                counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if not counts:
                raise TwopointError(
                    f"{src}: no message between start_s={start_s} and end_s={end_s}"
                )
    return SliceReport(counts, sorted(set(drop_topics)), lo, hi, t0)
