"""A distorting lens for the renderer: draw a pinhole canvas, then warp it to the plumb-bob image.

The renderer (sim/render.py) is a pinhole camera. A camera with plumb-bob distortion D sees, at
its pixel (u, v), the pinhole pixel K undistort(u, v): :class:`LensWarp` draws the pinhole view
on a canvas with the true camera's focal lengths (so the centre of the image, where barrel
distortion is nearly 1:1, is sampled at its own resolution) and a principal point moved so the
canvas holds every ray the distorted image sees (its border, undistorted, plus a margin); one
``cv2.remap`` (bilinear) per frame then gives the distorted frame. The sensor noise is drawn on
the canvas, so the remap smooths it slightly where the lens compresses the image (the corners).
"""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np

from twopoint.camera import (
    CameraModel,
    fold_radius,
    pixels_of_normalized,
    plumb_bob,
    undistort_pixels,
)
from twopoint.errors import TwopointError

MARGIN_PX = 3  # canvas pixels beyond the undistorted border (the bilinear footprint and rounding)


class LensWarp:
    """The pinhole ``canvas`` to render and the warp of its frames into ``camera``'s image."""

    def __init__(self, camera: CameraModel) -> None:
        self.camera = camera
        W, H = camera.width, camera.height
        _check_monotonic(camera)
        u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        xy = undistort_pixels(camera, np.c_[u.ravel(), v.ravel()])
        back = pixels_of_normalized(camera, xy)
        err = float(np.max(np.abs(back - np.c_[u.ravel(), v.ravel()])))
        if err > 0.01:
            raise TwopointError(
                f"camera distortion D={list(camera.D)}: not invertible ({err:.3f} px)"
            )
        fx, fy = camera.fx, camera.fy
        cu, cv = fx * xy[:, 0], fy * xy[:, 1]  # canvas pixels before the principal point
        u0 = math.floor(cu.min()) - MARGIN_PX
        v0 = math.floor(cv.min()) - MARGIN_PX
        K = np.array([[fx, 0.0, -u0], [0.0, fy, -v0], [0.0, 0.0, 1.0]])
        self.canvas = replace(
            camera,
            K=K,
            width=int(math.ceil(cu.max())) - u0 + 1 + MARGIN_PX,
            height=int(math.ceil(cv.max())) - v0 + 1 + MARGIN_PX,
            D=np.zeros(5),
        )
        self.map_x = (cu - u0).astype(np.float32).reshape(H, W)
        self.map_y = (cv - v0).astype(np.float32).reshape(H, W)
        self._maps = cv2.convertMaps(self.map_x, self.map_y, cv2.CV_16SC2)

    def apply(self, canvas_img: np.ndarray) -> np.ndarray:
        """The camera's frame of a frame rendered on :attr:`canvas` (same dtype and channels)."""
        return cv2.remap(canvas_img, *self._maps, interpolation=cv2.INTER_LINEAR)


def _check_monotonic(camera: CameraModel) -> None:
    """Refuse radial distortion that folds inside the image (r (1 + k1 r^2 + k2 r^4 + k3 r^6)
    stops increasing before it reaches the image's corner radius): no lens does that, and it has
    no inverse."""
    corners = np.array(
        [
            [0, 0],
            [camera.width - 1, 0],
            [0, camera.height - 1],
            [camera.width - 1, camera.height - 1],
        ],
        dtype=float,
    )
    r_d = float(np.max(np.hypot(*((corners - [camera.cx, camera.cy]) / [camera.fx, camera.fy]).T)))
    r = fold_radius(camera.D)
    k1, k2, _, _, k3 = plumb_bob(camera.D)
    if math.isfinite(r) and r * (1 + k1 * r**2 + k2 * r**4 + k3 * r**6) <= r_d:
        raise TwopointError(
            f"camera distortion D={list(camera.D)}: the lens folds before the image corner "
            f"(radius {r_d:.2f}); k2 too small for k1"
        )
