"""Fast renderer of the simulated world as the AutoRally forward camera sees it.

The world is flat (ground z = 0, base_link ``AXLE_HEIGHT_M`` above it): the ground of a frame is one
perspective warp of a top-down world texture (a homography image <- world plane), done in row
bands that sample coarser pyramid levels towards the horizon; the sky is a cylindrical panorama
indexed by azimuth and elevation; other cars are boxes (sim/car_model.py) filled with
cv2.fillConvexPoly after back-face culling and clipping against the near plane, far to near, over a
soft contact shadow. Per-frame Gaussian sensor noise is added from a seeded bank of noise images at
random offsets. The camera model (intrinsics, mount) is :class:`twopoint.camera.CameraModel`.

Poses with roll and pitch (uneven ground, sim/terrain.py) render in 6-DoF with one approximation:
the ground stays a horizontal plane at the local ground height (base_link ``AXLE_HEIGHT_M`` above
it), so the horizon and the lane move with the body's pitch and roll, but the terrain's own relief
is not drawn. That path (built on the first tilted pose) draws the ground bands from
``TILT_MARGIN_DEG`` worth of rows above the level horizon (those above it, the coarsest level's
near-uniform far ground, at 1/4 resolution), the sky shifted by the pitch (its tilt with the roll
is ignored: it is smooth; at half resolution from ``TILT_SKY_HALF_FROM_PX`` wide frames), and puts
the sky back above the true, tilted horizon line (a polygon mask, one masked copy).
Other cars keep their roll and pitch and stand on the same plane. Level poses take the flat path.
"""

from __future__ import annotations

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
from twopoint.sim.car_model import NEAR_M, CarMesh, car_parts, clip_near
from twopoint.sim.lighting import Lighting
from twopoint.sim.texture import build_ground_texture, build_sky_panorama
from twopoint.track import Track


