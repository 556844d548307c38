"""Image messages: encode a BGR frame as sensor_msgs/CompressedImage (JPEG) or Image, decode both.

The car's camera driver publishes JPEG ``CompressedImage`` on ``/left_camera/image_color/compressed``
(or raw ``Image``); everything downstream reads frames through :func:`decode_image`.
"""

from __future__ import annotations

import io
from typing import Any

import cv2
import numpy as np

from twopoint.autorally import FRAME_CAMERA
from twopoint.bags import COMPRESSED_IMAGE, IMAGE, header, msg
from twopoint.errors import TwopointError


def encode_compressed(
    img: np.ndarray, t_ns: int, quality: int = 90, frame_id: str = FRAME_CAMERA
) -> Any:
    """sensor_msgs/CompressedImage (JPEG, format "bgr8; jpeg compressed bgr8") of a BGR frame."""
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise TwopointError(f"JPEG encoding failed for an image of shape {img.shape}")
    return msg(
        COMPRESSED_IMAGE,
        header=header(t_ns, frame_id),
        format="bgr8; jpeg compressed bgr8",
        data=buf.reshape(-1),
    )


def encode_raw(img: np.ndarray, t_ns: int, frame_id: str = FRAME_CAMERA) -> Any:
    """sensor_msgs/Image, encoding bgr8, of a BGR frame."""
    img = np.ascontiguousarray(img, dtype=np.uint8)
    if img.ndim != 3 or img.shape[2] != 3:
        raise TwopointError(f"raw image: expected H x W x 3 BGR, got shape {img.shape}")
    h, w = img.shape[:2]
    return msg(
        IMAGE,
        header=header(t_ns, frame_id),
        height=h,
        width=w,
        encoding="bgr8",
        is_bigendian=0,
        step=w * 3,
        data=img.reshape(-1),
    )


_RAW_CHANNELS = {"bgr8": 3, "rgb8": 3, "bgra8": 4, "rgba8": 4, "mono8": 1, "8UC3": 3, "8UC1": 1}


_REDUCED = {1: cv2.IMREAD_COLOR, 2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4}
REDUCTIONS = tuple(_REDUCED)  # the JPEG scales decode_image can decode at (1/n)


def decode_image(message: Any, reduce: int = 1) -> np.ndarray:
    """BGR uint8 (H, W, 3) frame of a sensor_msgs/CompressedImage or sensor_msgs/Image message.

    Raw encodings: bgr8, rgb8, bgra8, rgba8, mono8 (and 8UC3 as bgr8, 8UC1 as mono8). ``reduce``
    (1, 2 or 4): a JPEG is decoded at 1/reduce of its size by libjpeg's scaled inverse DCT (about
    2.5x faster at 1/2; each side rounded up); a raw image is returned whole.
    """
    if reduce not in _REDUCED:
        raise TwopointError(f"decode_image: reduce={reduce}: expected one of {REDUCTIONS}")
    if hasattr(message, "format"):  # CompressedImage
        img = cv2.imdecode(np.frombuffer(bytes(message.data), np.uint8), _REDUCED[reduce])
        if img is None:
            raise TwopointError(f"CompressedImage: cannot decode data of format '{message.format}'")
        return img
    enc = str(message.encoding)
    if enc not in _RAW_CHANNELS:
        raise TwopointError(
            f"Image: unsupported encoding '{enc}' (use one of {', '.join(_RAW_CHANNELS)})"
        )
    ch = _RAW_CHANNELS[enc]
    h, w, step = int(message.height), int(message.width), int(message.step)
    data = np.frombuffer(
        bytes(message.data) if not isinstance(message.data, np.ndarray) else message.data, np.uint8
    )
    if step < w * ch or len(data) < step * h:
        raise TwopointError(f"Image: {len(data)} bytes do not hold {h}x{w} {enc} with step {step}")
    img = data[: step * h].reshape(h, step)[:, : w * ch].reshape(h, w, ch)
    if enc in ("rgb8",):
        return cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    if enc == "rgba8":
        return cv2.cvtColor(img, cv2.COLOR_RGBA2BGR)
    if enc == "bgra8":
        return cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    if ch == 1:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    return img.copy()


def jpeg_damage(data: bytes) -> str | None:
    """Why the JPEG ``data`` does not decode completely, or None if it does.

    OpenCV's decoder fills a truncated or broken scan with grey and only prints libjpeg's warning,
    so frames are checked here: the SOI and EOI markers, then a full decode by Pillow, which
    raises on a truncated or broken entropy-coded stream.
    """
    from PIL import Image, UnidentifiedImageError

    if (why := jpeg_truncation(data)) is not None:
        return why
    try:
        with Image.open(io.BytesIO(data)) as im:
            im.load()
    except (OSError, UnidentifiedImageError, SyntaxError, ValueError) as exc:
        return str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return None


def jpeg_truncation(data: bytes) -> str | None:
    """The cheap part of :func:`jpeg_damage`: why ``data`` lacks a JPEG's start or end marker."""
    if len(data) < 4 or data[:2] != b"\xff\xd8":
        return "no JPEG start marker"
    if data.rstrip(b"\x00")[-2:] != b"\xff\xd9":
        return "truncated (no JPEG end marker)"
    return None
