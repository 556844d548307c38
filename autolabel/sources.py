"""What a labelling job reads: camera frames of a bag, its calibration, poses, the centerline.

Only what a real AutoRally run leaves is read: the bag's camera topic and CameraInfo, the
localizer's poses (TUM, or a bag's ``/pose_estimate``), the surveyed centerline CSV and the
extrinsics file. Nothing here knows the simulator.
"""

from __future__ import annotations

import hashlib
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from twopoint.autorally import TOPIC_CAMERA_INFO, TOPIC_IMAGE_COMPRESSED, TOPIC_IMAGE_RAW
from twopoint.bags import CAMERA_INFO, COMPRESSED_IMAGE, IMAGE, open_bag, read_messages, stamp_ns
from twopoint.camera import CameraModel, camera_from_info, load_extrinsics, load_intrinsics
from twopoint.errors import TwopointError
from twopoint.images import decode_image
from twopoint.poses import Trajectory, read_pose_estimate, read_tum

CAMERA_TYPES = (COMPRESSED_IMAGE, IMAGE)


@dataclass(frozen=True)
class Frame:
    """One camera frame: exposure stamp (header, ns), JPEG bytes as recorded (or encoded once from
    a raw Image), and whether they were re-encoded."""

    stamp_ns: int
    jpeg: bytes
    encoded_here: bool


def sha256_file(path: str | os.PathLike[str]) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def file_record(path: str | os.PathLike[str]) -> dict[str, object]:
    """``{path, sha256, size}`` of a source file, for a manifest."""
    p = Path(path)
    return {"path": str(p), "sha256": sha256_file(p), "size": p.stat().st_size}


def camera_topic(bag: str | os.PathLike[str], topic: str = "") -> tuple[str, str, int]:
    """(topic, message type, message count) of the bag's camera: ``topic`` if given, else the
    compressed AutoRally topic, else the raw one, else the only image topic of the bag."""
    with open_bag(bag) as reader:
        have = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
    if topic:
        if topic not in have:
            raise TwopointError(f"{bag}: no topic {topic}; the bag has: {', '.join(sorted(have))}")
        if have[topic][0] not in CAMERA_TYPES:
            raise TwopointError(f"{bag}: {topic} is {have[topic][0]}, not CompressedImage or Image")
        return topic, *have[topic]
    for t in (TOPIC_IMAGE_COMPRESSED, TOPIC_IMAGE_RAW):
        if t in have and have[t][0] in CAMERA_TYPES:
            return t, *have[t]
    images = sorted(t for t, (typ, _) in have.items() if typ in CAMERA_TYPES)
    if len(images) == 1:
        return images[0], *have[images[0]]
    if not images:
        raise TwopointError(
            f"{bag}: no camera topic (CompressedImage or Image); the bag has: {', '.join(sorted(have))}"
        )
    raise TwopointError(f"{bag}: several image topics ({', '.join(images)}); pick one with topic=")


def read_camera(
    bag: str | os.PathLike[str],
    intrinsics: str = "",
    extrinsics: str = "",
    info_topic: str = TOPIC_CAMERA_INFO,
) -> tuple[CameraModel, str]:
    """The camera model and where its intrinsics came from: ``intrinsics`` (a ROS calibration
    YAML) if given, else the bag's first CameraInfo on ``info_topic``; extrinsics from the file
    (default: the packaged ``configs/camera/autorally.yaml``)."""
    base_T_cam = load_extrinsics(extrinsics or None)
    if intrinsics:
        return load_intrinsics(intrinsics, base_T_cam), str(intrinsics)
    with open_bag(bag) as reader:
        has_info = any(
            c.topic == info_topic and c.msgtype == CAMERA_INFO for c in reader.connections
        )
    if not has_info:
        raise TwopointError(
            f"{bag}: no CameraInfo on {info_topic}; give the intrinsics as intrinsics=<camera.yaml> "
            "(ROS camera_calibration format)"
        )
    for m in read_messages(bag, [info_topic]):
        return camera_from_info(m.msg, base_T_cam), f"{bag}:{info_topic}"
    raise TwopointError(f"{bag}: no messages on {info_topic}")  # pragma: no cover


def read_poses(path: str | os.PathLike[str]) -> Trajectory:
    """Localization poses: a TUM file, or the ``/pose_estimate`` of a ``.bag``."""
    p = Path(path)
    if p.suffix == ".bag":
        return read_pose_estimate(p)
    return read_tum(p)


def jpeg_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a JPEG's SOF marker, or None if none is found."""
    i = 2
    n = len(data)
    if n < 4 or data[:2] != b"\xff\xd8":
        return None
    while i + 9 < n:
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2 : i + 4])
        if marker in (0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF):
            h, w = struct.unpack(">HH", data[i + 5 : i + 9])
            return int(w), int(h)
        i += 2 + length
    return None


def frames(
    bag: str | os.PathLike[str], topic: str, jpeg_quality: int = 95
) -> Iterator[tuple[Frame, int, int]]:
    """Each frame of ``topic`` with its (width, height), by the header's exposure stamp.

    CompressedImage JPEG bytes are passed through untouched; a raw Image (or a PNG
    CompressedImage) is encoded once as JPEG at ``jpeg_quality``.
    """
    for m in read_messages(bag, [topic]):
        t = stamp_ns(m.msg.header)
        if hasattr(m.msg, "format") and "png" not in str(m.msg.format).lower():
            data = bytes(m.msg.data)
            size = jpeg_size(data)
            if size is None:
                raise TwopointError(f"{bag}: {topic} frame at {t} ns is not a JPEG")
            yield Frame(t, data, False), *size
            continue
        img = decode_image(m.msg)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if not ok:
            raise TwopointError(f"{bag}: {topic} frame at {t} ns: JPEG encoding failed")
        yield Frame(t, np.asarray(buf).tobytes(), True), img.shape[1], img.shape[0]
