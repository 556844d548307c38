"""How the track looks beyond its clean dirt: worn tyre tracks, puddles, the shadows of trees,
ragged grassy edges, gravel, leaves, wet and dry patches, overcast, lens dirt, glare, a rolling
shutter, dust behind the other cars.

The settings of each factor and of a family. The ground factors are baked into the ground
texture (``sim/ground_factors.py``, called by ``sim/texture.py``) after the run's light, so they
cost no frame time; overcast moves the run's light (:func:`apply_to_lighting`); the frame factors
(lens dirt, glare, rolling shutter, dust) are applied to the finished frame by the camera
(``sim/frame_factors.py``). Each is drawn from its own generator (``CameraSensor``'s last
streams, the newer spawned after the older): with every factor off the texture and the frame
are byte for byte as without them.
A named set of factors is a *family* (``configs/appearance/<family>.yaml``, ``appearance=<family>``
on ``simulate`` and ``drive``); the held-out families' names begin with ``heldout_``
(docs/appearance.md).

Frames: positions are world ENU metres; lateral offsets are from the track's centerline, left
positive (``Track.offset_point``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from twopoint.errors import TwopointError
from twopoint.sim.distractors import DistractorsConfig
from twopoint.sim.distractors import check as check_distractors
from twopoint.sim.lighting import Lighting


@dataclass
class TyreTracksConfig:
    """The line the cars wore in: two darker, wetter bands per pass (a car's left and right
    wheels), along a lateral offset that wanders, so they are not parallel to the centerline
    everywhere."""

    strength: float = 0.0  # darkening at a band's middle (0: none; 0.3: deep wet ruts)
    offset_m: float = 0.0  # mean lateral offset of the worn line from the centerline
    wander_m: float = 0.25  # how far (std) the line strays from that offset
    wander_length_m: float = 25.0  # along-track length of those strays
    wheel_track_m: float = 0.9  # between a pass's left and right bands
    width_m: float = 0.18  # one band
    passes: int = 3  # worn lines side by side (each with its own wander)


@dataclass
class PuddlesConfig:
    """Standing water on the driving surface: a dark muddy rim, the sky mirrored in the middle."""

    per_100m: float = 0.0  # puddles per 100 m of track
    radius_m: list[float] = field(default_factory=lambda: [0.25, 0.7])  # [lo, hi] semi-axis
    reflect: float = 0.6  # share of the sky's colour in a puddle's middle


@dataclass
class TreeShadowsConfig:
    """Hard shadows of trees and poles standing beside the track (the objects themselves are
    outside the rendered scene): the crown as an ellipse and the trunk as a band, cast away from
    the run's sun by their height over the tangent of its elevation."""

    per_100m: float = 0.0  # trees beside the track per 100 m (both sides)
    height_m: list[float] = field(default_factory=lambda: [3.0, 8.0])  # crown centre above ground
    crown_radius_m: list[float] = field(default_factory=lambda: [0.8, 2.0])
    distance_m: list[float] = field(default_factory=lambda: [0.5, 5.0])  # trunk beyond the edge
    trunk_width_m: float = 0.25
    depth: float = 0.9  # share of the direct sun a shadow blocks
    max_length_m: float = 30.0  # a shadow's reach at the lowest suns


@dataclass
class EdgesConfig:
    """Edges that are not crisp: grass and weed tufts reaching into the driving surface from each
    edge, bare dirt reaching out into the grass, both along a ragged boundary that wanders."""

    grass_m: float = 0.0  # mean reach of the grass into the surface (0 and dirt_m 0: off)
    dirt_m: float = 0.0  # mean reach of bare dirt beyond the pipes into the grass
    wander: float = 0.8  # the reaches' relative std along the edge
    wander_length_m: float = 2.0  # size of the boundary's bays and spurs
    tuft_m: float = 0.05  # size of a tuft
    weeds: float = 0.3  # share of the tufts that are dry, yellow weeds


