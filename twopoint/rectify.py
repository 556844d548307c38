"""One car's camera seen as another's: the frame warp that lets nets trained on one camera run on
a calibrated other.

The nets of a bundle were trained on frames of one camera (the corpus's: the nominal AutoRally).
Another car's camera has its own lens, focal length, principal point and mount. :class:`GroundRectifier`
warps each of its frames into the image the training camera would have taken from the same car:
for every pixel of the training camera, the point it sees on the flat ground under the car
(``z = -AXLE_HEIGHT_M`` in base_link; both cameras are bolted to the same body, so the car's pitch
and roll do not matter), or, above the horizon, the direction it looks in, is projected into the
car's camera (its distortion included) and sampled there (one ``cv2.remap``, bilinear).

The ground is mapped exactly, so the cost map the lane net reads off it and a box's ground contact
(its range) are as the training camera's; what stands above the ground shifts by the mounts'
parallax (the translation difference over the distance: 2 cm at 3 m is 0.4 deg). Pixels the car's
camera does not see repeat its border. The derivation and what it costs: docs/calibration.md.
"""

from __future__ import annotations

import cv2
import numpy as np

from twopoint.autorally import AXLE_HEIGHT_M
from twopoint.camera import CameraModel, pixels_of_normalized, undistort_pixels
from twopoint.errors import TwopointError

FAR_M = 1.0e4  # ground points beyond this (near the horizon) are taken as directions


def same_camera(a: CameraModel, b: CameraModel, tol: float = 1e-9) -> bool:
    """Whether ``a`` and ``b`` are one camera: size, K, D and mount equal to ``tol``."""
    Da, Db = np.zeros(5), np.zeros(5)
    Da[: np.size(a.D)] = np.ravel(a.D)[:5]
    Db[: np.size(b.D)] = np.ravel(b.D)[:5]
    return (
        (a.width, a.height) == (b.width, b.height)
        and np.allclose(a.K, b.K, rtol=0, atol=tol)
        and np.allclose(Da, Db, rtol=0, atol=tol)
        and np.allclose(a.base_T_cam, b.base_T_cam, rtol=0, atol=tol)
    )


def ground_maps(
    source: CameraModel, target: CameraModel, ground_z_m: float = -AXLE_HEIGHT_M
) -> tuple[np.ndarray, np.ndarray]:
    """float32 (H_t, W_t) maps for ``cv2.remap``: the ``source`` pixel each ``target`` pixel
    samples (see the module docstring); -1 where the source camera cannot see that point."""
    W, H = target.width, target.height
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    xy = undistort_pixels(target, np.c_[u.ravel(), v.ravel()])
    rays = np.c_[xy, np.ones(len(xy))] @ target.base_T_cam[:3, :3].T  # base_link directions
    origin = target.base_T_cam[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (ground_z_m - origin[2]) / rays[:, 2]
    on_ground = (rays[:, 2] < 0) & (s < FAR_M)
    # homogeneous base_link points: ground points (w = 1) and, above the horizon, directions (w = 0)
    pts = np.where(on_ground[:, None], origin + s[:, None] * rays, rays)
    w = on_ground.astype(np.float64)
    R_s, t_s = source.base_T_cam[:3, :3], source.base_T_cam[:3, 3]
    pc = (pts - w[:, None] * t_s) @ R_s  # source optical frame: R_s^T (p - w t_s)
    z = pc[:, 2]
    ok = z > 1e-9
    uv = np.full((len(pc), 2), -1.0)
    uv[ok] = pixels_of_normalized(source, pc[ok, :2] / z[ok, None])
    inside = ok & (uv[:, 0] > -1e3) & (uv[:, 0] < 1e4) & (uv[:, 1] > -1e3) & (uv[:, 1] < 1e4)
    uv[~inside] = -1.0
    return (
        uv[:, 0].astype(np.float32).reshape(H, W),
        uv[:, 1].astype(np.float32).reshape(H, W),
    )


class GroundRectifier:
    """Frames of the car's calibrated ``source`` camera as the ``target`` (training) camera's."""

    def __init__(self, source: CameraModel, target: CameraModel) -> None:
        self.source, self.target = source, target
        map_x, map_y = ground_maps(source, target)
        self._maps = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)

    def apply(self, frame: np.ndarray) -> np.ndarray:
        """The target camera's view (H_t, W_t, C) of a source frame (same dtype and channels)."""
        if frame.shape[:2] != (self.source.height, self.source.width):
            raise TwopointError(
                f"frame {frame.shape[1]}x{frame.shape[0]}: the calibrated camera is "
                f"{self.source.width}x{self.source.height}"
            )
        return cv2.remap(
            frame, *self._maps, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