class CameraRenderer:
    """Renders the forward camera view of ``track`` under ``lighting``; textures fixed by ``seed``.

    ``render(world_T_base, others, rng)`` returns a uint8 BGR (height, width, 3) frame; ``others``
    are world_T_base poses of other cars (drawn as boxes), ``rng`` draws the sensor noise.
    ``cloud_shadows`` > 0 bakes the clouds' shadows into the ground, drawn from ``shadow_rng``.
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
        self._tilt: dict[str, object] | None = None  # the tilted path's tables, built on first use
        self._build_sky(R, Kinv)
        self._build_noise()
        self._mesh = CarMesh.build(car_parts(car_bgr))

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
    ) -> np.ndarray:
        """The camera frame (uint8 BGR, H x W x 3) at ``world_T_base`` with cars at ``others``.

        The returned array is new for each call.
        """
        rng = self._rng if rng is None else rng
        out = self._out
        Tin = np.asarray(world_T_base, dtype=float)
        if Tin.shape == (4, 4) and (Tin[2, 0] != 0.0 or Tin[2, 1] != 0.0):
            T = Tin.copy()  # tilted: 6-DoF over the local ground plane
            T[2, 3] = AXLE_HEIGHT_M
            c_T_w = np.linalg.inv(T @ self.camera.base_T_cam)
            self._draw_tilted(out, T, c_T_w)
        else:
            T = flatten(world_T_base)
            c_T_w = np.linalg.inv(T @ self.camera.base_T_cam)
            self._draw_sky(out, T)
            self._draw_ground(out, c_T_w)
        if others is not None and len(others):
            self._draw_cars(out, c_T_w, others)
        if self._noise:
            pos, neg = self._noise[int(rng.integers(len(self._noise)))]
            dy, dx = (int(k) for k in rng.integers(0, self.NOISE_PAD, 2))
            H, W = self.camera.height, self.camera.width
            cv2.add(out, pos[dy : dy + H, dx : dx + W], dst=out)
            cv2.subtract(out, neg[dy : dy + H, dx : dx + W], dst=out)
        return out.copy()

    def _draw_sky(self, out: np.ndarray, T: np.ndarray) -> None:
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
            return
        small = cv2.remap(src, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        size = (self.camera.width, small.shape[0] * self._sky_scale)
        if size[1] == self._sky_rows:  # rows below the horizon are overwritten by the ground
            cv2.resize(small, size, dst=out[: self._sky_rows], interpolation=cv2.INTER_LINEAR)
        else:
            out[: self._sky_rows] = cv2.resize(small, size, interpolation=cv2.INTER_LINEAR)[
                : self._sky_rows
            ]

    def _build_tilt(self) -> dict[str, object]:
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
        # the level pose's bands below its horizon; above it, thin bands at the coarsest level
        # (far ground), skipped when the tilted horizon lies below them
        top = len(self.ground.levels) - 1
        tex_T_world = self.ground.texture_T_world(top)
        bands: list[tuple[int, int, int, int]] = []
        band_T: list[tuple[np.ndarray, np.ndarray]] = []
        # (that far ground is the coarsest level's near-uniform colour: drawn at 1/4 resolution)
        for r0 in range(g0, self.ground_row0, 8):
            r1 = min(r0 + 8, self.ground_row0)
            sc = 4 if W % 4 == 0 and (r1 - r0) % 4 == 0 else 1
            off = (sc - 1) / 2.0
            bands.append((r0, r1, top, sc))
            full_T_small = np.array([[sc, 0.0, off], [0.0, sc, off + r0], [0.0, 0.0, 1.0]])
            band_T.append((tex_T_world, full_T_small))
        bands += self._bands
        band_T += self._band_T
        pad = np.radians(self.TILT_MARGIN_DEG)
        sky = self._sky_tables(R, Kinv, s1, pad, self.TILT_SKY_HALF_FROM_PX) if s1 > 0 else None
        sky_rows = sky[2] if sky is not None else 0
        self._tilt = {
            "g0": g0,
            "s1": min(s1, sky_rows),
            "bands": bands,
            "band_T": band_T,
            "sky": sky,
            "buf": np.empty((max(sky_rows, 1), W, 3), np.uint8),
            "mask": np.empty((max(s1 - g0, 1), W), np.uint8),
            "Kinv": Kinv,
        }
        return self._tilt

    def _draw_tilted(self, out: np.ndarray, T: np.ndarray, c_T_w: np.ndarray) -> None:
        """Sky and ground of a tilted pose (see the module docstring)."""
        tl = self._tilt if self._tilt is not None else self._build_tilt()
        g0, s1 = int(tl["g0"]), int(tl["s1"])  # type: ignore[call-overload]
        sky = tl["sky"]
        W = self.camera.width
        # the tilted horizon: sky where the ray through the pixel points up, a u + b v + c > 0;
        # rows [g0, lo) wholly sky, rows [lo, hi) crossed by the horizon line
        w_R_c = c_T_w[:3, :3].T
        a, b, c = w_R_c[2] @ tl["Kinv"]  # type: ignore[operator]
        lo, hi = g0, s1
        if b < -1e-12:
            v_l, v_r = -c / b, -(a * (W - 1) + c) / b
            lo = int(np.clip(np.floor(min(v_l, v_r)), g0, s1))
            hi = int(np.clip(np.ceil(max(v_l, v_r)) + 1, lo, s1))
        if sky is None:
            lo = hi = 0
        self._draw_ground(out, c_T_w, tl["bands"], tl["band_T"], lo)  # type: ignore[arg-type]
        if sky is None:
            return
        pano, sc, sky_rows, maps = sky  # type: ignore[misc]
        pitch = float(np.arcsin(np.clip(-T[2, 0], -1.0, 1.0)))  # nose down positive
        k0 = int(round(np.radians(self.TILT_MARGIN_DEG) * pano.px_per_rad))
        shift = int(np.clip(round(pitch * pano.px_per_rad), -k0, k0))
        yaw = float(np.arctan2(T[1, 0], T[0, 0])) % (2.0 * np.pi)
        offset = yaw * pano.px_per_rad
        col = int(np.floor(offset))
        phase = int(round((offset - col) * self.SKY_PHASES))
        if phase == self.SKY_PHASES:
            col, phase = col + 1, 0
        m1, m2 = maps[phase]
        src = pano.image[k0 + shift :, col:]
        flags, border = cv2.INTER_LINEAR, cv2.BORDER_REPLICATE
        if sc == 1:
            if lo > 0:
                cv2.remap(src, m1[:lo], m2[:lo], flags, dst=out[:lo], borderMode=border)
            part = (
                cv2.remap(src, m1[lo:hi], m2[lo:hi], flags, borderMode=border) if hi > lo else None
            )
        else:
            buf: np.ndarray = tl["buf"]  # type: ignore[assignment]
            n = min(-(-hi // sc), m1.shape[0])  # the half-resolution rows that reach row hi
            small = cv2.remap(src, m1[:n], m2[:n], flags, borderMode=border)
            if n * sc <= buf.shape[0]:
                cv2.resize(small, (W, n * sc), dst=buf[: n * sc], interpolation=cv2.INTER_LINEAR)
            else:
                rows = buf.shape[0]
                buf[:] = cv2.resize(small, (W, n * sc), interpolation=cv2.INTER_LINEAR)[:rows]
            out[:lo] = buf[:lo]
            part = buf[lo:hi]
        if part is not None and b >= -1e-12:  # no horizon line (never within the margin)
            uu = np.arange(W, dtype=np.float64)
            above = (b * np.arange(lo, hi, dtype=np.float64)[:, None] + (a * uu + c)) > 0.0
            np.copyto(out[lo:hi], part, where=above[..., None])
        elif part is not None:
            # sky where v < v(u) = -(a u + c) / b: a uint8 mask of that polygon, one masked copy
            mask: np.ndarray = tl["mask"][: hi - lo]  # type: ignore[index]
            mask[:] = 0
            v_l, v_r = -c / b - lo, -(a * (W - 1) + c) / b - lo
            quad = np.array([[0.0, -1.0], [W - 1.0, -1.0], [W - 1.0, v_r], [0.0, v_l]])
            cv2.fillConvexPoly(mask, np.round(quad * 16.0).astype(np.int32), 255, cv2.LINE_8, 4)
            cv2.copyTo(part, mask, out[lo:hi])

    def _draw_ground(
        self,
        out: np.ndarray,
        c_T_w: np.ndarray,
        bands: list[tuple[int, int, int, int]] | None = None,
        band_T: list[tuple[np.ndarray, np.ndarray]] | None = None,
        min_row: int = 0,
    ) -> None:
        world_T_img = np.linalg.inv(self.camera.K @ c_T_w[:3, [0, 1, 3]])  # image -> world plane
        W = self.camera.width
        for (r0, r1, lev, sc), (tex_T_world, full_T_small) in zip(
            self._bands if bands is None else bands,
            self._band_T if band_T is None else band_T,
            strict=True,
        ):
            if r1 <= min_row:  # wholly above the (tilted) horizon: the sky covers it
                continue
            M = tex_T_world @ world_T_img @ full_T_small  # band pixel -> texel
            size = (W // sc, (r1 - r0) // sc)
            flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
            tex = self.ground.levels[lev]
            if sc == 1:
                cv2.warpPerspective(
                    tex,
                    M,
                    size,
                    dst=out[r0:r1],
                    flags=flags,
                    borderMode=cv2.BORDER_CONSTANT,
                    borderValue=self._far,
                )
            else:
                small = cv2.warpPerspective(
                    tex, M, size, flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=self._far
                )
                cv2.resize(small, (W, r1 - r0), dst=out[r0:r1], interpolation=cv2.INTER_LINEAR)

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
        poly = clip_near(quad @ c_T_car[:3, :3].T + c_T_car[:3, 3], NEAR_M)
        if len(poly) < 3:
            return
        pts = self._project(poly)
        x0, y0 = np.maximum(pts.min(axis=0) // 16 - 4, 0)
        x1, y1 = pts.max(axis=0) // 16 + 5
        x1, y1 = min(x1, out.shape[1]), min(y1, out.shape[0])
        if x1 <= x0 or y1 <= y0:
            return
        mask = np.zeros((y1 - y0, x1 - x0), np.float32)
        cv2.fillConvexPoly(mask, pts - np.array([x0 * 16, y0 * 16], np.int32), 1.0, cv2.LINE_AA, 4)
        if min(mask.shape) > 6:
            mask = cv2.GaussianBlur(mask, (0, 0), 1.5)
        mask[mask < 0.02] = 0.0
        strength = 0.35 + 0.3 * (1.0 - self.lighting.ambient)
        keep = 1.0 - strength * mask  # exactly 1 outside the shadow: those pixels stay untouched
        roi = out[y0:y1, x0:x1]
        out[y0:y1, x0:x1] = (roi * keep[..., None]).astype(np.uint8)

    def _draw_car(self, out: np.ndarray, c_T_car: np.ndarray, w_R_c: np.ndarray) -> None:
        """Fill the camera-facing quads of one car, clipped to the near plane, in painter's order."""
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

    def _draw_cars(self, out: np.ndarray, c_T_w: np.ndarray, others: Sequence[np.ndarray]) -> None:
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
            cars.append((float(np.linalg.norm(pc.mean(axis=0))), c_T_car))
        cars.sort(key=lambda c: -c[0])
        for _, c_T_car in cars:
            self._draw_shadow(out, c_T_car)
        for _, c_T_car in cars:
            self._draw_car(out, c_T_car, w_R_c)


def _on_plane(world_T_base: np.ndarray) -> np.ndarray:
    """A car's pose as drawn: level poses flattened; tilted ones keep roll and pitch, base_link
    ``AXLE_HEIGHT_M`` above the drawn ground plane."""
    T = np.asarray(world_T_base, dtype=float)
    if T.shape == (4, 4) and (T[2, 0] != 0.0 or T[2, 1] != 0.0):
        T = T.copy()
        T[2, 3] = AXLE_HEIGHT_M
        return T
    return flatten(T)