@dataclass
class GravelConfig:
    """Loose gravel (patches of grey grit on the driving surface) and stones (small grey
    ellipses, each with its shadow away from the run's sun)."""

    cover: float = 0.0  # share of the surface under loose gravel
    patch_m: float = 1.5  # size of the gravel patches
    stones_per_m2: float = 0.0  # stones on the surface (and 0.3 m beyond each edge)
    stone_size_m: list[float] = field(default_factory=lambda: [0.02, 0.07])  # [lo, hi] length


@dataclass
class LeavesConfig:
    """Fallen leaves (small ellipses in autumn colours), on the surface and the grass beside it,
    more of them towards the edges."""

    per_m2: float = 0.0  # leaves per m^2 at the surface's middle (0: none)
    edge_gain: float = 3.0  # how many times more at the edges than at the middle
    size_m: list[float] = field(default_factory=lambda: [0.02, 0.06])  # [lo, hi] length
    spill_m: float = 1.0  # how far beyond each edge they lie


@dataclass
class WetDryConfig:
    """Wet patches (darker, the red most, as wet soil) and dry, dusty patches (paler) on the
    driving surface: seeded low-frequency noise, thresholded to the shares asked for."""

    wet_cover: float = 0.0  # share of the surface wet (0: none)
    dry_cover: float = 0.0  # share of the surface dry and dusty (0: none)
    scale_m: float = 4.0  # size of the patches
    wet_darken: float = 0.3  # green's loss at a wet patch's middle
    dry_lighten: float = 0.3  # blend towards pale dust at a dry patch's middle


@dataclass
class LensDirtConfig:
    """Dirt and drops on the lens: blobs fixed in the image for a run (after the lens's
    distortion), each blurring what lies behind it and darkening it (dirt) or barely (drops)."""

    blobs: int = 0  # blobs on the lens (0: none)
    radius_px: list[float] = field(default_factory=lambda: [10.0, 35.0])  # at 640 px wide
    darken: list[float] = field(default_factory=lambda: [0.05, 0.5])  # [lo, hi] per blob
    blur_px: float = 4.0  # std of the blur behind a blob, at 640 px wide


@dataclass
class GlareConfig:
    """Lens glare of a low sun: a bloom about the sun's image and a veil over the frame when the
    run's sun is within ``within_deg`` of the optical axis (none under full overcast)."""

    strength: float = 0.0  # bloom's peak gain (digital numbers / 255) with the sun dead ahead
    within_deg: float = 40.0
    radius_px: float = 110.0  # the bloom's std, at 640 px wide
    veil: float = 0.25  # the veil's share of the strength


@dataclass
class RollingShutterConfig:
    """Rows read out one after another: a horizontal shear of the frame by the yaw rate times
    each row's delay from the middle row."""

    readout_s: float = 0.0  # top to bottom row (0: a global shutter)


@dataclass
class DustConfig:
    """Dust kicked up behind the other cars: a translucent, soft, brownish cloud trailing each
    car's rear, denser the faster it goes (the car's pose: the one the renderer draws it at; its
    speed: that between consecutive frames)."""

    opacity: float = 0.0  # the cloud's peak opacity at full speed (0: none)
    from_mps: float = 1.5  # no dust below this speed
    full_mps: float = 4.0  # full opacity from this speed (the scenarios drive 3-4 m/s)
    length_m: float = 1.5  # the trail behind the car's rear
    puffs: int = 6  # soft Gaussian puffs along the trail, jittered per frame


