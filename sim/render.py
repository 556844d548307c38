"""Fast renderer of the simulated world as the AutoRally forward camera sees it.

The world is flat (ground z = 0, base_link ``AXLE_HEIGHT_M`` above it): the ground of a frame is one
perspective warp of a top-down world texture (a homography image <- world plane), done in row
bands that sample coarser pyramid levels towards the horizon; the sky is a cylindrical panorama
indexed by azimuth and elevation; other cars are boxes (sim/car_model.py) filled with
cv2.fillConvexPoly after back-face culling and clipping against the near plane, far to near, over a
soft contact shadow; the distractors beside the track (sim/distractors.py) are drawn with them,
after the same culling, in one far-to-near order. Per-frame Gaussian sensor noise is added from
a seeded bank of noise images at random offsets. The camera model (intrinsics, mount) is
:class:`twopoint.camera.CameraModel`.

Poses with roll and pitch (uneven ground, sim/terrain.py) render in 6-DoF with one approximation:
the ground stays a horizontal plane at the local ground height (base_link ``AXLE_HEIGHT_M`` above
it), so the horizon and the lane move with the body's pitch and roll, but the terrain's own relief
is not drawn. That path (built on the first tilted pose) draws the sky shifted by the pitch
straight into the frame down to the tilted horizon (its tilt with the roll is ignored: it is
smooth; at half resolution from ``TILT_SKY_HALF_FROM_PX`` wide frames), then the ground from the
tilted horizon down, up to ``TILT_MARGIN_DEG`` worth of rows above the level horizon (those above
it in one band of the coarsest level's near-uniform far ground, at 1/4 resolution), and puts the
sky back above the true, tilted horizon line (a polygon mask, one masked copy of those rows).
Other cars keep their roll and pitch and stand on the same plane. Level poses take the flat path.

The field camera's image effects (sim/image_effects.py) run inside the render (``post``): each
band of ground and the sky blurred and gained as drawn, at the resolution it is drawn at, before
the upsampling; the noise last. Without them the frame is the same, byte for byte, as when the
renderer had no such hook (the ideal world's frames).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import cv2
import numpy as np

from twopoint.autorally import (
    AXLE_HEIGHT_M,
    BODY_BOX_MAX_BASE_M,
    BODY_BOX_MIN_BASE_M,
    car_box_corners_base,
)
from twopoint.camera import CameraModel
from twopoint.errors import TwopointError
from twopoint.poses import flatten
from twopoint.sim.appearance import AppearanceConfig
from twopoint.sim.car_model import NEAR_M, CarMesh, car_parts, clip_near
from twopoint.sim.distractors import Distractor, DistractorScene
from twopoint.sim.lighting import Lighting
from twopoint.sim.texture import build_ground_texture, build_sky_panorama
from twopoint.track import Track


class CameraRenderer:
    """Renders the forward camera view of ``track`` under ``lighting``; textures fixed by ``seed``.

    ``render(world_T_base, others, rng)`` returns a uint8 BGR (height, width, 3) frame; ``others``
    are world_T_base poses of other cars (drawn as boxes), ``rng`` draws the sensor noise.
    ``cloud_shadows`` > 0 bakes the clouds' shadows into the ground, drawn from ``shadow_rng``;
    ``appearance`` the family's factors (sim/appearance.py), drawn from ``appearance_rng``;
    ``distractors`` the static objects beside the track (sim/distractors.py), drawn within
    ``distractor_range_m`` of the camera.
    """

    NOISE_BANK = 4
    NOISE_PAD = 32
    SKY_PHASES = 4
    TILT_MARGIN_DEG = 10.0  # largest roll / pitch the tilted path draws without clipping
    TILT_SKY_HALF_FROM_PX = 320  # the tilted path's sky at half resolution from this width up

    def __init__(
        self,
        track: Track,
        camera: CameraModel,
        lighting: Lighting | None = None,
        seed: int = 0,
        texture_ppm: float = 50.0,
        car_bgr: tuple[float, float, float] = (30.0, 60.0, 200.0),
        noise_std: float = 2.5,
        cloud_shadows: float = 0.0,
        shadow_rng: np.random.Generator | None = None,
        appearance: AppearanceConfig | None = None,
        appearance_rng: np.random.Generator | None = None,
        distractors: Sequence[Distractor] = (),
        distractor_range_m: float = 80.0,
    ) -> None:
        self.track = track
        self.camera = camera
        self.lighting = lighting if lighting is not None else Lighting()
        self.seed = int(seed)
        self.noise_std = float(noise_std)  # per-pixel Gaussian sensor noise, digital numbers
        self._rng = np.random.default_rng(self.seed)
        W, H = camera.width, camera.height
        self._out = np.empty((H, W, 3), np.uint8)
        self.cloud_shadows = float(cloud_shadows)  # baked into the ground (sim/texture.py)
        self.ground = build_ground_texture(
            track,
            self.lighting,
            self.seed,
            ppm=texture_ppm,
            cloud_shadows=self.cloud_shadows,
            shadow_rng=shadow_rng,
            appearance=appearance,
            appearance_rng=appearance_rng,
        )
        self._far = self.ground.far_bgr

        # horizon row for the fixed mount: rays with zero vertical component in the world
        R = camera.base_T_cam[:3, :3]
        Kinv = np.linalg.inv(camera.K)
        # vertical (world z) component of the ray through pixel (u, v): a*u + b*v + c
        a, b, c = R[2] @ Kinv
        if abs(b) < 1e-9:
            raise TwopointError("camera: optical axis rolled; horizon is not a row")
        u_mid = (W - 1) / 2.0
        v_h = -(a * u_mid + c) / b  # sky above (smaller v) when b < 0
        self.horizon_row = float(v_h)
        self.ground_row0 = int(np.clip(np.floor(v_h) + 1, 0, H))
        self._bands = self._ground_bands(R, Kinv)
        self._band_list = [b + T for b, T in zip(self._bands, self._band_T, strict=True)]
        self._tilt: dict[str, object] | None = None  # the tilted path's tables, built on first use
        self._build_sky(R, Kinv)
        self._build_noise()
        self._mesh = CarMesh.build(car_parts(car_bgr))
        self._scene = (
            DistractorScene(list(distractors), self.lighting, distractor_range_m)
            if len(distractors)
            else None
        )
        self._planes = frustum_planes(camera)

    # ----- precomputation ---------------------------------------------------------------------
    def _ground_bands(
        self, R: np.ndarray, Kinv: np.ndarray, row0: int | None = None
    ) -> list[tuple[int, int, int, int]]:
        """Row bands (r0, r1, pyramid level, reduction) of the ground, coarser towards the horizon.

        Also fills ``self._band_T``: per band the texel <- world map of its level and the
        full-image <- band-pixel map of its reduction. ``row0``: the first row (the level horizon's).
        """
        cam = self.camera
        h_cam = AXLE_HEIGHT_M + cam.base_T_cam[2, 3]
        u = (cam.width - 1) / 2.0
        rows = np.arange(self.ground_row0 if row0 is None else row0, cam.height, dtype=float)
        if len(rows) == 0:
            return []

        def ground_xy(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            """Ground point (relative to the camera, base_link axes) and slant range of rows v."""
            rays = (R @ Kinv @ np.stack([np.full_like(v, u), v, np.ones_like(v)])).T
            t = -h_cam / np.minimum(rays[:, 2], -1e-9)
            return rays[:, :2] * t[:, None], np.linalg.norm(rays, axis=1) * t

        p0, _ = ground_xy(rows - 0.5)
        p1, _ = ground_xy(rows + 0.5)
        _, dist = ground_xy(rows)
        along = np.linalg.norm(p1 - p0, axis=1) * self.ground.ppm  # texels per pixel, depth
        across = dist / cam.fx * self.ground.ppm  # texels per pixel, sideways
        geo = np.sqrt(np.maximum(along, 1e-9) * np.maximum(across, 1e-9))
        n_levels = len(self.ground.levels)
        level = np.clip(np.floor(np.log2(np.maximum(geo, 1.0)) + 0.3), 0, n_levels - 1).astype(int)
        level[~np.isfinite(geo)] = n_levels - 1
        # near rows magnify the texture: render them at 1/2 or 1/4 resolution and upsample
        scale = np.ones(len(rows), dtype=int)
        if cam.width % 4 == 0:
            scale[geo < 0.4] = 2
            scale[geo < 0.2] = 4
        key = level * 8 + scale
        bands: list[list[int]] = []
        r0 = 0
        for i in range(1, len(rows) + 1):
            if i == len(rows) or key[i] != key[r0]:
                bands.append([int(rows[r0]), int(rows[i - 1]) + 1, int(level[r0]), int(scale[r0])])
                r0 = i
        # a reduced band holds a whole number of reduced rows: hand spare rows to the band above
        # (bottom up, so a band that receives rows is trimmed after it received them)
        for k in range(len(bands) - 1, 0, -1):
            extra = (bands[k][1] - bands[k][0]) % bands[k][3]
            bands[k][0] += extra
            bands[k - 1][1] += extra
        bands = [b for b in bands if b[1] > b[0]]
        if bands and (bands[0][1] - bands[0][0]) % bands[0][3]:
            bands[0][3] = 1
        self._band_T = []
        for r0, _, lev, sc in bands:
            off = (sc - 1) / 2.0
            full_T_small = np.array([[sc, 0.0, off], [0.0, sc, off + r0], [0.0, 0.0, 1.0]])
            self._band_T.append((self.ground.texture_T_world(lev), full_T_small))
        return [tuple(b) for b in bands]

    def _build_sky(self, R: np.ndarray, Kinv: np.ndarray) -> None:
        if self.ground_row0 == 0:
            self._sky = None
            return
        self._sky, self._sky_scale, self._sky_rows, self._sky_maps = self._sky_tables(
            R, Kinv, self.ground_row0, 0.0
        )

    def _sky_tables(
        self,
        R: np.ndarray,
        Kinv: np.ndarray,
        n_sky: int,
        pad_el: float,
        half_from_px: int = 1000,
    ) -> tuple[Any, int, int, list[tuple[np.ndarray, np.ndarray]]]:
        """Panorama, scale, rows and remap tables of the sky in rows [0, n_sky); with ``pad_el``
        the level pose's panorama (``self._sky``) padded by ``pad_el`` rad of its top row (the maps
        index it that far below its top). Frames ``half_from_px`` wide or wider render the sky at
        half resolution."""
        cam = self.camera
        # large frames render the (smooth) sky at half resolution and upsample it
        sc = 2 if cam.width >= half_from_px and cam.width % 2 == 0 else 1
        sky_rows = min(int(np.ceil(n_sky / sc)) * sc, cam.height)
        vs, us = np.mgrid[0 : int(np.ceil(n_sky / sc)), 0 : cam.width // sc].astype(np.float64)
        uu, vv = sc * us + (sc - 1) / 2.0, sc * vs + (sc - 1) / 2.0
        rays = np.stack([uu, vv, np.ones_like(uu)], axis=-1) @ (R @ Kinv).T  # base_link directions
        az = np.arctan2(rays[..., 1], rays[..., 0])  # left positive
        el = np.arctan2(rays[..., 2], np.hypot(rays[..., 0], rays[..., 1]))
        ppr = max(cam.fx, cam.fy) / sc
        top = float(el.max()) + 0.02
        bottom = min(float(el.min()), 0.0) - 0.02
        if pad_el > 0 and self._sky is not None:
            flat = self._sky
            k0 = int(round(pad_el * flat.px_per_rad))
            image = cv2.copyMakeBorder(flat.image, k0, 0, 0, 0, cv2.BORDER_REPLICATE)
            pano = replace(flat, image=image, elev_top_rad=flat.elev_top_rad + k0 / flat.px_per_rad)
            # the maps index the level panorama (its top row, its resolution) whatever ``sc``
            ppr, top = flat.px_per_rad, flat.elev_top_rad
        else:
            pano = build_sky_panorama(
                self.lighting, self.seed, ppr, top, bottom, float(np.abs(az).max()) + 0.02
            )
        # fixed-point remap tables for SKY_PHASES sub-pixel yaw offsets; a frame picks one and
        # shifts the panorama by whole columns, which keeps the per-frame work to one remap
        mx = (az * ppr + pano.pad).astype(np.float32)
        my = ((top - el) * ppr).astype(np.float32)
        maps = [
            cv2.convertMaps(mx + np.float32(p / self.SKY_PHASES), my, cv2.CV_16SC2)
            for p in range(self.SKY_PHASES)
        ]
        return pano, sc, sky_rows, maps

    def _build_noise(self) -> None:
        cam = self.camera
        rng = np.random.default_rng(self.seed + 104729)
        shape = (cam.height + self.NOISE_PAD, cam.width + self.NOISE_PAD, 3)
        self._noise: list[tuple[np.ndarray, np.ndarray]] = []
        if self.noise_std <= 0:
            return
        for _ in range(self.NOISE_BANK):
            n = np.rint(rng.normal(0.0, self.noise_std, shape)).astype(np.int16)
            pos = np.clip(n, 0, 255).astype(np.uint8)
            neg = np.clip(-n, 0, 255).astype(np.uint8)
            self._noise.append((pos, neg))

    # ----- per frame --------------------------------------------------------------------------
    def render(
        self,
        world_T_base: np.ndarray,
        others: Sequence[np.ndarray] | None = (),
        rng: np.random.Generator | None = None,
        post: Any = None,
    ) -> np.ndarray:
        """The camera frame (uint8 BGR, H x W x 3) at ``world_T_base`` with cars at ``others``.

        ``post``: the camera's image effects for this frame (an
        :class:`~twopoint.sim.image_effects.ImageEffects` after its ``begin``): each band of
        sky and ground is blurred and gained as it is drawn, at its own resolution, the cars take
        the gain at their centre; the noise comes after. The returned array is new for each call.
        """
        rng = self._rng if rng is None else rng
        out = self._out
        Tin = np.asarray(world_T_base, dtype=float)
        if Tin.shape == (4, 4) and (Tin[2, 0] != 0.0 or Tin[2, 1] != 0.0):
            T = Tin.copy()  # tilted: 6-DoF over the local ground plane
            T[2, 3] = AXLE_HEIGHT_M
            c_T_w = _rigid_inverse(T @ self.camera.base_T_cam)
            self._draw_tilted(out, T, c_T_w, post)
        else:
            T = flatten(world_T_base)
            c_T_w = np.linalg.inv(T @ self.camera.base_T_cam)
            self._draw_sky(out, T, post)
            self._draw_ground(out, c_T_w, post=post)
        if (others is not None and len(others)) or self._scene is not None:
            self._draw_cars(out, c_T_w, others if others is not None else (), post)
        if self._noise:
            pos, neg = self._noise[int(rng.integers(len(self._noise)))]
            dy, dx = (int(k) for k in rng.integers(0, self.NOISE_PAD, 2))
            H, W = self.camera.height, self.camera.width
            frame = cv2.add(out, pos[dy : dy + H, dx : dx + W])  # the new array
            cv2.subtract(frame, neg[dy : dy + H, dx : dx + W], dst=frame)
            return frame
        return out.copy()

    def _draw_sky(self, out: np.ndarray, T: np.ndarray, post: Any = None) -> None:
        if self._sky is None:
            return
        yaw = float(np.arctan2(T[1, 0], T[0, 0])) % (2.0 * np.pi)
        offset = yaw * self._sky.px_per_rad
        col = int(np.floor(offset))
        phase = int(round((offset - col) * self.SKY_PHASES))
        if phase == self.SKY_PHASES:
            col, phase = col + 1, 0
        m1, m2 = self._sky_maps[phase]
        src = self._sky.image[:, col:]
        if self._sky_scale == 1:
            cv2.remap(
                src,
                m1,
                m2,
                cv2.INTER_LINEAR,
                dst=out[: self.ground_row0],
                borderMode=cv2.BORDER_REPLICATE,
            )
            if post is not None:
                post.band(out[: self.ground_row0], 0, self.ground_row0, 1)
            return
        small = cv2.remap(src, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        if post is not None:
            post.band(small, 0, small.shape[0] * self._sky_scale, self._sky_scale)
        size = (self.camera.width, small.shape[0] * self._sky_scale)
        if size[1] == self._sky_rows:  # rows below the horizon are overwritten by the ground
            cv2.resize(small, size, dst=out[: self._sky_rows], interpolation=cv2.INTER_LINEAR)
        else:
            out[: self._sky_rows] = cv2.resize(small, size, interpolation=cv2.INTER_LINEAR)[
                : self._sky_rows
            ]

    def _build_tilt(self) -> dict[str, Any]:
        """Tables of the tilted path: ground bands and sky rows TILT_MARGIN_DEG around the level
        horizon."""
        cam = self.camera
        W, H = cam.width, cam.height
        R = cam.base_T_cam[:3, :3]
        Kinv = np.linalg.inv(cam.K)
        tan_m = float(np.tan(np.radians(self.TILT_MARGIN_DEG)))
        margin = int(np.ceil(cam.fy * tan_m + 0.5 * W * tan_m)) + 2
        g0 = int(np.clip(self.ground_row0 - margin, 0, H))
        s1 = int(np.clip(self.ground_row0 + margin, 0, H))
        pad = np.radians(self.TILT_MARGIN_DEG)
        sky = self._sky_tables(R, Kinv, s1, pad, self.TILT_SKY_HALF_FROM_PX) if s1 > 0 else None
        sky_rows = sky[2] if sky is not None else 0
        k0 = int(round(pad * sky[0].px_per_rad)) if sky is not None else 0
        self._tilt = {
            "g0": g0,
            "s1": min(s1, sky_rows),
            # rows [g0, ground_row0) above the level horizon: the coarsest level's far ground
            # (near-uniform), one band from the tilted horizon down, at 1/4 resolution
            "far_level": len(self.ground.levels) - 1,
            "far_scale": 4 if W % 4 == 0 else 1,
            "sky": sky,
            "k0": k0,  # the sky panorama's rows of pitch margin
            "mask": np.empty((max(s1, 1), W), np.uint8),
            "Kinv": Kinv,
        }
        return self._tilt

    def _draw_tilted(self, out: np.ndarray, T: np.ndarray, c_T_w: np.ndarray, post: Any) -> None:
        """Sky and ground of a tilted pose (see the module docstring)."""
        tl = self._tilt if self._tilt is not None else self._build_tilt()
        g0, s1 = tl["g0"], tl["s1"]
        sky = tl["sky"]
        W = self.camera.width
        world_T_img = np.linalg.inv(self.camera.K @ c_T_w[:3, [0, 1, 3]])  # image -> world plane
        # the tilted horizon: sky where the ray through the pixel points up, a u + b v + c > 0;
        # rows [g0, lo) wholly sky, rows [lo, hi) crossed by the horizon line
        a, b, c = (c_T_w[:3, 2] @ tl["Kinv"]).tolist()  # (w_R_c[2] = c_T_w[:3, 2])
        lo, hi = g0, s1
        if b < -1e-12:
            v_l, v_r = -c / b, -(a * (W - 1) + c) / b
            lo = min(max(math.floor(min(v_l, v_r)), g0), s1)
            hi = min(max(math.ceil(max(v_l, v_r)) + 1, lo), s1)
        if sky is None:
            self._draw_tilted_ground(out, world_T_img, 0, post, tl)
            return
        # the sky straight into the frame (rows [0, hi) at least) ...
        pano, sc, _, maps = sky
        k0 = tl["k0"]
        pitch = math.asin(min(max(-float(T[2, 0]), -1.0), 1.0))  # nose down positive
        shift = min(max(round(pitch * pano.px_per_rad), -k0), k0)
        yaw = math.atan2(float(T[1, 0]), float(T[0, 0])) % (2.0 * math.pi)
        offset = yaw * pano.px_per_rad
        col = math.floor(offset)
        phase = round((offset - col) * self.SKY_PHASES)
        if phase == self.SKY_PHASES:
            col, phase = col + 1, 0
        m1, m2 = maps[phase]
        src = pano.image[k0 + shift :, col:]
        flags, border = cv2.INTER_LINEAR, cv2.BORDER_REPLICATE
        if sc == 1:
            cv2.remap(src, m1[:hi], m2[:hi], flags, dst=out[:hi], borderMode=border)
            if post is not None:
                post.band(out[:hi], 0, hi, 1)
        else:
            n = min(-(-hi // sc), m1.shape[0])  # the reduced rows that reach row hi
            small = cv2.remap(src, m1[:n], m2[:n], flags, borderMode=border)
            if post is not None:
                post.band(small, 0, n * sc, sc)
            cv2.resize(small, (W, n * sc), dst=out[: n * sc], interpolation=cv2.INTER_LINEAR)
        # ... the ground from row lo (its first band from row top <= lo), the sky's rows
        # [top, hi) put back above the horizon line
        top = self._tilted_ground_top(lo, tl)
        if top >= hi:
            self._draw_tilted_ground(out, world_T_img, lo, post, tl)
            return
        sky_rows = out[top:hi].copy()
        self._draw_tilted_ground(out, world_T_img, lo, post, tl)
        if b >= -1e-12:  # no horizon line (never within the margin)
            uu = np.arange(W, dtype=np.float64)
            above = (b * np.arange(top, hi, dtype=np.float64)[:, None] + (a * uu + c)) > 0.0
            np.copyto(out[top:hi], sky_rows, where=above[..., None])
            return
        # sky where v < v(u) = -(a u + c) / b: a uint8 mask of that polygon, one masked copy
        mask: np.ndarray = tl["mask"][: hi - top]
        mask[:] = 0
        v_l, v_r = -c / b - top, -(a * (W - 1) + c) / b - top
        quad = np.array([[0.0, -1.0], [W - 1.0, -1.0], [W - 1.0, v_r], [0.0, v_l]])
        cv2.fillConvexPoly(mask, np.round(quad * 16.0).astype(np.int32), 255, cv2.LINE_8, 4)
        cv2.copyTo(sky_rows, mask, out[top:hi])

    def _tilted_far_band(self, lo: int, tl: dict[str, Any]) -> tuple[int, int] | None:
        """(first row, scale) of the tilted path's far ground above the level horizon, drawn
        from the tilted horizon's row ``lo`` (None when that lies below the level horizon)."""
        g1 = self.ground_row0
        if lo >= g1:
            return None
        sc = tl["far_scale"]
        r0 = g1 - sc * (-(-(g1 - lo) // sc))  # whole reduced rows, from row lo or just above
        return (r0, sc) if r0 >= tl["g0"] else (lo, 1)

    def _tilted_ground_top(self, lo: int, tl: dict[str, Any]) -> int:
        """The first row the tilted path's ground bands draw when the horizon is at row ``lo``."""
        far = self._tilted_far_band(lo, tl)
        if far is not None:
            return far[0]
        for r0, r1, _, _ in self._bands:
            if r1 > lo:
                return r0
        return self.camera.height

    def _draw_tilted_ground(
        self, out: np.ndarray, world_T_img: np.ndarray, lo: int, post: Any, tl: dict[str, Any]
    ) -> None:
        """The tilted path's ground: the far band above the level horizon (from row ``lo``),
        then the level pose's bands that reach below row ``lo``."""
        bands = [b for b in self._band_list if b[1] > lo]
        far = self._tilted_far_band(lo, tl)
        if far is not None:
            r0, sc = far
            off = (sc - 1) / 2.0
            full_T_small = np.array([[sc, 0.0, off], [0.0, sc, off + r0], [0.0, 0.0, 1.0]])
            lev = tl["far_level"]
            far_band = (r0, self.ground_row0, lev, sc, self.ground.texture_T_world(lev))
            bands.insert(0, far_band + (full_T_small,))
        self._draw_bands(out, world_T_img, bands, post)

    def _draw_ground(self, out: np.ndarray, c_T_w: np.ndarray, post: Any = None) -> None:
        """The level pose's ground bands."""
        world_T_img = np.linalg.inv(self.camera.K @ c_T_w[:3, [0, 1, 3]])  # image -> world plane
        self._draw_bands(out, world_T_img, self._band_list, post)

    THIN_RUN_ROWS = 40  # full-resolution bands given to ``post`` together, up to this many rows

    def _draw_bands(
        self,
        out: np.ndarray,
        world_T_img: np.ndarray,
        bands: Sequence[tuple[int, int, int, int, np.ndarray, np.ndarray]],
        post: Any,
    ) -> None:
        """Ground bands (r0, r1, pyramid level, reduction, texel <- world, full <- band pixel),
        each from its pyramid level, drawn at 1/reduction resolution (then upsampled), with the
        effects of ``post`` on the band as drawn: consecutive full-resolution bands (the thin
        ones towards the horizon) together, up to THIN_RUN_ROWS rows."""
        W = self.camera.width
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        run0 = run1 = 0  # the pending full-resolution rows for ``post``
        for r0, r1, lev, sc, tex_T_world, full_T_small in bands:
            M = tex_T_world @ world_T_img @ full_T_small  # band pixel -> texel
            tex = self.ground.levels[lev]
            if sc == 1:
                cv2.warpPerspective(
                    tex,
                    M,
                    (W, r1 - r0),
                    dst=out[r0:r1],
                    flags=flags,
                    borderMode=cv2.BORDER_CONSTANT,
                    borderValue=self._far,
                )
                if post is not None:
                    if run1 != r0 or r1 - run0 > self.THIN_RUN_ROWS:
                        if run1 > run0:
                            post.band(out[run0:run1], run0, run1, 1)
                        run0 = r0
                    run1 = r1
                continue
            small = cv2.warpPerspective(
                tex,
                M,
                (W // sc, (r1 - r0) // sc),
                flags=flags,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=self._far,
            )
            if post is not None:
                post.band(small, r0, r1, sc)
            cv2.resize(small, (W, r1 - r0), dst=out[r0:r1], interpolation=cv2.INTER_LINEAR)
        if post is not None and run1 > run0:
            post.band(out[run0:run1], run0, run1, 1)

    def _project(self, pts_cam: np.ndarray) -> np.ndarray:
        """Optical-frame points (..., 3) -> pixel coordinates with 4 fractional bits (int32)."""
        K = self.camera.K
        uv = pts_cam[..., :2] / pts_cam[..., 2:3] * (K[0, 0], K[1, 1]) + (K[0, 2], K[1, 2])
        return np.round(uv * 16.0).astype(np.int32)

    def _draw_shadow(self, out: np.ndarray, c_T_car: np.ndarray) -> None:
        """Darken the ground under the car (footprint + 6 cm, soft edge)."""
        lo, hi = BODY_BOX_MIN_BASE_M - 0.06, BODY_BOX_MAX_BASE_M + 0.06
        g = -AXLE_HEIGHT_M + 0.002
        quad = np.array(
            [[lo[0], lo[1], g], [hi[0], lo[1], g], [hi[0], hi[1], g], [lo[0], hi[1], g]]
        )
        self._draw_shadow_poly(out, quad @ c_T_car[:3, :3].T + c_T_car[:3, 3])

    def _draw_shadow_poly(self, out: np.ndarray, quad_cam: np.ndarray, fast: bool = False) -> None:
        """Darken the ground inside the polygon ``quad_cam`` (optical frame, on the ground),
        soft edge (``fast``: in uint8, the distractors' many shadows; the cars' stay in float)."""
        poly = clip_near(quad_cam, NEAR_M)
        if len(poly) < 3:
            return
        pts = self._project(poly)
        (u0, v0), (u1, v1) = pts.min(axis=0).tolist(), pts.max(axis=0).tolist()
        x0, y0 = max(u0 // 16 - 4, 0), max(v0 // 16 - 4, 0)
        x1, y1 = min(u1 // 16 + 5, out.shape[1]), min(v1 // 16 + 5, out.shape[0])
        if x1 <= x0 or y1 <= y0:
            return
        strength = 0.35 + 0.3 * (1.0 - self.lighting.ambient)
        if fast:  # uint8 throughout (the distractors'): darken by strength * mask / 255
            m8 = np.zeros((y1 - y0, x1 - x0), np.uint8)
            cv2.fillConvexPoly(
                m8, pts - np.array([x0 * 16, y0 * 16], np.int32), 255, cv2.LINE_AA, 4
            )
            if min(m8.shape) > 6:
                m8 = cv2.GaussianBlur(m8, (0, 0), 1.5)
            roi = out[y0:y1, x0:x1]
            dark = cv2.multiply(roi, cv2.cvtColor(m8, cv2.COLOR_GRAY2BGR), scale=strength / 255.0)
            cv2.subtract(roi, dark, dst=roi)
            return
        mask = np.zeros((y1 - y0, x1 - x0), np.float32)
        cv2.fillConvexPoly(mask, pts - np.array([x0 * 16, y0 * 16], np.int32), 1.0, cv2.LINE_AA, 4)
        if min(mask.shape) > 6:
            mask = cv2.GaussianBlur(mask, (0, 0), 1.5)
        mask[mask < 0.02] = 0.0
        keep = 1.0 - strength * mask  # exactly 1 outside the shadow: those pixels stay untouched
        roi = out[y0:y1, x0:x1]
        out[y0:y1, x0:x1] = (roi * keep[..., None]).astype(np.uint8)

    def _draw_car(
        self,
        out: np.ndarray,
        c_T_car: np.ndarray,
        w_R_c: np.ndarray,
        gain: np.ndarray | None = None,
    ) -> None:
        """Fill the camera-facing quads of one car, clipped to the near plane, in painter's order
        (``gain``: the camera's gains (B, G, R) on its colours)."""
        mesh = self._mesh
        R, t = c_T_car[:3, :3], c_T_car[:3, 3]
        pc = mesh.quads @ R.T + t  # (Q, 4, 3) optical frame
        n_cam = mesh.normals @ R.T
        visible = np.einsum("qj,qj->q", n_cam, pc[:, 0]) < 0.0
        # Lambert shading with an ambient term, under the run's light
        lt = self.lighting
        n_w = n_cam @ w_R_c.T
        k = lt.ambient * (0.75 + 0.25 * n_w[:, 2]) + (1.0 - lt.ambient) * np.maximum(
            n_w @ lt.sun_direction_world, 0.0
        )
        bgr = np.clip(mesh.bgr * (0.35 + 0.9 * k)[:, None] * lt.channel_gain, 0.0, 255.0)
        if gain is not None:
            bgr = np.clip(bgr * gain, 0.0, 255.0)
        in_front = bool(pc[..., 2].min() >= NEAR_M)
        uv = self._project(pc) if in_front else None
        # wheels first (far to near), then shell and deck: the deck goes first when the camera is
        # below the shell's top (then the shell can hide the deck's lower part, never the reverse)
        cam_in_car = -R.T @ t
        wd = np.linalg.norm(mesh.wheel_centres - cam_in_car, axis=1)
        order = [int(i) for i in np.argsort(-wd)]
        order += [4, 5] if cam_in_car[2] > mesh.shell_top else [5, 4]
        for g in order:
            for q in np.flatnonzero(visible & (mesh.group == g)):
                if in_front:
                    pts = uv[q]
                else:
                    poly = clip_near(pc[q], NEAR_M)
                    if len(poly) < 3:
                        continue
                    pts = self._project(poly)
                c = bgr[q]
                cv2.fillConvexPoly(
                    out, pts, (float(c[0]), float(c[1]), float(c[2])), cv2.LINE_AA, 4
                )

    def _draw_cars(
        self, out: np.ndarray, c_T_w: np.ndarray, others: Sequence[np.ndarray], post: Any = None
    ) -> None:
        w_R_c = c_T_w[:3, :3].T
        corners = car_box_corners_base()
        W, H = self.camera.width, self.camera.height
        cars = []
        for pose in others:
            c_T_car = c_T_w @ _on_plane(pose)
            pc = corners @ c_T_car[:3, :3].T + c_T_car[:3, 3]
            if pc[:, 2].max() < NEAR_M:  # entirely behind the near plane
                continue
            if pc[:, 2].min() >= NEAR_M:  # entirely in front: skip it if it projects off the image
                uv = self._project(pc) / 16.0
                if (
                    uv[:, 0].max() < -8
                    or uv[:, 0].min() > W + 8
                    or uv[:, 1].max() < -8
                    or uv[:, 1].min() > H + 8
                ):
                    continue
            centre = pc.mean(axis=0)
            gain = None
            if post is not None:  # the camera's gains at the car's centre (or the image's)
                K = self.camera.K
                u, v = (K[0, 2], K[1, 2])
                if centre[2] >= NEAR_M:
                    u = K[0, 0] * centre[0] / centre[2] + K[0, 2]
                    v = K[1, 1] * centre[1] / centre[2] + K[1, 2]
                gain = post.gain_at(float(u), float(v))
            cars.append((float(np.linalg.norm(centre)), c_T_car, gain))
        items: list[tuple[float, Any, Any]] = cars
        if self._scene is not None:
            items = items + self._distractor_items(c_T_w, post)
        items.sort(key=lambda c: -c[0])
        for _, what, _ in items:
            if isinstance(what, int):
                solid = self._scene.solids[what]  # type: ignore[union-attr]
                quad = solid.footprint @ c_T_w[:3, :3].T + c_T_w[:3, 3]
                self._draw_shadow_poly(out, quad, fast=True)
            else:
                self._draw_shadow(out, what)
        for _, what, gain in items:
            if isinstance(what, int):
                self._draw_distractor(out, c_T_w, what, gain)
            else:
                self._draw_car(out, what, w_R_c, gain)

    def _distractor_items(self, c_T_w: np.ndarray, post: Any) -> list[tuple[float, Any, Any]]:
        """(distance, index, gain) of the distractors in view (sphere against the frustum)."""
        scene = self._scene
        assert scene is not None
        items: list[tuple[float, Any, Any]] = []
        K = self.camera.K
        for i in scene.visible(c_T_w, self._planes, NEAR_M):
            centre = c_T_w[:3, :3] @ scene.centres[i] + c_T_w[:3, 3]
            gain = None
            if post is not None:
                u, v = (K[0, 2], K[1, 2])
                if centre[2] >= NEAR_M:
                    u = K[0, 0] * centre[0] / centre[2] + K[0, 2]
                    v = K[1, 1] * centre[1] / centre[2] + K[1, 2]
                gain = post.gain_at(float(u), float(v))
            items.append((float(np.linalg.norm(centre)), int(i), gain))
        return items

    def _draw_distractor(
        self, out: np.ndarray, c_T_w: np.ndarray, i: int, gain: np.ndarray | None
    ) -> None:
        """Fill distractor ``i``'s camera-facing faces, part by part in painter's order."""
        scene = self._scene
        assert scene is not None
        s = scene.solids[i]
        R, t = c_T_w[:3, :3], c_T_w[:3, 3]
        faces = scene.front_faces(i, -R.T @ t)
        pv = s.verts @ R.T + t  # (V, 3) optical frame
        bgr = (s.bgr if gain is None else np.clip(s.bgr * gain, 0.0, 255.0)).tolist()
        n_verts = scene.n_verts[i]
        fill, aa = cv2.fillConvexPoly, cv2.LINE_AA
        if float(pv[:, 2].min()) >= NEAR_M:  # wholly in front: every face projected at once
            uv = self._project(pv)[s.face_idx]  # (F, MAX_VERTS, 2)
            for f in faces:
                fill(out, uv[f, : n_verts[f]], bgr[f], aa, 4)
            return
        for f in faces:
            poly = clip_near(pv[s.face_idx[f, : n_verts[f]]], NEAR_M)
            if len(poly) >= 3:
                fill(out, self._project(poly), bgr[f], aa, 4)


def _on_plane(world_T_base: np.ndarray) -> np.ndarray:
    """A car's pose as drawn: level poses flattened; tilted ones keep roll and pitch, base_link
    ``AXLE_HEIGHT_M`` above the drawn ground plane."""
    T = np.asarray(world_T_base, dtype=float)
    if T.shape == (4, 4) and (T[2, 0] != 0.0 or T[2, 1] != 0.0):
        T = T.copy()
        T[2, 3] = AXLE_HEIGHT_M
        return T
    return flatten(T)


def frustum_planes(camera: CameraModel, margin_px: float = 8.0) -> np.ndarray:
    """The view frustum's four side planes through the optical centre (4, 3): unit normals
    pointing out of it, in the optical frame (the image plus ``margin_px`` on every side)."""
    K, W, H = camera.K, camera.width, camera.height
    ar = (W + margin_px - K[0, 2]) / K[0, 0]
    al = (K[0, 2] + margin_px) / K[0, 0]
    ab = (H + margin_px - K[1, 2]) / K[1, 1]
    at = (K[1, 2] + margin_px) / K[1, 1]
    n = np.array([[1.0, 0.0, -ar], [-1.0, 0.0, -al], [0.0, 1.0, -ab], [0.0, -1.0, -at]])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def _rigid_inverse(T: np.ndarray) -> np.ndarray:
    """The inverse of a rigid 4x4 transform (R^T, -R^T t)."""
    out = np.eye(4)
    Rt = T[:3, :3].T
    out[:3, :3] = Rt
    out[:3, 3] = -Rt @ T[:3, 3]
    return out
