"""The appearance factors drawn into the lit ground texture (settings: ``sim/appearance.py``).

Texel (u, v) of the texture is at world x = x0_m + u / ppm, y = y1_m - v / ppm (ENU, rows grow
southwards, so a world angle is minus the image's); lateral offsets are from the centerline, left
positive (``Track.offset_point``).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from twopoint.sim.appearance import (
    AppearanceConfig,
    PuddlesConfig,
    TreeShadowsConfig,
    TyreTracksConfig,
)
from twopoint.sim.lighting import Lighting
from twopoint.track import Track


class GroundPainter:
    """Draws into a BGR uint8 ground texture of ``shape`` (rows, columns) whose texel (u, v) is at
    world x = x0_m + u / ppm, y = y1_m - v / ppm (``sim/texture.py`` draws its own lines with it
    too)."""

    def __init__(
        self, track: Track, x0_m: float, y1_m: float, ppm: float, shape: tuple[int, int]
    ) -> None:
        self.track, self.x0, self.y1, self.ppm = track, float(x0_m), float(y1_m), float(ppm)
        self.shape = (int(shape[0]), int(shape[1]))

    def px(self, xy: np.ndarray) -> np.ndarray:
        """World (N, 2) -> texel coordinates with 4 fractional bits (cv2's ``shift=4``)."""
        uv = np.c_[(xy[:, 0] - self.x0) * self.ppm, (self.y1 - xy[:, 1]) * self.ppm]
        return np.round(uv * 16.0).astype(np.int32)

    def point(self, xy: np.ndarray) -> tuple[int, int]:
        """One world point (2,) as :meth:`px`'s texel point, for cv2's ``center`` / ``pt``."""
        u, v = self.px(np.asarray(xy, float)[None])[0]
        return int(u), int(v)

    def on_track(self, s_m: float, lateral_m: float) -> np.ndarray:
        """The world point (2,) at arc length ``s_m`` and lateral offset ``lateral_m``."""
        return self.track.offset_point(np.array([s_m]), np.array([lateral_m]))[0]

    def half_width(self, s_m: float) -> float:
        """Half the driving surface's width at ``s_m``."""
        return float(np.interp(s_m, self.track.s_m, self.track.width_m)) / 2.0

    def count(self, per_100m: float) -> int:
        """How many of a thing ``per_100m`` of track this track has."""
        return int(round(per_100m * self.track.length_m / 100.0))

    def mask(self) -> np.ndarray:
        """An empty 0/255 drawing mask of the texture's size."""
        return np.zeros(self.shape, np.uint8)

    def soft(self, mask: np.ndarray, edge_m: float) -> np.ndarray:
        """A drawn 0/255 mask as float32 weights in [0, 1] with edges about ``edge_m`` wide."""
        k = max(1, int(round(edge_m * self.ppm))) | 1
        return cv2.GaussianBlur(mask, (k, k), 0).astype(np.float32) * (1.0 / 255.0)


def paint(
    ground: np.ndarray,
    pt: GroundPainter,
    lighting: Lighting,
    cfg: AppearanceConfig,
    rng: np.random.Generator,
) -> None:
    """Bake ``cfg``'s factors into ``ground`` (lit BGR uint8, in place), in a fixed order (tyre
    tracks, puddles, shadows) so that one factor's draws never move another's."""
    g_tracks, g_puddles, g_shadows = rng.spawn(3)
    if cfg.tyre_tracks.strength > 0.0:
        _tyre_tracks(ground, pt, cfg.tyre_tracks, g_tracks)
    if cfg.puddles.per_100m > 0.0:
        _puddles(ground, pt, cfg.puddles, lighting, g_puddles)
    if cfg.tree_shadows.per_100m > 0.0:
        _tree_shadows(ground, pt, cfg.tree_shadows, lighting, g_shadows)


def _smooth_noise(rng: np.random.Generator, n: int, cell: float) -> np.ndarray:
    """Unit-std periodic noise of ``n`` samples with features about ``cell`` samples long."""
    k = max(4, int(round(n / max(cell, 1.0))))
    spectrum = np.zeros(n // 2 + 1, complex)
    m = min(k, len(spectrum) - 1)
    spectrum[1 : m + 1] = rng.standard_normal(m) + 1j * rng.standard_normal(m)
    x = np.fft.irfft(spectrum, n)
    return x / max(float(x.std()), 1e-9)


def _tyre_tracks(
    ground: np.ndarray, pt: GroundPainter, cfg: TyreTracksConfig, rng: np.random.Generator
) -> None:
    track = pt.track
    step = 0.1
    s = np.arange(0.0, track.length_m, step)
    mask = pt.mask()
    thick = max(1, round(cfg.width_m * pt.ppm))
    for _ in range(cfg.passes):
        lat = cfg.offset_m + cfg.wander_m * _smooth_noise(rng, len(s), cfg.wander_length_m / step)
        for side in (-0.5, 0.5):
            xy = track.offset_point(s, lat + side * cfg.wheel_track_m)
            cv2.polylines(mask, [pt.px(xy)], True, 255, thick, cv2.LINE_AA, 4)
    w = pt.soft(mask, 0.06) * float(cfg.strength)
    for c, wet in enumerate((0.9, 1.0, 1.15)):  # wet soil: darker, the red most
        ground[..., c] = np.clip(ground[..., c] * (1.0 - wet * w), 0, 255)


def _puddles(
    ground: np.ndarray,
    pt: GroundPainter,
    cfg: PuddlesConfig,
    lighting: Lighting,
    rng: np.random.Generator,
) -> None:
    n = pt.count(cfg.per_100m)
    if n == 0:
        return
    rim, water = pt.mask(), pt.mask()
    lo, hi = (float(v) for v in cfg.radius_m)
    for s in rng.uniform(0.0, pt.track.length_m, n):
        a = float(rng.uniform(lo, hi))
        b = a * float(rng.uniform(0.4, 0.9))
        lat = float(rng.uniform(-1.0, 1.0)) * max(pt.half_width(s) - a, 0.0)
        ang = math.degrees(float(pt.track.heading(np.array([s]))[0]) + rng.uniform(-0.5, 0.5))
        centre = pt.point(pt.on_track(s, lat))
        axes = (int(a * pt.ppm * 16), int(b * pt.ppm * 16))
        # the texture's rows grow southwards: a world angle is minus the image's
        cv2.ellipse(rim, centre, axes, -ang, 0, 360, 255, -1, cv2.LINE_AA, 4)
        inner = (int(0.75 * axes[0]), int(0.75 * axes[1]))
        cv2.ellipse(water, centre, inner, -ang, 0, 360, 255, -1, cv2.LINE_AA, 4)
    w_rim, w_water = pt.soft(rim, 0.08), pt.soft(water, 0.08)
    gain = lighting.channel_gain
    sky = 0.5 * (np.asarray(lighting.sky_horizon_bgr) + np.asarray(lighting.sky_zenith_bgr))
    sky = np.clip(sky * gain, 0.0, 255.0)
    for c in range(3):
        g = ground[..., c].astype(np.float32)
        mud = g * (1.0 - 0.45 * w_rim)  # wet mud round the water
        mirror = (1.0 - cfg.reflect) * 0.4 * g + cfg.reflect * float(sky[c])
        ground[..., c] = np.clip(mud + w_water * (mirror - mud), 0, 255)


def _tree_shadows(
    ground: np.ndarray,
    pt: GroundPainter,
    cfg: TreeShadowsConfig,
    lighting: Lighting,
    rng: np.random.Generator,
) -> None:
    n = pt.count(cfg.per_100m)
    if n == 0:
        return
    elev = max(float(lighting.sun_elevation_rad), math.radians(1.0))
    away = -np.array([math.cos(lighting.sun_azimuth_rad), math.sin(lighting.sun_azimuth_rad)])
    stretch = 1.0 / math.sin(elev)  # a sphere's shadow on flat ground: R by R / sin(elevation)
    mask = pt.mask()
    ang = -math.degrees(math.atan2(away[1], away[0]))  # image angle of the shadow's long axis
    trunk = max(1, round(cfg.trunk_width_m * pt.ppm))
    for s in rng.uniform(0.0, pt.track.length_m, n):
        side = 1.0 if rng.random() < 0.5 else -1.0
        d = float(rng.uniform(*cfg.distance_m))
        height = float(rng.uniform(*cfg.height_m))
        radius = float(rng.uniform(*cfg.crown_radius_m))
        base = pt.on_track(s, side * (pt.half_width(s) + d))
        reach = min(height / math.tan(elev), cfg.max_length_m)
        crown = base + away * reach
        a, b = radius * min(stretch, cfg.max_length_m / max(radius, 1e-3)), radius
        cv2.ellipse(
            mask,
            pt.point(crown),
            (int(a * pt.ppm * 16), int(b * pt.ppm * 16)),
            ang,
            0,
            360,
            255,
            -1,
            cv2.LINE_AA,
            4,
        )
        cv2.line(
            mask,
            pt.point(base),
            pt.point(base + away * max(reach - a, 0.0)),
            255,
            trunk,
            cv2.LINE_AA,
            4,
        )
    depth = float(cfg.depth) * (1.0 - float(lighting.ambient))
    keep = 1.0 - depth * pt.soft(mask, 0.05)
    for c in range(3):
        ground[..., c] = np.clip(ground[..., c] * keep, 0, 255)