@dataclass
class AppearanceConfig:
    """The run's appearance family (``family`` names it in the run's truth); every factor off by
    default. ``sun_elevation_deg`` [lo, hi] replaces the drawn sun height (low sun: long
    shadows); empty keeps the draw of ``Lighting.random``."""

    family: str = "clean"
    tyre_tracks: TyreTracksConfig = field(default_factory=TyreTracksConfig)
    puddles: PuddlesConfig = field(default_factory=PuddlesConfig)
    tree_shadows: TreeShadowsConfig = field(default_factory=TreeShadowsConfig)
    sun_elevation_deg: list[float] = field(default_factory=list)
    # (issue 20, second part) ground: edges, gravel, leaves, wet/dry; light: overcast (0..1);
    # the frame, after the lens: lens_dirt, glare, rolling_shutter, dust (sim/frame_factors.py)
    edges: EdgesConfig = field(default_factory=EdgesConfig)
    gravel: GravelConfig = field(default_factory=GravelConfig)
    leaves: LeavesConfig = field(default_factory=LeavesConfig)
    wet_dry: WetDryConfig = field(default_factory=WetDryConfig)
    overcast: float = 0.0  # 1: cloud cover 1, ambient 0.95 (no hard shadows), a grey sky
    lens_dirt: LensDirtConfig = field(default_factory=LensDirtConfig)
    glare: GlareConfig = field(default_factory=GlareConfig)
    rolling_shutter: RollingShutterConfig = field(default_factory=RollingShutterConfig)
    dust: DustConfig = field(default_factory=DustConfig)
    # objects beside the track, drawn in the frame (not the ground): sim/distractors.py
    distractors: DistractorsConfig = field(default_factory=DistractorsConfig)


def any_factor(cfg: AppearanceConfig | None) -> bool:
    """Whether ``cfg`` changes the ground at all."""
    return cfg is not None and (
        cfg.tyre_tracks.strength > 0.0
        or cfg.puddles.per_100m > 0.0
        or cfg.tree_shadows.per_100m > 0.0
        or cfg.edges.grass_m > 0.0
        or cfg.edges.dirt_m > 0.0
        or cfg.gravel.cover > 0.0
        or cfg.gravel.stones_per_m2 > 0.0
        or cfg.leaves.per_m2 > 0.0
        or cfg.wet_dry.wet_cover > 0.0
        or cfg.wet_dry.dry_cover > 0.0
    )


def any_frame_factor(cfg: AppearanceConfig | None) -> bool:
    """Whether ``cfg`` changes the finished frame (sim/frame_factors.py)."""
    return cfg is not None and (
        cfg.lens_dirt.blobs > 0
        or cfg.glare.strength > 0.0
        or cfg.rolling_shutter.readout_s > 0.0
        or cfg.dust.opacity > 0.0
    )


def check(cfg: AppearanceConfig) -> None:
    """One-line refusals of settings that cannot be drawn, naming the key."""
    pre = "camera.appearance"

    def span(name: str, v: list[float], lo: float = 0.0) -> None:
        if len(v) != 2 or not lo <= float(v[0]) <= float(v[1]):
            raise TwopointError(f"{pre}.{name}={list(v)}: expected [lo, hi] with {lo} <= lo <= hi")

    t, p, s = cfg.tyre_tracks, cfg.puddles, cfg.tree_shadows
    if not 0.0 <= t.strength <= 1.0:
        raise TwopointError(f"{pre}.tyre_tracks.strength={t.strength}: must be in [0, 1]")
    if t.width_m <= 0.0 or t.passes < 1 or t.wander_length_m <= 0.0:
        raise TwopointError(f"{pre}.tyre_tracks: width_m, passes, wander_length_m must be > 0")
    if p.per_100m < 0.0 or not 0.0 <= p.reflect <= 1.0:
        raise TwopointError(f"{pre}.puddles: per_100m >= 0 and reflect in [0, 1] expected")
    span("puddles.radius_m", p.radius_m, 0.01)
    if s.per_100m < 0.0 or not 0.0 <= s.depth <= 1.0:
        raise TwopointError(f"{pre}.tree_shadows: per_100m >= 0 and depth in [0, 1] expected")
    for name in ("height_m", "crown_radius_m", "distance_m"):
        span(f"tree_shadows.{name}", getattr(s, name))
    if cfg.sun_elevation_deg:
        span("sun_elevation_deg", cfg.sun_elevation_deg, 1.0)
        if cfg.sun_elevation_deg[1] > 90.0:
            raise TwopointError(f"{pre}.sun_elevation_deg: at most 90")
    check_distractors(cfg.distractors, f"{pre}.distractors")
    _check_more(cfg, pre, span)


