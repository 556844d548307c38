"""The pinhole camera model: intrinsics, extrinsics (base_link -> optical frame), projection.

Frames: the optical frame is z forward, x right, y down (ROS's ``*_optical_frame``). The
extrinsics file (``configs/camera/autorally.yaml``) gives the camera BODY frame (x forward, y
left, z up) in base_link as a translation and tf2 roll-pitch-yaw; positive pitch looks down.
Intrinsics come from a bag's ``sensor_msgs/CameraInfo`` (what the car's camera driver publishes),
or from the AutoRally calibration scaled to an image size with the pixel-centre convention
``c' = (c + 0.5) * scale - 0.5``.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from twopoint.autorally import (
    CAMERA_CALIBRATION,
    CAMERA_MOUNT_M,
    CAMERA_PITCH_DEG,
    FRAME_CAMERA,
    TOPIC_CAMERA_INFO,
)
from twopoint.bags import CAMERA_INFO, header, msg, read_messages
from twopoint.errors import TwopointError
from twopoint.poses import rpy_matrix

# optical axes in the camera body frame: z_opt = +x_body, x_opt = -y_body, y_opt = -z_body
BODY_R_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
DEFAULT_EXTRINSICS = "camera/autorally.yaml"  # inside the twopoint.configs package


@dataclass(frozen=True, eq=False)
class CameraModel:
    """Pinhole camera with plumb-bob distortion: K (3x3, pixels), image size, mount base_T_cam
    (4x4, optical frame), D (k1, k2, p1, p2[, k3]; zeros: an ideal or rectified camera).
    :func:`project_world_points` distorts, :func:`undistort_pixels` undoes it."""

    K: np.ndarray
    width: int
    height: int
    base_T_cam: np.ndarray
    D: np.ndarray = field(default_factory=lambda: np.zeros(5))
    frame_id: str = FRAME_CAMERA

    @classmethod
    def autorally(
        cls, width: int = 640, height: int = 512, pitch_deg: float = CAMERA_PITCH_DEG
    ) -> CameraModel:
        """The AutoRally calibration scaled to ``width`` x ``height``, at the AutoRally mount."""
        if not (16 <= width <= 4096 and 16 <= height <= 4096):
            raise TwopointError(f"camera size {width}x{height}: width and height must be 16..4096")
        return cls(
            K=scaled_autorally_K(width, height),
            width=int(width),
            height=int(height),
            base_T_cam=mount_matrix(CAMERA_MOUNT_M, (0.0, np.deg2rad(pitch_deg), 0.0)),
        )

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])


def scaled_autorally_K(width: int, height: int) -> np.ndarray:
    """The AutoRally left-camera K scaled from 1280x1024 to ``width`` x ``height``."""
    cal = CAMERA_CALIBRATION
    sx, sy = width / cal["width"], height / cal["height"]
    return np.array(
        [
            [cal["fx"] * sx, 0.0, (cal["cx"] + 0.5) * sx - 0.5],
            [0.0, cal["fy"] * sy, (cal["cy"] + 0.5) * sy - 0.5],
            [0.0, 0.0, 1.0],
        ]
    )


def mount_matrix(translation_m: Any, rpy_rad: Any) -> np.ndarray:
    """base_T_cam (4x4, optical frame) of a camera body at ``translation_m`` with tf2 ``rpy_rad``."""
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(rpy_rad) @ BODY_R_OPTICAL
    T[:3, 3] = np.asarray(translation_m, dtype=float)
    return T


# ----- projection ----------------------------------------------------------------------------------
def cam_T_world(camera: CameraModel, world_T_base: np.ndarray) -> np.ndarray:
    """4x4 transform from the world to the optical frame for the car at ``world_T_base``."""
    return np.linalg.inv(np.asarray(world_T_base, dtype=float) @ camera.base_T_cam)


def project_world_points(
    camera: CameraModel, world_T_base: np.ndarray, points_world: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (N, 2) and optical depth z (N,) of world points (N, 3) seen from a pose.

    The full 6-DoF pose is used (r ~ K cam_T_base base_T_world q). Pixels are meaningless where
    z <= 0 (behind the camera); callers check z.
    """
    P = np.atleast_2d(np.asarray(points_world, dtype=float))
    T = cam_T_world(camera, world_T_base)
    pc = P @ T[:3, :3].T + T[:3, 3]
    z = pc[:, 2]
    if not np.any(camera.D):
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = (pc @ camera.K.T)[:, :2] / z[:, None]
        return uv, z
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = pc[:, :2] / z[:, None]
    return pixels_of_normalized(camera, xy), z


