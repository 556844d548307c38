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
    EdgesConfig,
    GravelConfig,
    LeavesConfig,
    PuddlesConfig,
    TreeShadowsConfig,
    TyreTracksConfig,
    WetDryConfig,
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
        self._signed: np.ndarray | None = None

    def signed_distance(self) -> np.ndarray:
        """Each texel's distance (m, float32) to the driving surface's edge: positive inside the
        surface, negative outside (computed once)."""
        if self._signed is None:
            inner, outer = self.track.boundaries()
            surface = self.mask()
            cv2.fillPoly(surface, [self.px(outer)], 255, lineType=cv2.LINE_8, shift=4)
            cv2.fillPoly(surface, [self.px(inner)], 0, lineType=cv2.LINE_8, shift=4)
            d_in = cv2.distanceTransform(surface, cv2.DIST_L2, 5)
            d_out = cv2.distanceTransform(255 - surface, cv2.DIST_L2, 5)
            d_in -= d_out
            d_in *= 1.0 / self.ppm
            self._signed = d_in
        return self._signed

    def noise(self, rng: np.random.Generator, cell_m: float) -> np.ndarray:
        """Zero-mean, roughly unit-std float32 noise over the texture with features about
        ``cell_m`` (a coarse normal grid upsampled bicubically)."""
        h, w = self.shape
        cell = max(cell_m * self.ppm, 1.0)
        grid = rng.standard_normal(
            (max(2, int(np.ceil(h / cell)) + 3), max(2, int(np.ceil(w / cell)) + 3)),
            dtype=np.float32,
        )
        big = cv2.resize(grid, None, fx=cell, fy=cell, interpolation=cv2.INTER_CUBIC)[:h, :w]
        return big * np.float32(1.0 / max(float(big.std()), 1e-6))

    def scatter(
        self, rng: np.random.Generator, n: int, spill_m: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """``n`` world points (n, 2) uniform along the track and across its surface widened by
        ``spill_m`` beyond each edge, and their distance inside the nearer edge (n,)."""
        s = rng.uniform(0.0, self.track.length_m, n)
        half = np.interp(s, self.track.s_m, self.track.width_m) / 2.0
        lat = rng.uniform(-1.0, 1.0, n) * (half + spill_m)
        return self.track.offset_point(s, lat), half - np.abs(lat)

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
    """Bake ``cfg``'s factors into ``ground`` (lit BGR uint8, in place), in a fixed order (edges,
    wet and dry patches, gravel, leaves, tyre tracks, puddles, shadows) so that one factor's draws
    never move another's (each its own stream; the second part's spawned after the first's)."""
    g_tracks, g_puddles, g_shadows = rng.spawn(3)
    g_edges, g_wet_dry, g_gravel, g_leaves = rng.spawn(4)  # (after the above, which stay)
    if cfg.edges.grass_m > 0.0 or cfg.edges.dirt_m > 0.0:
        _edges(ground, pt, cfg.edges, lighting, g_edges)
    if cfg.wet_dry.wet_cover > 0.0 or cfg.wet_dry.dry_cover > 0.0:
        _wet_dry(ground, pt, cfg.wet_dry, lighting, g_wet_dry)
    if cfg.gravel.cover > 0.0 or cfg.gravel.stones_per_m2 > 0.0:
        _gravel(ground, pt, cfg.gravel, lighting, g_gravel)
    if cfg.leaves.per_m2 > 0.0:
        _leaves(ground, pt, cfg.leaves, lighting, g_leaves)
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


# the second part's colours (BGR, before the light's gains), as sim/texture.py's
GRASS_BGR = np.array([46.0, 118.0, 78.0], np.float32)
WEED_BGR = np.array([62.0, 150.0, 160.0], np.float32)  # dry yellow weeds
DIRT_BGR = np.array([72.0, 104.0, 142.0], np.float32)
DUST_BGR = np.array([150.0, 178.0, 196.0], np.float32)  # pale, dry dust
GRAVEL_BGR = np.array([104.0, 110.0, 116.0], np.float32)
LEAF_BGR = np.array(
    [[30.0, 110.0, 190.0], [40.0, 150.0, 200.0], [35.0, 75.0, 130.0], [40.0, 120.0, 110.0]],
    np.float32,
)  # orange, yellow, brown, olive
PIPE_M = 0.12  # bare dirt stays beyond the boundary pipe (0.1 m) and its antialiasing


def _blend(ground: np.ndarray, weight: np.ndarray, bgr: np.ndarray | list[np.ndarray]) -> None:
    """``ground`` (uint8, in place) towards ``bgr`` (a colour, or one float32 field per channel)
    by ``weight`` (float32 in [0, 1])."""
    for c in range(3):
        g = ground[..., c].astype(np.float32)
        target = bgr[c]
        g += weight * (target - g)
        ground[..., c] = np.clip(g, 0, 255)


def _edges(
    ground: np.ndarray,
    pt: GroundPainter,
    cfg: EdgesConfig,
    lighting: Lighting,
    rng: np.random.Generator,
) -> None:
    """Grass and weed tufts from each edge into the surface, bare dirt out into the grass: the
    reaches wander (coarse noise) and the boundary is tufted (fine noise), feathered over a
    tuft's size. Computed on the texels of the band along the edges only."""
    d_all = pt.signed_distance()
    g_reach, g_tuft, g_weed, g_dirt, g_shade = rng.spawn(5)
    noises = [
        pt.noise(g, cell).reshape(-1)
        for g, cell in (
            (g_reach, cfg.wander_length_m),
            (g_tuft, cfg.tuft_m),
            (g_weed, 3.0 * cfg.tuft_m),
            (g_dirt, cfg.wander_length_m),
            (g_shade, 0.5 * cfg.tuft_m),
        )
    ]
    span = 1.0 + 2.0 * cfg.wander  # the reaches' largest multiple of their mean (+ a tuft)
    grass_max, dirt_max = cfg.grass_m * span + cfg.tuft_m, cfg.dirt_m * span + cfg.tuft_m
    flat = d_all.reshape(-1)
    band = np.flatnonzero((flat < grass_max) & (flat > -(PIPE_M + dirt_max)))
    d = flat[band]
    reach, tuft, weed, far, shade = (n[band] for n in noises)
    px = ground.reshape(-1, 3)
    texels = px[band].astype(np.float32)  # (N, 3)
    gain = lighting.channel_gain
    feather = max(float(cfg.tuft_m), 0.5 / pt.ppm)
    if cfg.grass_m > 0.0:
        # inside the surface: grass where d < grass_m (1 + wander n) + tuft_m n_tuft
        r = np.maximum(cfg.grass_m * (1.0 + cfg.wander * reach), 0.0) + cfg.tuft_m * tuft
        w = np.clip((r - d) / feather, 0.0, 1.0)
        w *= np.clip(0.6 + 0.5 * tuft, 0.0, 1.0)  # clumps: the gaps between tufts show dirt
        w[d < -PIPE_M] = 0.0  # the grass beyond the pipes is the texture's own
        y = np.clip(0.5 + 2.0 * (weed - 1.0), 0.0, 1.0) * min(1.0, 2.0 * cfg.weeds)
        y *= float(cfg.weeds > 0.0)
        colour = (GRASS_BGR + y[:, None] * (WEED_BGR - GRASS_BGR)) * gain
        colour *= (1.0 + 0.18 * shade)[:, None]
        texels += w[:, None] * (colour - texels)
    if cfg.dirt_m > 0.0:
        r = np.maximum(cfg.dirt_m * (1.0 + cfg.wander * far), 0.0) + cfg.tuft_m * tuft
        out = -d - PIPE_M  # beyond the pipe
        w = np.clip((r - out) / feather, 0.0, 1.0) * np.clip(out / feather, 0.0, 1.0)
        texels += w[:, None] * (DIRT_BGR * gain - texels)
    px[band] = np.clip(texels, 0, 255)


def _wet_dry(
    ground: np.ndarray,
    pt: GroundPainter,
    cfg: WetDryConfig,
    lighting: Lighting,
    rng: np.random.Generator,
) -> None:
    """Thresholded low-frequency noise on a coarse grid (0.1 m), upsampled: its top
    ``wet_cover`` darkened as wet soil, its bottom ``dry_cover`` paled as dust, on the surface
    (feathered 0.2 m past its edges)."""
    h, w = pt.shape
    cell = 0.1 * pt.ppm
    gh, gw = int(np.ceil(h / cell)) + 2, int(np.ceil(w / cell)) + 2
    cells = max(1.0, cfg.scale_m / 0.1)  # grid cells per noise feature
    coarse = rng.standard_normal(
        (max(2, int(np.ceil(gh / cells)) + 3), max(2, int(np.ceil(gw / cells)) + 3)),
        dtype=np.float32,
    )
    n = cv2.resize(coarse, None, fx=cells, fy=cells, interpolation=cv2.INTER_CUBIC)[:gh, :gw]
    edge = 0.15 * float(n.std())
    wet = np.zeros_like(n)
    dry = np.zeros_like(n)
    if cfg.wet_cover > 0.0:
        q = float(np.quantile(n, 1.0 - cfg.wet_cover))
        wet = np.clip(0.5 + (n - q) / (2.0 * edge), 0.0, 1.0)
    if cfg.dry_cover > 0.0:
        q = float(np.quantile(n, cfg.dry_cover))
        dry = np.clip(0.5 + (q - n) / (2.0 * edge), 0.0, 1.0)
    M = np.array([[1.0 / cell, 0.0, 0.0], [0.0, 1.0 / cell, 0.0]])
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP

    def up(grid: np.ndarray) -> np.ndarray:
        return cv2.warpAffine(grid, M, (w, h), flags=flags, borderMode=cv2.BORDER_REPLICATE)

    on = np.clip(0.5 + pt.signed_distance() / 0.4, 0.0, 1.0)  # the surface, 0.2 m feathered
    gain = lighting.channel_gain
    for c, k in enumerate((0.9, 1.0, 1.15)):  # wet soil: darker, the red most
        ch = ground[..., c].astype(np.float32)
        if cfg.wet_cover > 0.0:
            ch *= 1.0 - (k * cfg.wet_darken) * (up(wet) * on)
        if cfg.dry_cover > 0.0:
            ch += (cfg.dry_lighten * up(dry) * on) * (DUST_BGR[c] * gain[c] - ch)
        ground[..., c] = np.clip(ch, 0, 255)


def _gravel(
    ground: np.ndarray,
    pt: GroundPainter,
    cfg: GravelConfig,
    lighting: Lighting,
    rng: np.random.Generator,
) -> None:
    """Gravel: patches (thresholded noise, share ``cover`` of the surface) of grey grit, a
    speckle of texels; stones: grey ellipses lit on top, their shadow offset away from the sun."""
    g_patch, g_grit, g_stones = rng.spawn(3)
    gain = lighting.channel_gain
    d = pt.signed_distance()
    if cfg.cover > 0.0:
        n = pt.noise(g_patch, cfg.patch_m)
        inside = d > 0.0
        q = float(np.quantile(n[inside], 1.0 - cfg.cover))
        w = np.clip(0.5 + (n - q) / 0.3, 0.0, 1.0) * np.clip(d / 0.1 + 0.5, 0.0, 1.0)
        grit = g_grit.random(pt.shape, dtype=np.float32)
        w *= np.where(grit < 0.55, 0.7, 0.0).astype(np.float32)  # grains, dirt between them
        bright = 0.55 + 0.6 * grit / 0.55
        _blend(ground, w, [bright * (GRAVEL_BGR[c] * gain[c]) for c in range(3)])
    area_m2 = float(pt.track.length_m * np.mean(pt.track.width_m) + 0.6 * pt.track.length_m)
    n_stones = int(round(cfg.stones_per_m2 * area_m2))
    if n_stones == 0:
        return
    xy, _ = pt.scatter(g_stones, n_stones, 0.3)
    size = g_stones.uniform(*cfg.stone_size_m, n_stones)
    aspect = g_stones.uniform(0.5, 0.9, n_stones)
    ang = g_stones.uniform(0.0, 180.0, n_stones)
    tone = g_stones.uniform(0.55, 1.1, n_stones)
    elev = max(float(lighting.sun_elevation_rad), math.radians(5.0))
    away = -np.array([math.cos(lighting.sun_azimuth_rad), math.sin(lighting.sun_azimuth_rad)])
    keep = 1.0 - 0.7 * (1.0 - float(lighting.ambient))  # a stone's shadow
    for k in range(n_stones):
        a = 0.5 * size[k] * pt.ppm * 16.0
        axes = (max(int(a), 8), max(int(a * aspect[k]), 8))
        reach = min(0.5 * size[k] * aspect[k] / math.tan(elev), 2.0 * size[k])
        sh = pt.point(xy[k] + away * reach)
        x, y = sh[0] >> 4, sh[1] >> 4
        if not (0 <= x < pt.shape[1] and 0 <= y < pt.shape[0]):
            continue
        under = ground[y, x].astype(np.float32) * keep
        cv2.ellipse(ground, sh, axes, ang[k], 0, 360, under.tolist(), -1, cv2.LINE_AA, 4)
        colour = np.clip(GRAVEL_BGR * gain * tone[k], 0, 255)
        cv2.ellipse(
            ground, pt.point(xy[k]), axes, ang[k], 0, 360, colour.tolist(), -1, cv2.LINE_AA, 4
        )


def _leaves(
    ground: np.ndarray,
    pt: GroundPainter,
    cfg: LeavesConfig,
    lighting: Lighting,
    rng: np.random.Generator,
) -> None:
    """Leaves scattered over the surface and ``spill_m`` beyond its edges, kept with a
    probability that rises linearly from the middle (1 / edge_gain) to the edges (1)."""
    g = rng
    width = float(np.mean(pt.track.width_m))
    area_m2 = pt.track.length_m * (width + 2.0 * cfg.spill_m)
    n = int(round(cfg.per_m2 * cfg.edge_gain * area_m2))
    if n == 0:
        return
    xy, inside_m = pt.scatter(g, n, cfg.spill_m)
    size = g.uniform(*cfg.size_m, n)
    aspect = g.uniform(0.35, 0.6, n)
    ang = g.uniform(0.0, 180.0, n)
    kind = g.integers(0, len(LEAF_BGR), n)
    tone = g.uniform(0.75, 1.15, n)
    keep = g.random(n)
    depth = np.clip(inside_m / (width / 2.0), 0.0, 1.0)  # 0 at the edges, 1 in the middle
    p_keep = 1.0 - depth * (1.0 - 1.0 / cfg.edge_gain)
    gain = lighting.channel_gain
    for k in np.flatnonzero(keep < p_keep):
        a = 0.5 * size[k] * pt.ppm * 16.0
        axes = (max(int(a), 8), max(int(a * aspect[k]), 8))
        colour = np.clip(LEAF_BGR[kind[k]] * gain * tone[k], 0, 255)
        cv2.ellipse(
            ground, pt.point(xy[k]), axes, ang[k], 0, 360, colour.tolist(), -1, cv2.LINE_AA, 4
        )