def _check_more(cfg: AppearanceConfig, pre: str, span: Any) -> None:
    """:func:`check` of the second part's factors."""

    def unit(name: str, v: float) -> None:
        if not 0.0 <= float(v) <= 1.0:
            raise TwopointError(f"{pre}.{name}={v}: must be in [0, 1]")

    def positive(name: str, v: float) -> None:
        if not float(v) > 0.0:
            raise TwopointError(f"{pre}.{name}={v}: must be > 0")

    e, g, lv, wd = cfg.edges, cfg.gravel, cfg.leaves, cfg.wet_dry
    for name, v in (("edges.grass_m", e.grass_m), ("edges.dirt_m", e.dirt_m)):
        if not 0.0 <= v <= 1.5:
            raise TwopointError(f"{pre}.{name}={v}: must be in [0, 1.5]")
    unit("edges.wander", e.wander)
    unit("edges.weeds", e.weeds)
    positive("edges.wander_length_m", e.wander_length_m)
    positive("edges.tuft_m", e.tuft_m)
    unit("gravel.cover", g.cover)
    positive("gravel.patch_m", g.patch_m)
    if not 0.0 <= g.stones_per_m2 <= 200.0:
        raise TwopointError(f"{pre}.gravel.stones_per_m2={g.stones_per_m2}: must be in [0, 200]")
    span("gravel.stone_size_m", g.stone_size_m, 0.005)
    if not 0.0 <= lv.per_m2 <= 200.0:
        raise TwopointError(f"{pre}.leaves.per_m2={lv.per_m2}: must be in [0, 200]")
    if lv.edge_gain < 1.0 or lv.spill_m < 0.0:
        raise TwopointError(f"{pre}.leaves: edge_gain >= 1 and spill_m >= 0 expected")
    span("leaves.size_m", lv.size_m, 0.005)
    unit("wet_dry.wet_cover", wd.wet_cover)
    unit("wet_dry.dry_cover", wd.dry_cover)
    if wd.wet_cover + wd.dry_cover > 1.0:
        raise TwopointError(f"{pre}.wet_dry: wet_cover + dry_cover must be at most 1")
    positive("wet_dry.scale_m", wd.scale_m)
    unit("wet_dry.wet_darken", wd.wet_darken)
    unit("wet_dry.dry_lighten", wd.dry_lighten)
    unit("overcast", cfg.overcast)
    d, gl, rs = cfg.lens_dirt, cfg.glare, cfg.rolling_shutter
    if not 0 <= d.blobs <= 64:
        raise TwopointError(f"{pre}.lens_dirt.blobs={d.blobs}: must be in [0, 64]")
    span("lens_dirt.radius_px", d.radius_px, 1.0)
    span("lens_dirt.darken", d.darken)
    if d.darken[1] > 1.0:
        raise TwopointError(f"{pre}.lens_dirt.darken={list(d.darken)}: at most 1")
    positive("lens_dirt.blur_px", d.blur_px)
    if not 0.0 <= gl.strength <= 2.0:
        raise TwopointError(f"{pre}.glare.strength={gl.strength}: must be in [0, 2]")
    if not 0.0 < gl.within_deg <= 80.0:
        raise TwopointError(f"{pre}.glare.within_deg={gl.within_deg}: must be in (0, 80]")
    positive("glare.radius_px", gl.radius_px)
    unit("glare.veil", gl.veil)
    if not 0.0 <= rs.readout_s <= 0.1:
        raise TwopointError(f"{pre}.rolling_shutter.readout_s={rs.readout_s}: must be in [0, 0.1]")
    u = cfg.dust
    unit("dust.opacity", u.opacity)
    if not 0.0 <= u.from_mps < u.full_mps:
        raise TwopointError(f"{pre}.dust: 0 <= from_mps < full_mps expected")
    positive("dust.length_m", u.length_m)
    if not 1 <= u.puffs <= 32:
        raise TwopointError(f"{pre}.dust.puffs={u.puffs}: must be in [1, 32]")