def pixels_of_normalized(camera: CameraModel, xy: np.ndarray) -> np.ndarray:
    """Pixels (N, 2) of ``camera`` (K and its distortion D) of normalized coordinates (N, 2)."""
    K = camera.K
    d = distort_normalized(camera.D, np.atleast_2d(np.asarray(xy, dtype=float)))
    return np.c_[K[0, 0] * d[:, 0] + K[0, 1] * d[:, 1] + K[0, 2], K[1, 1] * d[:, 1] + K[1, 2]]


def plumb_bob(D: np.ndarray) -> tuple[float, float, float, float, float]:
    """(k1, k2, p1, p2, k3) of a distortion vector of any length up to 5 (missing ones 0)."""
    d = np.zeros(5)
    d[: min(len(D), 5)] = np.asarray(D, dtype=float)[:5]
    return float(d[0]), float(d[1]), float(d[2]), float(d[3]), float(d[4])


def fold_radius(D: np.ndarray) -> float:
    """The normalized radius where r (1 + k1 r^2 + k2 r^4 + k3 r^6) stops increasing (inf if it
    never does within 10): beyond it the plumb-bob polynomial folds back and means nothing."""
    return _fold_radius(plumb_bob(D))


@functools.lru_cache(maxsize=64)
def _fold_radius(coeffs: tuple[float, float, float, float, float]) -> float:
    k1, k2, _, _, k3 = coeffs  # cached: every projection of a distorting camera asks
    r = np.linspace(0.0, 10.0, 10001)
    slope = 1 + 3 * k1 * r**2 + 5 * k2 * r**4 + 7 * k3 * r**6
    bad = np.nonzero(slope <= 0)[0]
    return float(r[bad[0]]) if bad.size else math.inf


