"""Procedural textures of the simulated world: the top-down ground map and the sky panorama.

Ground: a BGR image of the world plane over the track's bounding box plus a grass margin, at
``ppm`` pixels per metre, with texel (u, v) centred at world x = x0_m + u / ppm, y = y1_m - v / ppm
(ENU, rows grow southwards). Dirt on the 3 m driving surface (fractal colour noise, pebbles, faint
tyre tracks), grass outside with its own noise and a ragged dirt edge, and the black boundary pipes
(0.1 m bands just outside each edge, with a grey highlight along the top). A Gaussian pyramid of it
lets the camera sample far ground without aliasing.

Sky: a cylindrical panorama (column = world azimuth, row = elevation) with a colour gradient,
clouds and a tree line on the horizon, so the view turns with the car.

The run's :class:`~twopoint.sim.lighting.Lighting` is baked into both. With ``cloud_shadows`` (the
field world's ``camera.cloud_shadows``) the ground also carries the shadows of the clouds: a smooth
seeded pattern (features of ``CLOUD_SHADOW_SCALE_M``, soft edges of about a metre) covering the
ground in the proportion of the run's ``cloud_cover``, darkening the direct sun's share
(``1 - ambient``) of the light by ``cloud_shadows``. Baked into the texture, it costs no frame time.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from twopoint.sim.appearance import AppearanceConfig, any_factor
from twopoint.sim.ground_factors import GroundPainter, paint
from twopoint.sim.lighting import Lighting
from twopoint.track import Track

PIPE_WIDTH_M = 0.10
DIRT_BGR = np.array([72.0, 104.0, 142.0], dtype=np.float32)
GRASS_BGR = np.array([46.0, 118.0, 78.0], dtype=np.float32)
DRY_GRASS_BGR = np.array([70.0, 140.0, 138.0], dtype=np.float32)
PIPE_BGR = (22, 22, 24)
PIPE_HIGHLIGHT_BGR = (72, 72, 78)
TREE_BGR = np.array([38.0, 62.0, 40.0], dtype=np.float32)
CLOUD_SHADOW_SCALE_M = 10.0  # size of the cloud shadows' features on the ground
CLOUD_SHADOW_CELL_M = 0.25  # resolution of the shadow map (upsampled to the texture)
CLOUD_SHADOW_EDGE = 0.25  # soft edge, in units of the pattern's std (about a metre)


def _row_strips(h: int, w: int, texels: int = 1 << 17) -> list[slice]:
    """Row slices of an (h, w) image of about ``texels`` texels each (a strip's float32 fields
    stay in the cache)."""
    rows = max(1, texels // max(w, 1))
    return [slice(r, min(r + rows, h)) for r in range(0, h, rows)]


def _cloud_shadow_grid(
    rng: np.random.Generator, shape: tuple[int, int], ppm: float, cover: float
) -> tuple[np.ndarray, float]:
    """The shadow weight on a coarse grid (``CLOUD_SHADOW_CELL_M`` cells) and its cell in texels."""
    h, w = shape
    cell_px = CLOUD_SHADOW_CELL_M * ppm
    gh, gw = max(2, int(np.ceil(h / cell_px)) + 1), max(2, int(np.ceil(w / cell_px)) + 1)
    n = fractal_noise(rng, (gh, gw), CLOUD_SHADOW_SCALE_M / CLOUD_SHADOW_CELL_M, 3)
    n = (n - n.mean()) / max(float(n.std()), 1e-6)
    cover = float(np.clip(cover, 0.0, 1.0))
    if cover <= 0.0:
        return np.zeros((gh, gw), np.float32), cell_px
    q = float(np.quantile(n, 1.0 - cover))  # the shaded share of the map is ``cover``
    weight = np.clip(0.5 + (n - q) / (2.0 * CLOUD_SHADOW_EDGE), 0.0, 1.0)
    return (weight * weight * (3.0 - 2.0 * weight)).astype(np.float32), cell_px  # smoothstep


def _upsample(
    grid: np.ndarray, cell_px: float, shape: tuple[int, int], out: np.ndarray | None = None
) -> np.ndarray:
    """``grid`` (cell ``cell_px`` texels) bilinearly at every texel of ``shape`` (into ``out``)."""
    h, w = shape
    M = np.array([[1.0 / cell_px, 0.0, 0.0], [0.0, 1.0 / cell_px, 0.0]])  # texel -> grid
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    return cv2.warpAffine(grid, M, (w, h), dst=out, flags=flags, borderMode=cv2.BORDER_REPLICATE)


def cloud_shadow_map(
    rng: np.random.Generator, shape: tuple[int, int], ppm: float, cover: float
) -> np.ndarray:
    """Cloud-shadow weight in [0, 1] (1: fully shaded) of a ground texture of ``shape`` texels at
    ``ppm``: thresholded low-frequency noise whose shaded share is about ``cover``."""
    grid, cell_px = _cloud_shadow_grid(rng, shape, ppm, cover)
    return _upsample(grid, cell_px, shape)


def fractal_noise(
    rng: np.random.Generator, shape: tuple[int, int], cell_px: float, octaves: int = 4
) -> np.ndarray:
    """Zero-mean, roughly unit float32 value noise of ``shape`` with features ~``cell_px`` pixels.

    The octaves (cell sizes cell_px, cell_px / 2, ...) are summed on the finest octave's grid and
    the sum is upsampled once (bicubic), which keeps large textures cheap.
    """
    h, w = shape
    return cv2.resize(_fractal_grid(rng, shape, cell_px, octaves), (w, h), interpolation=_CUBIC)


_CUBIC = cv2.INTER_CUBIC


def _fractal_grid(
    rng: np.random.Generator, shape: tuple[int, int], cell_px: float, octaves: int
) -> np.ndarray:
    """:func:`fractal_noise` on its finest octave's grid, before the upsampling to ``shape``."""
    h, w = shape
    fine = max(float(cell_px) / 2.0 ** (octaves - 1), 1.0)
    gh, gw = int(np.ceil(h / fine)) + 1, int(np.ceil(w / fine)) + 1
    acc = np.zeros((gh, gw), np.float32)
    total = 0.0
    for k in range(octaves):
        cell = max(float(cell_px) / 2.0**k, 1.0)
        amp = 0.5**k
        grid = rng.standard_normal(
            (max(2, int(np.ceil(h / cell)) + 1), max(2, int(np.ceil(w / cell)) + 1)),
            dtype=np.float32,
        )
        acc += amp * cv2.resize(grid, (gw, gh), interpolation=cv2.INTER_CUBIC)
        total += amp
    acc *= 1.0 / total
    return acc