def apply_to_lighting(
    lighting: Lighting, cfg: AppearanceConfig | None, rng: np.random.Generator
) -> Lighting:
    """``lighting`` with the family's sun height (``sun_elevation_deg``) drawn from ``rng``, then
    its ``overcast`` (no draw): cloud cover and ambient share towards 1 and 0.95 (the hard
    shadows keep 1 - ambient of their depth), the sky towards grey, the exposure 15 % down."""
    if cfg is None:
        return lighting
    if cfg.sun_elevation_deg:
        lo, hi = (math.radians(float(v)) for v in cfg.sun_elevation_deg)
        lighting = replace(lighting, sun_elevation_rad=float(rng.uniform(lo, hi)))
    o = float(cfg.overcast)
    if o <= 0.0:
        return lighting

    def grey(bgr: tuple[float, float, float], level: float) -> tuple[float, float, float]:
        return tuple(float((1.0 - o) * c + o * level) for c in bgr)  # type: ignore[return-value]

    return replace(
        lighting,
        cloud_cover=lighting.cloud_cover + o * (1.0 - lighting.cloud_cover),
        ambient=lighting.ambient + o * (OVERCAST_AMBIENT - lighting.ambient),
        sky_zenith_bgr=grey(lighting.sky_zenith_bgr, 185.0),
        sky_horizon_bgr=grey(lighting.sky_horizon_bgr, 200.0),
        gain=lighting.gain * (1.0 - 0.15 * o),
    )


OVERCAST_AMBIENT = 0.95  # the diffuse share of the light under full overcast


HELD_OUT_PREFIX = "heldout_"


def _families_dir() -> Path:
    from twopoint.configs import __file__ as configs_init

    return Path(configs_init).parent / "appearance"


def family_names() -> list[str]:
    """The families of ``configs/appearance/``, sorted."""
    return sorted(p.stem for p in _families_dir().glob("*.yaml"))


def load_family(name: str) -> AppearanceConfig:
    """``configs/appearance/<name>.yaml`` over the dataclass defaults, checked (what
    ``appearance=<name>`` composes, for code outside Hydra)."""
    from omegaconf import OmegaConf

    node = OmegaConf.merge(
        OmegaConf.structured(AppearanceConfig), OmegaConf.load(_families_dir() / f"{name}.yaml")
    )
    cfg: AppearanceConfig = OmegaConf.to_object(node)  # type: ignore[assignment]
    check(cfg)
    return cfg


def check_families(key: str, names: list[str], training: bool) -> None:
    """``names`` (the value of ``key``) are known families; held-out ones only where
    ``training`` is false (the nets are judged on them, never trained on them)."""
    known = family_names()
    if not names:
        raise TwopointError(f"{key}=[]: name at least one family ({', '.join(known)})")
    unknown = [n for n in names if n not in known]
    if unknown:
        raise TwopointError(
            f"{key}: no family {unknown[0]} in configs/appearance ({', '.join(known)})"
        )
    held = [n for n in names if n.startswith(HELD_OUT_PREFIX)]
    if training and held:
        raise TwopointError(
            f"{key}: {held[0]} is held out: the training and validation runs take training "
            "families only (held-out ones go to test runs: corpus test_appearances=)"
        )


def family_of_seed(names: list[str], seed: int) -> str:
    """The family of a corpus run of ``seed``: the families take turns by seed."""
    return names[int(seed) % len(names)]
