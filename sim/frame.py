"""``twopoint frame``: save one camera frame of a bag as PNG.

    twopoint frame bag=<bag> out=<png> [t=<s from start> | index=<n>] [lead_visible=true]

The camera topic is /left_camera/image_color/compressed (JPEG) or /left_camera/image_color (raw
Image), whichever the bag has (``topic=`` picks another). ``lead_visible=true`` on a follow bag
(``<dir>/follow.bag`` next to ``<dir>/follow_lead.bag``) picks the first frame, at or after ``t``,
in which the leading car is in view: the lead's ground truth (/ground_truth/state of the lead bag)
is projected with the trailing car's ground truth and the camera intrinsics of
/left_camera/camera_info (mount: :class:`~twopoint.sim.camera.CameraModel` default).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from twopoint.app import hydra_command
from twopoint.atomic import write_bytes
from twopoint.bags import bag_topics, open_bag, read_messages, stamp_ns
from twopoint.errors import TwopointError
from twopoint.sim.camera import (
    CAMERA_INFO_TOPIC,
    CAMERA_TOPIC,
    NEAR_M,
    RAW_CAMERA_TOPIC,
    CameraModel,
    car_box_corners_base,
    decode_image,
    project_world_points,
)

GROUND_TRUTH_TOPIC = "/ground_truth/state"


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
    overwrite: bool = False


@dataclass(frozen=True)
class Trajectory:
    """Planar ground-truth poses: t_ns (N,), x_m, y_m, yaw_rad (unwrapped)."""

    t_ns: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray

    def world_T_base(self, t_ns: int) -> np.ndarray:
        """Pose at ``t_ns`` (linear interpolation, clamped at the ends)."""
        t = float(t_ns)
        tt = self.t_ns.astype(float)
        x, y = np.interp(t, tt, self.x_m), np.interp(t, tt, self.y_m)
        yaw = np.interp(t, tt, self.yaw_rad)
        c, s = np.cos(yaw), np.sin(yaw)
        return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, 0.095], [0, 0, 0, 1.0]])


def read_ground_truth(path: str | os.PathLike[str]) -> Trajectory:
    """The /ground_truth/state poses of a bag."""
    t, x, y, yaw = [], [], [], []
    for m in read_messages(path, [GROUND_TRUTH_TOPIC]):
        p = m.msg.pose.pose
        q = p.orientation
        t.append(stamp_ns(m.msg.header))
        x.append(p.position.x)
        y.append(p.position.y)
        yaw.append(np.arctan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z)))
    if not t:
        raise TwopointError(f"{path}: no messages on {GROUND_TRUTH_TOPIC}")
    order = np.argsort(np.asarray(t), kind="stable")
    return Trajectory(
        np.asarray(t, dtype=np.int64)[order],
        np.asarray(x)[order],
        np.asarray(y)[order],
        np.unwrap(np.asarray(yaw)[order]),
    )


def camera_from_info(path: str | os.PathLike[str]) -> CameraModel:
    """Camera model with the intrinsics of the bag's first CameraInfo and the AutoRally mount."""
    for m in read_messages(path, [CAMERA_INFO_TOPIC]):
        info = m.msg
        default = CameraModel.autorally(int(info.width), int(info.height))
        return CameraModel(
            K=np.asarray(info.K, dtype=float).reshape(3, 3),
            width=int(info.width),
            height=int(info.height),
            base_T_cam=default.base_T_cam,
        )
    raise TwopointError(f"{path}: no messages on {CAMERA_INFO_TOPIC}")


def lead_in_view(
    camera: CameraModel,
    world_T_base: np.ndarray,
    world_T_lead: np.ndarray,
    min_box_px: float,
    min_inside: float,
) -> bool:
    """Whether the lead's 1.0 x 0.6 x 0.4 m box is in front of the camera and in the image."""
    corners = car_box_corners_base() @ world_T_lead[:3, :3].T + world_T_lead[:3, 3]
    uv, z = project_world_points(camera, world_T_base, corners)
    if np.any(z <= NEAR_M):
        return False
    lo, hi = uv.min(axis=0), uv.max(axis=0)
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
    for t in (CAMERA_TOPIC, RAW_CAMERA_TOPIC):
        if t in topics:
            return t
    raise TwopointError(
        f"{cfg.bag}: no camera topic ({CAMERA_TOPIC} or {RAW_CAMERA_TOPIC}); "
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
        camera = camera_from_info(cfg.bag)

        def check(t_ns: int) -> bool:
            return lead_in_view(
                camera,
                ego.world_T_base(t_ns),
                lead.world_T_base(t_ns),
                cfg.min_box_px,
                cfg.min_inside,
            )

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


@hydra_command("frame", FrameConfig)
def main(cfg: FrameConfig) -> None:
    """Save the selected camera frame of ``cfg.bag`` as PNG at ``cfg.out``."""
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
    print(f"{out}: frame {i} of {topic} at t={t_s:.3f} s ({img.shape[1]}x{img.shape[0]})")


if __name__ == "__main__":
    main()