def fractal_noise_wrap_x(
    rng: np.random.Generator, shape: tuple[int, int], cell_px: float, octaves: int = 4
) -> np.ndarray:
    """:func:`fractal_noise` made periodic in x (columns): the first columns cross-fade into the
    continuation past the last one, so column 0 follows column w - 1 without a seam."""
    h, w = shape
    overlap = int(min(w // 3, max(4.0, 2.0 * cell_px)))
    n = fractal_noise(rng, (h, w + overlap), cell_px, octaves)
    t = (np.arange(overlap, dtype=np.float32) / overlap)[None, :]
    out = n[:, :w].copy()
    out[:, :overlap] = t * n[:, :overlap] + (1.0 - t) * n[:, w : w + overlap]
    return out


@dataclass(frozen=True)
class GroundTexture:
    """Top-down ground texture pyramid; level L has ppm / 2**L pixels per metre."""

    levels: list[np.ndarray]  # BGR uint8, level 0 first
    x0_m: float  # world x of texel column 0 (level 0)
    y1_m: float  # world y of texel row 0 (level 0)
    ppm: float  # level-0 pixels per metre
    far_bgr: tuple[float, float, float]  # colour of the ground beyond the texture (grass mean)

    def texture_T_world(self, level: int = 0) -> np.ndarray:
        """3x3 homogeneous map from world (x_m, y_m, 1) to texel (u, v, 1) of ``level``."""
        s = self.ppm / 2.0**level
        return np.array([[s, 0.0, -s * self.x0_m], [0.0, -s, s * self.y1_m], [0.0, 0.0, 1.0]])


def build_ground_texture(
    track: Track,
    lighting: Lighting,
    seed: int,
    ppm: float = 50.0,
    margin_m: float = 12.0,
    max_levels: int = 8,
    cloud_shadows: float = 0.0,
    shadow_rng: np.random.Generator | None = None,
    appearance: AppearanceConfig | None = None,
    appearance_rng: np.random.Generator | None = None,
) -> GroundTexture:
    """Render the ground of ``track`` (dirt, grass, pipes) under ``lighting``; deterministic in seed.

    ``cloud_shadows`` > 0: the clouds' shadows (module docstring), their pattern drawn from
    ``shadow_rng`` (required then); 0 leaves the texture exactly as without them. ``appearance``:
    the family's factors (sim/appearance.py) drawn from ``appearance_rng``, baked under the clouds'
    shadows; with every factor off the texture is exactly as without it."""
    rng = np.random.default_rng(seed)
    inner, outer = track.boundaries()
    lo = outer.min(axis=0) - margin_m
    hi = outer.max(axis=0) + margin_m
    w = int(np.ceil((hi[0] - lo[0]) * ppm)) + 1
    h = int(np.ceil((hi[1] - lo[1]) * ppm)) + 1
    x0, y1 = float(lo[0]), float(hi[1])

    painter = GroundPainter(track, x0, y1, ppm, (h, w))
    to_px = painter.px  # world (N, 2) -> texel coordinates with 4 fractional bits for cv2

    # driving surface mask: inside the outer boundary and outside the inner one (CCW track)
    surface = np.zeros((h, w), np.uint8)
    cv2.fillPoly(surface, [to_px(outer)], 255, lineType=cv2.LINE_8, shift=4)
    cv2.fillPoly(surface, [to_px(inner)], 0, lineType=cv2.LINE_8, shift=4)

    # per-texel fields (2-D float32). All random draws first, in their order (the fields' coarse
    # grids, the grain, the pebbles); then the fields at full resolution, in as few full-size
    # buffers as their lifetimes allow, composed row strip by row strip (in cache) with the
    # same float32 operations as the expressions in the comments: byte-identical to composing
    # whole fields, in about half the memory
    g_blotch = _fractal_grid(rng, (h, w), 2.5 * ppm, 3)
    g_mottle = _fractal_grid(rng, (h, w), 0.25 * ppm, 3)
    grain = rng.standard_normal((h, w), dtype=np.float32)
    strips = _row_strips(h, w)
    draw = np.empty((strips[0].stop, w), np.float32)
    pebble_idx = []  # texels with a pebble (rng.random < 0.012), drawn strip by strip
    for rows in strips:
        n = rows.stop - rows.start
        rng.random((n, w), dtype=np.float32, out=draw[:n])
        pebble_idx.append(np.flatnonzero(draw[:n] < 0.012) + rows.start * w)
    pebbles = np.concatenate(pebble_idx)
    pebble_gain = rng.uniform(0.65, 1.35, len(pebbles)).astype(np.float32)
    g_patch = _fractal_grid(rng, (h, w), 3.0 * ppm, 3)
    g_tuft = _fractal_grid(rng, (h, w), 0.08 * ppm, 2)
    g_edge = _fractal_grid(rng, (h, w), 0.4 * ppm, 2)

    def full(grid: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        return cv2.resize(grid, (w, h), dst=out, interpolation=_CUBIC)

    t1, t2 = np.empty_like(draw), np.empty_like(draw)  # strip temporaries
    # ragged dirt edge outside the pipes: grass starts 0.1-0.6 m beyond the surface edge;
    # alpha = clip((dist - edge) / 0.12, 0, 1), edge = 0.1 + clip(0.25 (1 + n), 0, 0.5)
    alpha = full(g_edge)
    dist = cv2.distanceTransform(255 - surface, cv2.DIST_L2, 5)
    for rows in strips:
        e, d = alpha[rows], dist[rows]
        e += 1.0
        e *= 0.25
        np.clip(e, 0.0, 0.5, out=e)
        e += 0.1
        d /= ppm
        np.subtract(d, e, out=e)
        e /= 0.12
        np.clip(e, 0.0, 1.0, out=e)
    blotch = full(g_blotch, dist)  # (dist's buffer)
    # shade = 1.0 + 0.10 blotch + 0.06 mottle + 0.035 grain (mottle's buffer), pebbles
    shade = full(g_mottle)
    for rows in strips:
        n = rows.stop - rows.start
        m, tmp, sh = shade[rows], t1[:n], t2[:n]
        np.multiply(blotch[rows], 0.10, out=sh)
        sh += 1.0
        np.multiply(m, 0.06, out=tmp)
        sh += tmp
        sh += np.multiply(grain[rows], 0.035, out=tmp)
        m[:] = sh
    shade.reshape(-1)[pebbles] *= pebble_gain
    tuft = full(g_tuft)  # 1 + 0.14 n + 0.06 grain
    for rows in strips:
        n = rows.stop - rows.start
        tf = tuft[rows]
        tf *= 0.14
        tf += 1.0
        tf += np.multiply(grain[rows], 0.06, out=t1[:n])
    patch = full(g_patch, grain)  # clip(0.5 + 0.9 n, 0, 1) (grain's buffer)
    del grain
    ground_u8 = np.empty((h, w, 3), np.uint8)
    chans = [np.empty(draw.shape, np.uint8) for _ in range(3)]
    for rows in strips:
        n = rows.stop - rows.start
        pa, tmp, dirt = patch[rows], t1[:n], t2[:n]
        pa *= 0.9
        pa += 0.5
        np.clip(pa, 0.0, 1.0, out=pa)
        sh, bl, tf, al = shade[rows], blotch[rows], tuft[rows], alpha[rows]
        # per channel: dirt = D * shade + redder * blotch, grass = (G + patch * (Y - G)) * tuft,
        # ground = dirt + alpha * (grass - dirt)
        for c, redder in enumerate((-6.0, 0.0, 6.0)):
            np.multiply(sh, DIRT_BGR[c], out=dirt)
            np.add(dirt, np.multiply(bl, redder, out=tmp), out=dirt)  # clay: redder or greyer
            np.multiply(pa, DRY_GRASS_BGR[c] - GRASS_BGR[c], out=tmp)
            np.add(tmp, GRASS_BGR[c], out=tmp)
            np.multiply(tmp, tf, out=tmp)  # grass
            np.subtract(tmp, dirt, out=tmp)
            np.multiply(tmp, al, out=tmp)
            np.add(dirt, tmp, out=dirt)  # ground
            np.clip(dirt, 0.0, 255.0, out=dirt)
            chans[c][:n] = dirt  # (truncated to uint8, as astype)
        cv2.merge([ch[:n] for ch in chans], dst=ground_u8[rows])
    del alpha, blotch, shade, tuft, patch, t1, t2, draw

    # faint tyre tracks along the surface: a few wandering lines
    s = np.arange(0.0, track.length_m, 0.1)
    tracks = ground_u8.copy()
    for _ in range(4):
        base = rng.uniform(-0.6, 0.6)
        wander = 0.25 * fractal_noise(rng, (1, len(s)), 80.0, 2)[0]
        xy = track.offset_point(s, base + wander)
        cv2.polylines(
            tracks, [to_px(xy)], True, (40, 58, 80), max(1, round(0.1 * ppm)), cv2.LINE_AA, 4
        )
    cv2.addWeighted(ground_u8, 0.8, tracks, 0.2, 0.0, dst=ground_u8)

    # boundary pipes: centred PIPE_WIDTH_M / 2 outside each edge
    thick = max(1, round(PIPE_WIDTH_M * ppm))
    half_w = track.width_m / 2.0 + PIPE_WIDTH_M / 2.0
    for sign in (1.0, -1.0):
        xy = track.offset_point(track.s_m, sign * half_w)
        cv2.polylines(ground_u8, [to_px(xy)], True, PIPE_BGR, thick, cv2.LINE_AA, 4)
        cv2.polylines(ground_u8, [to_px(xy)], True, PIPE_HIGHLIGHT_BGR, 1, cv2.LINE_AA, 4)

    # the light's channel gains: cv2.multiply by them tabulated for the 256 values of each
    # channel and applied as a lookup table (the same bytes, a fifth of the time)
    gains = tuple(float(g) for g in lighting.channel_gain) + (0.0,)
    values = np.repeat(np.arange(256, dtype=np.uint8).reshape(256, 1, 1), 3, axis=2)
    level0 = cv2.LUT(ground_u8, cv2.multiply(values, gains, dtype=cv2.CV_8U), dst=ground_u8)
    if any_factor(appearance):
        if appearance_rng is None:
            raise ValueError("build_ground_texture: appearance needs an appearance_rng")
        paint(level0, painter, lighting, appearance, appearance_rng)
    if cloud_shadows > 0.0:
        if shadow_rng is None:
            raise ValueError("build_ground_texture: cloud_shadows needs a shadow_rng")
        grid, cell_px = _cloud_shadow_grid(shadow_rng, (h, w), ppm, lighting.cloud_cover)
        depth = float(np.clip(cloud_shadows, 0.0, 1.0)) * (1.0 - lighting.ambient)
        keep = cv2.convertScaleAbs(grid, alpha=-255.0 * depth, beta=255.0)  # 255 (1 - d w)
        keep3 = _upsample(cv2.merge([keep, keep, keep]), cell_px, (h, w), tracks)  # (coarse, up)
        cv2.multiply(level0, keep3, dst=level0, scale=1.0 / 255.0)
    del tracks
    levels = [level0]
    while len(levels) < max_levels and min(levels[-1].shape[:2]) >= 32:
        levels.append(cv2.pyrDown(levels[-1]))
    # the grass margin's mean colour (exact integer sums: as numpy's mean of those texels)
    margin_px = max(1, int(0.5 * margin_m * ppm))
    sums = np.add(cv2.sumElems(level0[:margin_px]), cv2.sumElems(level0[-margin_px:]))
    count = (min(margin_px, h) + min(margin_px, h)) * w
    far = sums[:3] / count
    return GroundTexture(levels, x0, y1, float(ppm), tuple(float(c) for c in far))


@dataclass(frozen=True)
class SkyPanorama:
    """Cylindrical sky: column c at azimuth (c - pad) / px_per_rad, row r at elevation
    elev_top_rad - r / px_per_rad; ``pad`` columns of wrap-around on both sides."""

    image: np.ndarray  # BGR uint8
    px_per_rad: float
    elev_top_rad: float
    pad: int


def build_sky_panorama(
    lighting: Lighting,
    seed: int,
    px_per_rad: float,
    elev_top_rad: float,
    elev_bottom_rad: float,
    pad_rad: float,
) -> SkyPanorama:
    """Sky gradient, clouds and a tree line under ``lighting``, covering the given elevations."""
    rng = np.random.default_rng(seed + 7919)
    width = int(np.ceil(2.0 * np.pi * px_per_rad))
    height = int(np.ceil((elev_top_rad - elev_bottom_rad) * px_per_rad)) + 2
    elev = elev_top_rad - np.arange(height, dtype=np.float32) / px_per_rad
    t = np.clip(elev / np.deg2rad(35.0), 0.0, 1.0) ** 0.6  # 0 at the horizon, 1 high up
    zen = np.asarray(lighting.sky_zenith_bgr, np.float32)
    hor = np.asarray(lighting.sky_horizon_bgr, np.float32)
    column = (1.0 - t)[:, None] * hor + t[:, None] * zen  # (height, 3)
    sky = np.repeat(column[:, None, :], width, axis=1)

    # clouds: thresholded fractal noise; more of the sky passes the threshold as the cover grows
    n = fractal_noise_wrap_x(rng, (height, width), 0.12 * px_per_rad, 4)
    thresh = 0.6 - 1.2 * lighting.cloud_cover
    fade = min(1.0, lighting.cloud_cover / 0.15)  # no clouds at all at zero cover
    cov = (fade * np.clip((n - thresh) / 0.5, 0.0, 1.0))[..., None]
    cloud = np.full(3, 236.0, np.float32) - 25.0 * np.clip(n, 0.0, 2.0)[..., None]
    sky = (1.0 - 0.85 * cov) * sky + 0.85 * cov * cloud

    # tree line: height profile over azimuth, dark mottled green below it
    prof = (
        np.deg2rad(2.2)
        + np.deg2rad(1.8) * fractal_noise_wrap_x(rng, (1, width), 0.05 * px_per_rad, 4)[0]
    )
    prof += np.deg2rad(0.6) * fractal_noise_wrap_x(rng, (1, width), 0.006 * px_per_rad, 2)[0]
    prof = np.maximum(prof, np.deg2rad(0.3))
    leaf = fractal_noise_wrap_x(rng, (height, width), 0.01 * px_per_rad, 3)
    trees = TREE_BGR * (1.0 + 0.25 * leaf)[..., None]
    inside = np.clip((prof[None, :] - elev[:, None]) * px_per_rad + 0.5, 0.0, 1.0)[..., None]
    sky = (1.0 - inside) * sky + inside * trees
    gain = lighting.channel_gain
    img = np.clip(sky * gain, 0.0, 255.0).astype(np.uint8)
    pad = int(np.ceil(pad_rad * px_per_rad)) + 2
    img = np.concatenate([img[:, -pad:], img, img[:, :pad]], axis=1)
    return SkyPanorama(np.ascontiguousarray(img), float(px_per_rad), float(elev_top_rad), pad)
