"""A real camera's imperfections as a cheap OpenCV post-process of the rendered BGR frame.

Applied to the field camera's frames (:class:`twopoint.sim.sensors.CameraSensor`) before the JPEG
encoding:

- motion blur: a box along the image motion during the exposure (``exposure_time_s``) of the
  ground point a band of ground rows sees (grows with the forward speed and the yaw rate), and for
  the far scene above the horizon the yaw rate's alone; skipped below 1.5 px;
- auto-exposure and white balance: the overall gain drifts as an Ornstein-Uhlenbeck process on its
  logarithm (``exposure_sigma``, ``exposure_tau_s``), the blue and red gains against green likewise
  (``white_balance_sigma``, ``white_balance_tau_s``);
- vignetting: a fixed radial gain ``1 - vignetting * r^2`` (r = 1 in the corners).

Two ways to apply them. :meth:`ImageEffects.apply` post-processes a finished frame (blur in
``GROUND_BANDS`` bands of ground rows and the far scene, then the gains). The camera itself
(``CameraSensor``) passes the effects to the renderer instead (``render(..., post=effects)`` after
:meth:`ImageEffects.begin`): each band the renderer draws is blurred and gained by :meth:`band` at
the resolution it is drawn at, before its upsampling (the near ground is drawn at 1/2 and 1/4
resolution, the sky at 1/2), with the motion of its own middle row; the other cars take the gain
at their centre (:meth:`gain_at`) and stay sharp (they move with the camera, not the ground); the
sensor noise comes last, neither blurred nor gained. That costs about a quarter of the full-frame
post-process. The gains and the vignette are one uint8 gain map per band applied with a single
``cv2.multiply`` (the maps are rebuilt when the white balance has moved by more than 0.5 %, the
exposure is the scalar scale). The car's motion comes from consecutive frame poses. The renderer
adds the sensor noise (``CameraRenderer.noise_std``).
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

from twopoint.autorally import AXLE_HEIGHT_M
from twopoint.camera import CameraModel
from twopoint.poses import planar_of

MAP_HEADROOM = 1.6  # largest channel gain the uint8 map holds (the map stores gain / headroom)


def any_effect(cfg: Any) -> bool:
    """Whether the camera config ``cfg`` (a ``CameraConfig``) asks for any image effect."""
    return bool(
        cfg.exposure_sigma > 0
        or cfg.white_balance_sigma > 0
        or cfg.exposure_time_s > 0
        or cfg.vignetting > 0
    )


class _LogOU:
    """exp of an Ornstein-Uhlenbeck process (stationary std ``sigma`` of the log, time ``tau``)."""

    def __init__(self, rng: np.random.Generator, sigma: float, tau_s: float, n: int) -> None:
        self.rng, self.sigma, self.tau = rng, sigma, tau_s
        self.x = sigma * rng.standard_normal(n) if sigma > 0 else np.zeros(n)

    def step(self, dt_s: float) -> np.ndarray:
        if self.sigma > 0 and dt_s > 0:
            a = math.exp(-dt_s / self.tau)
            self.x = a * self.x + self.sigma * math.sqrt(1 - a * a) * self.rng.standard_normal(
                len(self.x)
            )
        return np.exp(self.x)


def box_lengths(dx_px: float, dy_px: float, max_px: int) -> tuple[int, int]:
    """Box-blur lengths (horizontal, vertical; 1 = none) of the motion (dx, dy) px, capped at
    ``max_px`` along the motion; a length under 1.5 px is none."""
    length = math.hypot(dx_px, dy_px)
    if length < 1.5:
        return 1, 1
    f = min(1.0, max_px / length)
    kx, ky = round(abs(dx_px) * f), round(abs(dy_px) * f)
    return (kx if kx >= 2 else 1), (ky if ky >= 2 else 1)


def _box_blur(img: np.ndarray, kx: int, ky: int) -> np.ndarray:
    """The motion blur as a box of kx x ky px (a line along an axis; for diagonal motion the
    rectangle it spans): O(1) a pixel whatever the length, unlike a dense line kernel."""
    if kx == 1 and ky == 1:
        return img
    return cv2.blur(img, (kx, ky), borderType=cv2.BORDER_REPLICATE)


def _box_blur_into(img: np.ndarray, kx: int, ky: int) -> None:
    """:func:`_box_blur` written back into ``img`` (OpenCV's box filter runs in place)."""
    if kx > 1 or ky > 1:
        cv2.blur(img, (kx, ky), dst=img, borderType=cv2.BORDER_REPLICATE)


class ImageEffects:
    """The post-process of one camera (see module docstring): ``apply`` frame by frame on finished
    frames, or ``begin`` per frame and ``band`` / ``gain_at`` from the renderer."""

    GROUND_BANDS = 4

    def __init__(self, cfg: Any, camera: CameraModel, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.camera = camera
        H, W = camera.height, camera.width
        self.exposure = _LogOU(rng, cfg.exposure_sigma, cfg.exposure_tau_s, 1)
        self.white = _LogOU(rng, cfg.white_balance_sigma, cfg.white_balance_tau_s, 2)
        self._vignette = self._vignette_rows(0, H, 1)
        self._wb_map: np.ndarray | None = None
        self._wb = np.ones(3)
        self._wb_version = 0  # bumped when the white balance's maps are rebuilt
        self._prev: tuple[int, float, float, float] | None = None
        # the ground below the horizon in GROUND_BANDS bands of rows, each blurred with the motion
        # of its middle row's ground point; the far scene above them with the yaw rate alone
        R = camera.base_T_cam[:3, :3]
        a, b, c = R[2] @ np.linalg.inv(camera.K)  # world-vertical part of the ray through (u, v)
        horizon = -(a * (W - 1) / 2.0 + c) / b if abs(b) > 1e-9 else H / 2.0
        top = int(np.clip(np.ceil(horizon) + 2, 0, H - 1))
        edges = np.linspace(top, H, self.GROUND_BANDS + 1).round().astype(int)
        self.split_row = int(edges[0])
        self._bands = [
            (int(r0), int(r1), self._ground_point(0.5 * (r0 + r1 - 1)))
            for r0, r1 in zip(edges[:-1], edges[1:], strict=True)
            if r1 > r0
        ]
        cam_T_base = np.linalg.inv(camera.base_T_cam)
        self._P = camera.K @ cam_T_base[:3]  # image <- base_link (homogeneous)
        self._band_rows = [(r0, r1) for r0, r1, p in self._bands if p is not None]
        self._band_pts = np.array([p for _, _, p in self._bands if p is not None]).reshape(-1, 3)
        self.last_gain_bgr = np.ones(3)  # the gains of the last frame (for tests)
        self.last_blur_px = (0.0, 0.0)  # blur length (ground, far) of the last frame
        # per frame (``begin``): the motion, the exposure, the blur of the renderer's bands
        self._v = self._w = 0.0
        self._exposure = 1.0
        self._frame = 0  # frames begun
        # the renderer's bands: gain maps per (scale, first row mod scale) -> [first and end
        # row (of the frame's rows at that scale and phase) seen so far, their vignette, its uint8
        # gain map, the white balance version of that map]; ground points per band (r0, r1) ->
        # index in _pts or -1 (far scene), their image motions in this frame
        self._maps: dict[tuple[int, int], list[Any]] = {}
        self._point_index: dict[tuple[int, int], int] = {}
        self._pts: list[np.ndarray] = []
        self._pts_array = np.zeros((0, 3))
        self._motions: list[tuple[float, float]] = []
        self._motions_frame = -1

    # ----- geometry -----------------------------------------------------------------------------
    def _vignette_rows(self, r0: int, r1: int, scale: int) -> np.ndarray:
        """The vignette's gain (float32) of frame rows [r0, r1) sampled at 1/``scale`` resolution
        (pixel (i, j) of the band at frame (scale j + (scale - 1) / 2, r0 + scale i + ...))."""
        H, W = self.camera.height, self.camera.width
        off = (scale - 1) / 2.0
        ys = (r0 + off + scale * np.arange((r1 - r0) // scale, dtype=np.float32))[:, None]
        xs = (off + scale * np.arange(W // scale, dtype=np.float32))[None, :]
        r2 = ((xs - (W - 1) / 2) ** 2 + (ys - (H - 1) / 2) ** 2) / (
            ((W - 1) / 2) ** 2 + ((H - 1) / 2) ** 2
        )
        return (1.0 - self.cfg.vignetting * r2).astype(np.float32)

    def _ground_point(self, row: float) -> np.ndarray | None:
        """The flat-ground point (base_link) seen at image row ``row``, centre column."""
        cam = self.camera
        ray_c = np.linalg.inv(cam.K) @ np.array([(cam.width - 1) / 2.0, row, 1.0])
        R, t = cam.base_T_cam[:3, :3], cam.base_T_cam[:3, 3]
        ray_b = R @ ray_c
        if ray_b[2] >= -1e-6:
            return None
        s = (-AXLE_HEIGHT_M - t[2]) / ray_b[2]
        return t + s * ray_b

    def _image_motion(
        self, p_base: np.ndarray, v_mps: float, w_rps: float, dt: float
    ) -> np.ndarray:
        """Pixels the image of the static point ``p_base`` moves in ``dt`` at twist (v, w)."""
        return self._image_motions(np.asarray(p_base, float)[None], v_mps, w_rps, dt)[0]

    def _image_motions(self, p: np.ndarray, v_mps: float, w_rps: float, dt: float) -> np.ndarray:
        """:meth:`_image_motion` of the static points ``p`` (N, 3, base_link) at once: (N, 2)."""
        # the car moves by (v dt, 0) and turns by w dt: the point moves the other way in base_link
        a = -w_rps * dt
        c, s = math.cos(a), math.sin(a)
        x, y = p[:, 0] - v_mps * dt, p[:, 1]
        q = np.stack([c * x - s * y, s * x + c * y, p[:, 2]], axis=1)
        P = self._P  # image <- base_link, 3 x 4

        def project(pts: np.ndarray) -> np.ndarray:
            uvw = pts @ P[:, :3].T + P[:, 3]
            return uvw[:, :2] / uvw[:, 2:3]

        return project(q) - project(p)

    # ----- per frame ----------------------------------------------------------------------------
    def begin(self, t_ns: int, world_T_base: np.ndarray) -> None:
        """Start the frame exposed at ``t_ns`` at ``world_T_base``: the car's motion since the last
        frame, the exposure and the white balance (before :meth:`band` and :meth:`gain_at`)."""
        x, y, yaw = planar_of(world_T_base)
        dt = 0.0
        v = w = 0.0
        if self._prev is not None:
            t0, x0, y0, yaw0 = self._prev
            dt = (t_ns - t0) * 1e-9
            if dt > 0:
                v = (math.cos(yaw0) * (x - x0) + math.sin(yaw0) * (y - y0)) / dt
                w = math.atan2(math.sin(yaw - yaw0), math.cos(yaw - yaw0)) / dt
        self._prev = (t_ns, x, y, yaw)
        self._v, self._w = v, w
        self._exposure = float(self.exposure.step(dt)[0])
        br = self.white.step(dt)
        wb = np.array([br[0], 1.0, br[1]])
        b0, r0 = float(self._wb[0]), float(self._wb[2])
        if self._wb_version == 0 or max(abs(br[0] / b0 - 1.0), abs(br[1] / r0 - 1.0)) > 0.005:
            self._wb = wb
            self._wb_map = None  # the full frame's map, rebuilt when ``apply`` needs it
            self._wb_version += 1
        self.last_gain_bgr = self._exposure * self._wb
        self._frame += 1

    def _gain_map(self, vignette: np.ndarray) -> np.ndarray:
        """The uint8 map of vignette x white balance / MAP_HEADROOM (about 0.5 ms at 640x512)."""
        chans = [cv2.convertScaleAbs(vignette, alpha=255.0 * g / MAP_HEADROOM) for g in self._wb]
        return cv2.merge(chans)

    def apply(self, img: np.ndarray, t_ns: int, world_T_base: np.ndarray) -> np.ndarray:
        """The finished frame with the effects (``img`` may be modified in place)."""
        self.begin(t_ns, world_T_base)
        if self.cfg.exposure_time_s > 0:
            img = self._blur(img, self._v, self._w)
        if self._wb_map is None:
            self._wb_map = self._gain_map(self._vignette)
        scale = self._exposure * MAP_HEADROOM / 255.0
        return cv2.multiply(img, self._wb_map, dst=img, scale=scale)

    def band(self, img: np.ndarray, r0: int, r1: int, scale: int = 1) -> None:
        """Motion blur and gains, in place, of frame rows [r0, r1) drawn at 1/``scale``
        resolution in ``img`` ((r1 - r0) / scale rows of width / scale pixels), during a frame
        (after :meth:`begin`). The blur is that of the ground point the band's middle row sees
        (the far scene's above ``split_row``), its lengths in the band's pixels."""
        cfg = self.cfg
        T = cfg.exposure_time_s
        if T > 0:
            k = self._band_point(r0, r1)
            if k < 0:  # far scene: the yaw rate alone
                dx, dy = abs(self.camera.fx * self._w * T), 0.0
            else:
                if self._motions_frame != self._frame:
                    d = self._image_motions(self._pts_array, self._v, self._w, T)
                    self._motions = d.tolist()
                    self._motions_frame = self._frame
                dx, dy = self._motions[k]
            kx, ky = box_lengths(dx / scale, dy / scale, cfg.max_blur_px / scale)
            _box_blur_into(img, kx, ky)
        phase = r0 % scale
        i0 = (r0 - phase) // scale  # the band's rows in the frame's rows at this scale, phase
        i1 = i0 + img.shape[0]
        entry = self._maps.get((scale, phase))
        if entry is None or i0 < entry[0] or i1 > entry[1]:  # (a new extent of rows)
            j0, j1 = (i0, i1) if entry is None else (min(i0, entry[0]), max(i1, entry[1]))
            vig = self._vignette_rows(phase + scale * j0, phase + scale * j1, scale)
            entry = self._maps[(scale, phase)] = [j0, j1, vig, None, -1]
        if entry[4] != self._wb_version:  # (the white balance moved: the map of its gains)
            entry[3], entry[4] = self._gain_map(entry[2]), self._wb_version
        gains = entry[3][i0 - entry[0] : i1 - entry[0]]
        cv2.multiply(img, gains, dst=img, scale=self._exposure * MAP_HEADROOM / 255.0)

    def _band_point(self, r0: int, r1: int) -> int:
        """The index of the ground point of the band of rows [r0, r1) in ``_pts`` (its motion
        in ``_motions``), -1 for the far scene."""
        k = self._point_index.get((r0, r1))
        if k is None:
            k = -1
            mid = 0.5 * (r0 + r1 - 1)
            p = self._ground_point(mid) if mid >= self.split_row else None
            if p is not None:
                k = len(self._pts)
                self._pts.append(p)
                self._pts_array = np.array(self._pts)
                self._motions_frame = -1  # this frame's motions lack the new point
            self._point_index[(r0, r1)] = k
        return k

    def gain_at(self, u: float, v: float) -> np.ndarray:
        """The frame's gains (B, G, R) at pixel (u, v), vignette included (after :meth:`begin`)."""
        H, W = self.camera.height, self.camera.width
        r2 = ((u - (W - 1) / 2) ** 2 + (v - (H - 1) / 2) ** 2) / (
            ((W - 1) / 2) ** 2 + ((H - 1) / 2) ** 2
        )
        return self._exposure * self._wb * (1.0 - self.cfg.vignetting * min(r2, 1.0))

    def _blur(self, img: np.ndarray, v: float, w: float) -> np.ndarray:
        """The motion blur of a finished frame, in place (each band blurred into itself)."""
        cfg = self.cfg
        T = cfg.exposure_time_s
        ground = 0.0
        if len(self._band_pts):
            d = self._image_motions(self._band_pts, v, w, T)
            for (r0, r1), (dx, dy) in zip(self._band_rows, d.tolist(), strict=True):
                ground = max(ground, math.hypot(dx, dy))
                kx, ky = box_lengths(dx, dy, cfg.max_blur_px)
                _box_blur_into(img[r0:r1], kx, ky)
        r = self.split_row
        far = abs(self.camera.fx * w * T)  # a distant point: the yaw rate alone
        kx, _ = box_lengths(far, 0.0, cfg.max_blur_px)
        _box_blur_into(img[:r], kx, 1)
        self.last_blur_px = (ground, far)
        return img
