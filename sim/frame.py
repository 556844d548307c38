"""Pick one camera frame of a bag and save it as PNG (``twopoint frame``).

    twopoint frame bag=<bag> out=<png> [t=<s from start> | index=<n>] [lead_visible=true]

The camera topic is /left_camera/image_color/compressed (JPEG) or /left_camera/image_color (raw
Image), whichever the bag has (``topic=`` picks another). ``lead_visible=true`` on a follow bag
(``<dir>/follow.bag`` next to ``<dir>/follow_lead.bag``) picks the first frame, at or after ``t``,
in which the leading car is in view: the lead's ground truth (/ground_truth/state of the lead bag)
is projected with the trailing car's ground truth and the camera intrinsics of
/left_camera/camera_info with the extrinsics of configs/camera/autorally.yaml (``extrinsics=``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from twopoint.atomic import write_bytes
from twopoint.autorally import TOPIC_IMAGE_COMPRESSED, TOPIC_IMAGE_RAW
from twopoint.bags import bag_topics, open_bag
from twopoint.camera import CameraModel, camera_from_bag, car_box_px
from twopoint.errors import TwopointError
from twopoint.images import decode_image
from twopoint.poses import read_ground_truth


@dataclass
class FrameConfig:
    """bag: input bag; out: PNG to write; t (s from the bag start) or index picks the frame."""

    bag: str = ""
    out: str = ""
    t: float | None = None
    index: int | None = None
    lead_visible: bool = False
    lead_bag: str = ""  # default: <bag dir>/<bag stem>_lead.bag
    topic: str = ""  # default: the compressed camera topic, else the raw one
    min_box_px: float = 12.0  # lead "in view": projected box at least this tall (pixels) ...
    min_inside: float = 0.9  # ... and at least this fraction of its 2D box inside the image
    extrinsics: str = ""  # camera extrinsics YAML; "" = configs/camera/autorally.yaml
    overwrite: bool = False


def lead_in_view(
    camera: CameraModel,
    world_T_base: np.ndarray,
    world_T_lead: np.ndarray,
    min_box_px: float,
    min_inside: float,
) -> bool:
    """Whether the lead's 1.0 x 0.6 x 0.4 m box is in front of the camera and in the image."""
    box = car_box_px(camera, world_T_base, world_T_lead)
    if box is None:
        return False
    lo, hi = np.array(box[:2]), np.array(box[2:])
    area = float(np.prod(hi - lo))
    if hi[1] - lo[1] < min_box_px or area <= 0:
        return False
    clo = np.maximum(lo, 0.0)
    chi = np.minimum(hi, [camera.width, camera.height])
    inside = float(np.prod(np.maximum(chi - clo, 0.0))) / area
    return inside >= min_inside


def _camera_topic(cfg: FrameConfig) -> str:
    topics = bag_topics(cfg.bag)
    if cfg.topic:
        if cfg.topic not in topics:
            raise TwopointError(
                f"{cfg.bag}: no topic {cfg.topic}; the bag has: {', '.join(sorted(topics))}"
            )
        return cfg.topic
    for t in (TOPIC_IMAGE_COMPRESSED, TOPIC_IMAGE_RAW):
        if t in topics:
            return t
    raise TwopointError(
        f"{cfg.bag}: no camera topic ({TOPIC_IMAGE_COMPRESSED} or {TOPIC_IMAGE_RAW}); "
        f"the bag has: {', '.join(sorted(topics)) or 'no topics'}"
    )


def _lead_bag(cfg: FrameConfig) -> Path:
    if cfg.lead_bag:
        p = Path(cfg.lead_bag)
    else:
        b = Path(cfg.bag)
        p = b.with_name(f"{b.stem}_lead{b.suffix}")
    if not p.is_file():
        raise TwopointError(
            f"{p}: lead bag not found (lead_visible=true needs a follow bag with its _lead bag, or lead_bag=)"
        )
    return p


def write_png(img: np.ndarray, out: Path) -> None:
    """Write ``img`` as PNG atomically (temporary name, then rename)."""
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise TwopointError(f"{out}: PNG encoding failed")
    write_bytes(out, buf.tobytes())


def select_frame(cfg: FrameConfig) -> tuple[np.ndarray, int, float, str]:
    """The chosen frame: (BGR image, index among camera messages, seconds from bag start, topic)."""
    if cfg.t is not None and cfg.index is not None:
        raise TwopointError("give t= or index=, not both")
    if cfg.t is not None and cfg.t < 0:
        raise TwopointError(f"t={cfg.t}: must be >= 0 (seconds from the bag start)")
    if cfg.index is not None and cfg.index < 0:
        raise TwopointError(f"index={cfg.index}: must be >= 0")
    topic = _camera_topic(cfg)
    check = None
    if cfg.lead_visible:
        if cfg.index is not None:
            raise TwopointError(
                "lead_visible=true picks the frame itself; use t= to start later, not index="
            )
        lead = read_ground_truth(_lead_bag(cfg))
        ego = read_ground_truth(cfg.bag)
        camera = camera_from_bag(cfg.bag, cfg.extrinsics or None)

        def check(t_ns: int) -> bool:
            if not (ego.covers(t_ns) and lead.covers(t_ns)):
                return False
            return lead_in_view(camera, ego.at(t_ns), lead.at(t_ns), cfg.min_box_px, cfg.min_inside)

    with open_bag(cfg.bag) as reader:
        start = reader.start_time
        t_min = start + int(round((cfg.t or 0.0) * 1e9))
        conns = [c for c in reader.connections if c.topic == topic]
        n = 0
        for conn, t_ns, raw in reader.messages(connections=conns):
            i = n
            n += 1
            if cfg.index is not None and i != cfg.index:
                continue
            if t_ns < t_min:
                continue
            if check is not None and not check(t_ns):
                continue
            img = decode_image(reader.deserialize(raw, conn.msgtype))
            return img, i, (t_ns - start) / 1e9, topic
        duration = (reader.end_time - start) / 1e9
    if cfg.lead_visible:
        raise TwopointError(f"{cfg.bag}: no frame on {topic} with the leading car in view")
    if cfg.index is not None:
        raise TwopointError(f"index={cfg.index}: {cfg.bag} has only {n} frames on {topic}")
    raise TwopointError(
        f"t={cfg.t}: beyond the last frame on {topic} of {cfg.bag} ({duration:.2f} s long)"
    )


def save_frame(cfg: FrameConfig) -> str:
    """Write the selected frame of ``cfg.bag`` as PNG at ``cfg.out``; a one-line summary."""
    if not cfg.bag:
        raise TwopointError("bag= is required (a ROS1 bag with a camera topic)")
    if not cfg.out:
        raise TwopointError("out= is required (the PNG to write)")
    out = Path(cfg.out)
    if out.suffix.lower() != ".png":
        raise TwopointError(f"out={out}: must end in .png")
    if out.exists() and not cfg.overwrite:
        raise TwopointError(
            f"{out}: output exists; remove it, choose another out= or set overwrite=true"
        )
    img, i, t_s, topic = select_frame(cfg)
    write_png(img, out)
    return f"{out}: frame {i} of {topic} at t={t_s:.3f} s ({img.shape[1]}x{img.shape[0]})"