def distort_normalized(D: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Plumb-bob distortion (OpenCV's model) of normalized coordinates (N, 2). Rays beyond the
    lens's fold radius go far outside any image (x 1e3), never back into it."""
    k1, k2, p1, p2, k3 = plumb_bob(D)
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    out = np.c_[xd, yd]
    beyond = ~(np.sqrt(r2) < fold_radius(D))
    out[beyond] = xy[beyond] * 1e3
    return out


def undistort_pixels(camera: CameraModel, uv: np.ndarray) -> np.ndarray:
    """Normalized pinhole coordinates (N, 2) of pixels ``uv`` (N, 2) of ``camera``."""
    return undistort_normalized(camera.K, camera.D, uv)


def undistort_normalized(K: np.ndarray, D: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Normalized pinhole coordinates (N, 2) of pixels ``uv`` (N, 2) of intrinsics K with the
    distortion D (OpenCV's iterative inverse, to 1e-10; D all zero: K^-1)."""
    import cv2

    pts = np.ascontiguousarray(np.asarray(uv, dtype=np.float64).reshape(-1, 1, 2))
    K = np.asarray(K, dtype=np.float64)
    if not np.any(D):
        h = np.c_[pts.reshape(-1, 2), np.ones(len(pts))] @ np.linalg.inv(K).T
        return h[:, :2] / h[:, 2:3]
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    return cv2.undistortPoints(pts, K, np.asarray(D, dtype=np.float64), criteria=crit).reshape(
        -1, 2
    )


def mount_rpy_deg(base_T_cam: np.ndarray) -> list[float]:
    """[roll, pitch, yaw] (deg, tf2 fixed axes) of the camera body frame in base_link: the inverse
    of :func:`mount_matrix`'s rotation (the ``configs/camera/autorally.yaml`` convention)."""
    from scipy.spatial.transform import Rotation

    R_body = np.asarray(base_T_cam, dtype=float)[:3, :3] @ BODY_R_OPTICAL.T
    yaw, pitch, roll = Rotation.from_matrix(R_body).as_euler("ZYX", degrees=True)
    return [float(roll), float(pitch), float(yaw)]


# ----- calibration I/O -----------------------------------------------------------------------------
def load_extrinsics(path: str | os.PathLike[str] | None = None) -> np.ndarray:
    """base_T_cam (4x4) from an extrinsics YAML (``translation_m: [x, y, z]``, ``rpy_deg: [r, p, y]``);
    ``None`` reads the packaged ``configs/camera/autorally.yaml``."""
    if path is None or str(path) == "":
        text = resources.files("twopoint.configs").joinpath(DEFAULT_EXTRINSICS).read_text()
        where = f"configs/{DEFAULT_EXTRINSICS}"
    else:
        p = Path(path)
        if not p.is_file():
            raise TwopointError(f"{p}: camera extrinsics file not found")
        text, where = p.read_text(), str(p)
    data = _yaml_mapping(text, where, "a mapping with translation_m and rpy_deg")
    vals = {}
    for key in ("translation_m", "rpy_deg"):
        v = data.get(key)
        try:
            arr = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            arr = np.zeros(0)
        if arr.shape != (3,) or not np.all(np.isfinite(arr)):
            raise TwopointError(f"{where}: {key} must be a list of 3 numbers, got {v!r}")
        vals[key] = arr
    return mount_matrix(vals["translation_m"], np.deg2rad(vals["rpy_deg"]))


def _yaml_mapping(text: str, where: str, expected: str) -> dict[str, Any]:
    """The mapping of a YAML text; TwopointError naming ``where`` otherwise."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise TwopointError(f"{where}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise TwopointError(f"{where}: expected {expected}")
    return data


def camera_from_info(info: Any, base_T_cam: np.ndarray) -> CameraModel:
    """Camera model of a sensor_msgs/CameraInfo message with the given extrinsics."""
    K = np.asarray(info.K, dtype=float).reshape(3, 3)
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise TwopointError(f"CameraInfo: K has no focal length ({K[0, 0]}, {K[1, 1]})")
    D = np.asarray(info.D, dtype=float)
    return CameraModel(
        K=K,
        width=int(info.width),
        height=int(info.height),
        base_T_cam=np.asarray(base_T_cam, dtype=float),
        D=D if len(D) else np.zeros(5),
        frame_id=str(info.header.frame_id) or FRAME_CAMERA,
    )


def camera_from_bag(
    bag: str | os.PathLike[str],
    extrinsics: str | os.PathLike[str] | None = None,
    topic: str = TOPIC_CAMERA_INFO,
) -> CameraModel:
    """Intrinsics of the bag's first CameraInfo on ``topic`` plus the extrinsics file."""
    base_T_cam = load_extrinsics(extrinsics)
    for m in read_messages(bag, [topic]):
        return camera_from_info(m.msg, base_T_cam)
    raise TwopointError(f"{bag}: no messages on {topic}")


def camera_info_message(camera: CameraModel, t_ns: int) -> Any:
    """sensor_msgs/CameraInfo of ``camera`` stamped ``t_ns`` (plumb_bob, its distortion)."""
    K = np.asarray(camera.K, dtype=float)
    P = np.hstack([K, np.zeros((3, 1))])
    roi = msg(
        "sensor_msgs/msg/RegionOfInterest",
        x_offset=0,
        y_offset=0,
        height=0,
        width=0,
        do_rectify=False,
    )
    return msg(
        CAMERA_INFO,
        header=header(t_ns, camera.frame_id),
        height=camera.height,
        width=camera.width,
        distortion_model="plumb_bob",
        D=np.asarray(camera.D, dtype=np.float64).copy(),
        K=K.reshape(-1).copy(),
        R=np.eye(3).reshape(-1),
        P=P.reshape(-1),
        binning_x=0,
        binning_y=0,
        roi=roi,
    )


def load_intrinsics(path: str | os.PathLike[str], base_T_cam: np.ndarray) -> CameraModel:
    """Camera model of a ROS ``camera_calibration`` YAML (``image_width``, ``image_height``,
    ``camera_matrix: {data: [9]}``, optional ``distortion_coefficients: {data: [...]}``,
    ``camera_name``) with the given extrinsics: for a bag that carries no CameraInfo."""
    p = Path(path)
    if not p.is_file():
        raise TwopointError(f"{p}: camera intrinsics file not found")
    try:
        text = p.read_text()
    except UnicodeDecodeError as exc:
        raise TwopointError(f"{p}: not valid YAML ({str(exc).splitlines()[0]})") from None
    data = _yaml_mapping(text, str(p), "a ROS camera calibration mapping")

    def matrix(key: str, size: int | None) -> np.ndarray:
        node = data.get(key)
        values = node.get("data") if isinstance(node, dict) else None
        try:
            arr = np.asarray(values, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            arr = np.zeros(0)
        if (size is not None and arr.size != size) or not np.all(np.isfinite(arr)):
            raise TwopointError(f"{p}: {key}.data must be a list of {size or 'some'} numbers")
        return arr

    try:
        width, height = int(data["image_width"]), int(data["image_height"])
    except (KeyError, TypeError, ValueError):
        raise TwopointError(f"{p}: image_width and image_height are required integers") from None
    K = matrix("camera_matrix", 9).reshape(3, 3)
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise TwopointError(f"{p}: camera_matrix has no focal length")
    D = (
        matrix("distortion_coefficients", None)
        if "distortion_coefficients" in data
        else np.zeros(5)
    )
    return CameraModel(
        K=K,
        width=width,
        height=height,
        base_T_cam=np.asarray(base_T_cam, dtype=float),
        D=D if D.size else np.zeros(5),
        frame_id=str(data.get("camera_name") or FRAME_CAMERA),
    )


MIN_BOX_DEPTH_M = 0.05  # a box corner nearer than this to the optical plane counts as behind


def car_box_px(
    camera: CameraModel, world_T_base: np.ndarray, world_T_car: np.ndarray
) -> tuple[float, float, float, float] | None:
    """The unclipped image box (x0, y0, x1, y1, px) of a car's body box (``car_box_corners_base``)
    at ``world_T_car`` seen from base_link at ``world_T_base``; None when a corner is behind the
    camera (nearer than ``MIN_BOX_DEPTH_M`` to its optical plane)."""
    boxes = car_boxes_px(camera, world_T_base, world_T_car[None])
    if boxes is None:
        return None
    x0, y0, x1, y1 = boxes[0]
    return float(x0), float(y0), float(x1), float(y1)


def car_boxes_px(
    camera: CameraModel, world_T_base: np.ndarray, world_T_cars: np.ndarray
) -> np.ndarray | None:
    """:func:`car_box_px` of k car poses ``world_T_cars`` (k, 4, 4) at once: boxes (k, 4), or None
    when a corner of any of them is behind the camera."""
    from twopoint.autorally import car_box_corners_base

    T = np.asarray(world_T_cars, dtype=float)
    corners = np.einsum("kij,nj->kni", T[:, :3, :3], car_box_corners_base()) + T[:, None, :3, 3]
    uv, z = project_world_points(camera, world_T_base, corners.reshape(-1, 3))
    if np.any(z < MIN_BOX_DEPTH_M):
        return None
    uv = uv.reshape(len(T), -1, 2)
    return np.c_[uv.min(axis=1), uv.max(axis=1)]
