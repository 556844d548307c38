"""How the track looks beyond its clean dirt: worn tyre tracks, puddles, the shadows of trees.

The settings of each factor and of a family. Each factor is baked into the ground texture
(``sim/ground_factors.py``, called by ``sim/texture.py``) after the run's light, so it costs no
frame time, and each is drawn from its own generator (``CameraSensor``'s last streams): with every
factor off the texture is byte for byte as without them.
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
class AppearanceConfig:
    """The run's appearance family (``family`` names it in the run's truth); every factor off by
    default. ``sun_elevation_deg`` [lo, hi] replaces the drawn sun height (low sun: long
    shadows); empty keeps the draw of ``Lighting.random``."""

    family: str = "clean"
    tyre_tracks: TyreTracksConfig = field(default_factory=TyreTracksConfig)
    puddles: PuddlesConfig = field(default_factory=PuddlesConfig)
    tree_shadows: TreeShadowsConfig = field(default_factory=TreeShadowsConfig)
    sun_elevation_deg: list[float] = field(default_factory=list)
    # objects beside the track, drawn in the frame (not the ground): sim/distractors.py
    distractors: DistractorsConfig = field(default_factory=DistractorsConfig)


def any_factor(cfg: AppearanceConfig | None) -> bool:
    """Whether ``cfg`` changes the ground at all."""
    return cfg is not None and (
        cfg.tyre_tracks.strength > 0.0
        or cfg.puddles.per_100m > 0.0
        or cfg.tree_shadows.per_100m > 0.0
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


def apply_to_lighting(
    lighting: Lighting, cfg: AppearanceConfig | None, rng: np.random.Generator
) -> Lighting:
    """``lighting`` with the family's sun height (``sun_elevation_deg``) drawn from ``rng``."""
    if cfg is None or not cfg.sun_elevation_deg:
        return lighting
    lo, hi = (math.radians(float(v)) for v in cfg.sun_elevation_deg)
    return replace(lighting, sun_elevation_rad=float(rng.uniform(lo, hi)))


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
