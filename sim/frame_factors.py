"""The appearance factors of the finished frame (settings: ``sim/appearance.py``): dust behind
the other cars, a rolling shutter's skew, the glare of a low sun, dirt and drops on the lens.

Applied by the camera (:class:`twopoint.sim.sensors.CameraSensor`) to each frame after the
render and the lens's distortion, before the encoding: the dust (in the scene, projected through
the true, distorting camera), the skew (the sensor's readout of the scene, dust included), the
glare (the lens), the dirt (on the lens, fixed in the image: the skew does not move it). Each draws from its own child of the
camera's frame-factor stream; with every factor off the frame is untouched.

Frames: image pixels (u right, v down) of the camera's (distorted) frame; the car's yaw rate is
that of consecutive frame poses (``world_T_base``), left turns positive.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from twopoint.autorally import AXLE_HEIGHT_M, BODY_BOX_MIN_BASE_M
from twopoint.camera import CameraModel, project_world_points
from twopoint.poses import flatten, planar_of
from twopoint.sim.appearance import (
    AppearanceConfig,
    DustConfig,
    GlareConfig,
    LensDirtConfig,
    RollingShutterConfig,
)
from twopoint.sim.lighting import Lighting


class RollingShutter:
    """Row v is exposed ``readout_s (v - v_mid) / height`` after the middle row: while the car
    turns at w, a static scene point's image has moved by fx w that delay, so the frame is the
    middle row's view sheared: output (u, v) = input (u - k (v - v_mid), v), k = fx w readout_s
    / height. One ``cv2.warpAffine``, skipped where the shear moves no row by 0.05 px."""

    def __init__(self, cfg: RollingShutterConfig, camera: CameraModel) -> None:
        self.readout_s = float(cfg.readout_s)
        self.fx, self.height, self.width = camera.fx, camera.height, camera.width
        self.last_shear_px_per_row = 0.0  # k of the last frame (for tests)

    def apply(self, img: np.ndarray, yaw_rate_rps: float) -> np.ndarray:
        k = self.fx * yaw_rate_rps * self.readout_s / self.height
        self.last_shear_px_per_row = k
        v_mid = (self.height - 1) / 2.0
        if abs(k) * v_mid < 0.05:
            return img
        M = np.array([[1.0, -k, k * v_mid], [0.0, 1.0, 0.0]])  # output -> input pixel
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        return cv2.warpAffine(
            img, M, (self.width, self.height), flags=flags, borderMode=cv2.BORDER_REPLICATE
        )


class Glare:
    """A low sun near the view: a Gaussian bloom (std ``radius_px``) about the sun's pinhole image
    (it may lie outside the frame) and a uniform veil, both of the sun's colour, with a gain
    ``strength (1 - angle / within_deg)^2 (1 - overcast)`` where angle is between the sun and the
    optical axis. The bloom is one precomputed sprite three frames wide, cropped per frame; the
    whole effect is one ``cv2.addWeighted`` (about 0.5 ms at 640 x 512)."""

    def __init__(
        self, cfg: GlareConfig, camera: CameraModel, lighting: Lighting, overcast: float
    ) -> None:
        self.cfg, self.camera = cfg, camera
        W, H = camera.width, camera.height
        self.sun_world = np.asarray(lighting.sun_direction_world, float)
        self.scale = (1.0 - float(overcast)) * float(lighting.sun_elevation_rad > 0.0)
        sigma = cfg.radius_px * W / 640.0
        vs, us = np.mgrid[0 : 3 * H, 0 : 3 * W].astype(np.float32)
        r2 = (us - 1.5 * W) ** 2 + (vs - 1.5 * H) ** 2
        bloom = np.exp(r2 * np.float32(-0.5 / sigma**2))
        warm = np.clip(np.array([0.86, 0.96, 1.0]) * lighting.channel_gain, 0.0, 1.0)
        self.colour_bgr = 255.0 * warm / max(float(warm.max()), 1e-6)
        self._sprite = cv2.merge([(bloom * float(c)).astype(np.uint8) for c in self.colour_bgr])
        self.last_gain = 0.0  # the last frame's (for tests)
        self.last_sun_px: tuple[float, float] | None = None

    def gain(self, world_T_base: np.ndarray) -> tuple[float, np.ndarray]:
        """The glare's gain at a pose and the sun's direction in the optical frame."""
        world_R_cam = (np.asarray(world_T_base, float) @ self.camera.base_T_cam)[:3, :3]
        sun_cam = world_R_cam.T @ self.sun_world
        angle = math.degrees(math.acos(float(np.clip(sun_cam[2], -1.0, 1.0))))
        within = float(self.cfg.within_deg)
        if angle >= within or self.scale <= 0.0:
            return 0.0, sun_cam
        return self.cfg.strength * self.scale * (1.0 - angle / within) ** 2, sun_cam

    def apply(self, img: np.ndarray, world_T_base: np.ndarray) -> np.ndarray:
        g, sun_cam = self.gain(world_T_base)
        self.last_gain = g
        if g <= 0.0:
            self.last_sun_px = None
            return img
        K = self.camera.K
        u = K[0, 0] * sun_cam[0] / sun_cam[2] + K[0, 2]
        v = K[1, 1] * sun_cam[1] / sun_cam[2] + K[1, 2]
        self.last_sun_px = (u, v)
        W, H = self.camera.width, self.camera.height
        # the crop whose pixel (0, 0) is the sprite's (1.5 W - u, 1.5 H - v)
        x0 = int(round(np.clip(1.5 * W - u, 0, 2 * W)))
        y0 = int(round(np.clip(1.5 * H - v, 0, 2 * H)))
        crop = self._sprite[y0 : y0 + H, x0 : x0 + W]
        veil = min(g * self.cfg.veil, 0.9)
        # out = img (1 - veil) + g bloom + veil * the sun's mean colour
        return cv2.addWeighted(img, 1.0 - veil, crop, g, veil * float(self.colour_bgr.mean()))


class LensDirt:
    """``blobs`` soft blobs (each two or three overlapping discs, radius drawn in
    ``radius_px``, scaled with the width), fixed for the run: behind each, the frame is blurred
    (std ``blur_px``: two box filters) and multiplied by 1 - darken (drawn per blob in ``darken``; drops barely
    darken), blended in by the blob's soft mask. Pixels outside every blob's box are untouched."""

    def __init__(self, cfg: LensDirtConfig, camera: CameraModel, rng: np.random.Generator) -> None:
        W, H = camera.width, camera.height
        scale = W / 640.0
        self.sigma_px = float(cfg.blur_px) * scale
        k = max(1, int(round(math.sqrt(6.0 * self.sigma_px**2 + 1.0))))  # two boxes: var sigma^2
        self._box = (k, k)
        self.blobs: list[tuple[slice, slice, np.ndarray, float]] = []  # rows, cols, alpha, darken
        for _ in range(int(cfg.blobs)):
            r = float(rng.uniform(*cfg.radius_px)) * scale
            cu, cv = float(rng.uniform(0.0, W)), float(rng.uniform(0.0, H))
            darken = float(rng.uniform(*cfg.darken))
            parts = [(cu, cv, r)]
            for _ in range(int(rng.integers(1, 3))):  # lobes: not a perfect disc
                a = float(rng.uniform(0.0, 2.0 * math.pi))
                rr = r * float(rng.uniform(0.4, 0.8))
                parts.append((cu + 0.7 * r * math.cos(a), cv + 0.7 * r * math.sin(a), rr))
            pad = 1.6 * r + 3.0 * self.sigma_px
            x0, x1 = max(0, int(cu - pad)), min(W, int(math.ceil(cu + pad)))
            y0, y1 = max(0, int(cv - pad)), min(H, int(math.ceil(cv + pad)))
            if x1 <= x0 or y1 <= y0:
                continue
            mask = np.zeros((y1 - y0, x1 - x0), np.float32)
            for pu, pv, pr in parts:
                centre = (int(round((pu - x0) * 16)), int(round((pv - y0) * 16)))
                cv2.circle(mask, centre, int(round(pr * 16)), 1.0, -1, cv2.LINE_AA, 4)
            mask = cv2.GaussianBlur(mask, (0, 0), max(0.25 * r, 1.0))  # a soft rim
            self.blobs.append((slice(y0, y1), slice(x0, x1), mask, darken))
        # blendLinear's weights: (1 - alpha) on the frame, alpha on the blurred, darkened frame
        self._weights = [(1.0 - a, a.copy()) for _, _, a, _ in self.blobs]

    def apply(self, img: np.ndarray) -> np.ndarray:
        """``img`` with the blobs (in place): per blob one blur, one scale, one blend of its box
        (about 0.15 ms each at 640 x 512)."""
        for (rows, cols, _, darken), (w_img, w_blob) in zip(self.blobs, self._weights, strict=True):
            roi = img[rows, cols]
            behind = cv2.blur(cv2.blur(roi, self._box), self._box)  # about a Gaussian
            behind = cv2.convertScaleAbs(behind, alpha=1.0 - darken)
            img[rows, cols] = cv2.blendLinear(roi, behind, w_img, w_blob)
        return img


DUST_BGR = np.array([112.0, 142.0, 170.0])  # dry brown dust, before the light's gains
DUST_NEAR_M = 0.8  # puffs fade in from this depth (m) to 1 m further: none on the lens itself


class Dust:
    """Behind each other car moving faster than ``from_mps``: ``puffs`` Gaussian puffs along
    ``length_m`` behind its rear, rising (0.05 to 0.25 m) and spreading (radius, 2 std, 0.1 to
    0.35 m) with the distance, jittered per frame (0.05 m std), of opacity ``opacity`` times the
    speed's share of (from_mps, full_mps), thinning along the trail and fading in with the depth
    from ``DUST_NEAR_M`` (a follower close behind drives through the trail, not into a wall).
    Their opacity is summed on a grid of 8 px cells over the box they cover and upsampled; the
    box is blended towards the dust's colour (lit by the run's light) in saturating uint8
    arithmetic; pixels outside it are untouched."""

    CELL_PX = 8

    def __init__(
        self, cfg: DustConfig, camera: CameraModel, lighting: Lighting, rng: np.random.Generator
    ) -> None:
        self.cfg, self.camera, self.rng = cfg, camera, rng
        self.colour_bgr = np.clip(DUST_BGR * lighting.channel_gain, 0.0, 255.0)
        self._dust_img = np.empty((camera.height, camera.width, 3), np.uint8)
        self._dust_img[:] = np.round(self.colour_bgr).astype(np.uint8)
        self._prev: tuple[int, list[tuple[float, float]]] | None = None
        t = (np.arange(cfg.puffs) + 0.5) / cfg.puffs
        x = BODY_BOX_MIN_BASE_M[0] - t * cfg.length_m
        z = -AXLE_HEIGHT_M + 0.05 + 0.2 * t
        self._trail = np.c_[x, np.zeros_like(x), z]  # base_link of the car, (puffs, 3)
        self._sigma_m = 0.5 * (0.1 + 0.25 * t)
        self._weight = 1.0 - 0.6 * t
        self.last_boxes: list[tuple[slice, slice]] = []  # the boxes drawn in the last frame

    def speeds(self, t_ns: int, others: list[np.ndarray]) -> list[float]:
        """Each other car's speed since the last frame (0 on the first, or when their number
        changed)."""
        xy = [planar_of(T)[:2] for T in others]
        out = [0.0] * len(xy)
        if self._prev is not None and len(self._prev[1]) == len(xy) and t_ns > self._prev[0]:
            dt = (t_ns - self._prev[0]) * 1e-9
            out = [math.dist(a, b) / dt for a, b in zip(xy, self._prev[1], strict=True)]
        self._prev = (t_ns, xy)
        return out

    def apply(
        self, img: np.ndarray, t_ns: int, world_T_base: np.ndarray, others: list[np.ndarray]
    ) -> np.ndarray:
        cfg = self.cfg
        self.last_boxes = []
        for pose, v in zip(others, self.speeds(t_ns, others), strict=True):
            share = min(max((v - cfg.from_mps) / (cfg.full_mps - cfg.from_mps), 0.0), 1.0)
            jitter = self.rng.normal(0.0, 0.05, self._trail.shape)  # drawn whatever the speed
            if share > 0.0:
                self._cloud(img, world_T_base, flatten(pose), self._trail + jitter, share)
        return img

    def _cloud(
        self,
        img: np.ndarray,
        world_T_base: np.ndarray,
        world_T_car: np.ndarray,
        trail: np.ndarray,
        share: float,
    ) -> None:
        cam = self.camera
        pts = trail @ world_T_car[:3, :3].T + world_T_car[:3, 3]
        uv, z = project_world_points(cam, world_T_base, pts)
        keep = z > DUST_NEAR_M
        if not keep.any():
            return
        uv, z = uv[keep], z[keep]
        r_px = cam.fx * self._sigma_m[keep] / z  # a puff's std in pixels
        fade = np.clip(z - DUST_NEAR_M, 0.0, 1.0)
        weight = self._weight[keep] * fade * (self.cfg.opacity * share)
        W, H = cam.width, cam.height
        c = self.CELL_PX
        reach = 2.5 * r_px
        x0 = int(max(0, np.floor(np.min(uv[:, 0] - reach) / c) * c))
        y0 = int(max(0, np.floor(np.min(uv[:, 1] - reach) / c) * c))
        x1 = int(min(W, np.ceil(np.max(uv[:, 0] + reach))))
        y1 = int(min(H, np.ceil(np.max(uv[:, 1] + reach))))
        if x1 - x0 < c or y1 - y0 < c:
            return
        f32 = np.float32
        gx = (x0 + c * np.arange((x1 - x0 + c - 1) // c, dtype=f32) + (c - 1) / 2.0)[None, :, None]
        gy = (y0 + c * np.arange((y1 - y0 + c - 1) // c, dtype=f32) + (c - 1) / 2.0)[:, None, None]
        u, v = uv[:, 0].astype(f32), uv[:, 1].astype(f32)
        d2 = (gx - u) ** 2 + (gy - v) ** 2  # (rows, cols, puffs)
        d2 *= (-0.5 / r_px**2).astype(f32)
        alpha = (weight.astype(f32) * np.exp(d2)).sum(axis=2)
        np.clip(alpha, 0.0, 0.95, out=alpha)
        a8 = cv2.resize(
            cv2.convertScaleAbs(alpha, alpha=255.0),
            (x1 - x0, y1 - y0),
            interpolation=cv2.INTER_LINEAR,
        )
        a3 = cv2.merge([a8, a8, a8])
        rows, cols = slice(y0, y1), slice(x0, x1)
        roi, dust = img[rows, cols], self._dust_img[rows, cols]
        # roi + alpha (dust - roi), in saturating uint8: the two signs apart
        up = cv2.multiply(cv2.subtract(dust, roi), a3, scale=1.0 / 255.0)
        down = cv2.multiply(cv2.subtract(roi, dust), a3, scale=1.0 / 255.0)
        img[rows, cols] = cv2.subtract(cv2.add(roi, up), down)
        self.last_boxes.append((rows, cols))


class FrameFactors:
    """The family's frame factors of one camera (``camera``: the true, distorted camera; its
    frames are the finished ones), each from its own child of ``rng``: ``apply`` per frame."""

    def __init__(
        self,
        cfg: AppearanceConfig,
        camera: CameraModel,
        lighting: Lighting,
        rng: np.random.Generator,
    ) -> None:
        g_dirt, g_dust = rng.spawn(2)
        self.shutter = (
            RollingShutter(cfg.rolling_shutter, camera)
            if cfg.rolling_shutter.readout_s > 0
            else None
        )
        self.glare = (
            Glare(cfg.glare, camera, lighting, cfg.overcast) if cfg.glare.strength > 0 else None
        )
        self.dirt = LensDirt(cfg.lens_dirt, camera, g_dirt) if cfg.lens_dirt.blobs > 0 else None
        self.dust = Dust(cfg.dust, camera, lighting, g_dust) if cfg.dust.opacity > 0 else None
        self._prev: tuple[int, float] | None = None

    def yaw_rate(self, t_ns: int, world_T_base: np.ndarray) -> float:
        """The yaw rate since the last frame's pose (0 on the first frame)."""
        yaw = planar_of(world_T_base)[2]
        w = 0.0
        if self._prev is not None and t_ns > self._prev[0]:
            d = math.atan2(math.sin(yaw - self._prev[1]), math.cos(yaw - self._prev[1]))
            w = d / ((t_ns - self._prev[0]) * 1e-9)
        self._prev = (t_ns, yaw)
        return w

    def apply(
        self,
        img: np.ndarray,
        t_ns: int,
        world_T_base: np.ndarray,
        others: list[np.ndarray] | None = None,
    ) -> np.ndarray:
        """The finished frame exposed at ``t_ns`` at ``world_T_base`` with the factors
        (``others``: the other cars' poses, as the renderer drew them)."""
        w = self.yaw_rate(t_ns, world_T_base)
        if self.dust is not None:
            img = self.dust.apply(img, t_ns, world_T_base, [] if others is None else list(others))
        if self.shutter is not None:
            img = self.shutter.apply(img, w)
        if self.glare is not None:
            img = self.glare.apply(img, world_T_base)
        if self.dirt is not None:
            img = self.dirt.apply(img)
        return img
