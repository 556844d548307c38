"""Appearance factors (issue 20): each one seen in the ground texture or a rendered frame where
its geometry says it must be, and nowhere else; the clean family leaves every byte as it was;
the families compose through ``appearance=<family>`` and bad settings are refused in one line."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from cli_helpers import error_line, twopoint

from twopoint.camera import CameraModel
from twopoint.configs import __file__ as configs_init
from twopoint.errors import TwopointError
from twopoint.poses import planar_matrix
from twopoint.sim.appearance import (
    AppearanceConfig,
    PuddlesConfig,
    TreeShadowsConfig,
    TyreTracksConfig,
    apply_to_lighting,
    check,
    family_names,
    load_family,
)
from twopoint.sim.lighting import Lighting
from twopoint.sim.render import CameraRenderer
from twopoint.sim.texture import GroundTexture, build_ground_texture
from twopoint.sim.tracks import load_track

PPM = 20.0
FAMILIES = Path(configs_init).parent / "appearance"
TRACK = load_track("paper_oval")
LIGHT = Lighting(sun_azimuth_rad=0.5, sun_elevation_rad=math.radians(20.0), ambient=0.4)


def _ground(cfg: AppearanceConfig | None, light: Lighting = LIGHT, seed: int = 4) -> GroundTexture:
    return build_ground_texture(
        TRACK, light, seed, ppm=PPM, appearance=cfg, appearance_rng=np.random.default_rng(9)
    )


@pytest.fixture(scope="module")
def clean() -> GroundTexture:
    return _ground(None)


def _texels(g: GroundTexture, xy: np.ndarray) -> np.ndarray:
    """Level-0 BGR (N, 3) float at world points (N, 2)."""
    uv = (g.texture_T_world() @ np.c_[xy, np.ones(len(xy))].T)[:2].T
    u, v = np.round(uv).astype(int).T
    return g.levels[0][v, u].astype(float)


def test_every_factor_off_leaves_the_texture_byte_for_byte(clean: GroundTexture) -> None:
    off = _ground(AppearanceConfig(family="clean"))
    assert all(np.array_equal(a, b) for a, b in zip(off.levels, clean.levels, strict=True))


def test_tyre_tracks_darken_their_offset_line_and_leave_the_other_side(
    clean: GroundTexture,
) -> None:
    """One pass 0.5 m left of the centerline, no wander: its bands at +0.05 and +0.95 m."""
    tyres = TyreTracksConfig(strength=0.3, offset_m=0.5, wander_m=0.0, passes=1)
    g = _ground(AppearanceConfig(tyre_tracks=tyres))
    s = np.arange(0.0, TRACK.length_m, 0.5)
    ratio = {
        lat: _texels(g, TRACK.offset_point(s, lat))
        / np.maximum(_texels(clean, TRACK.offset_point(s, lat)), 1.0)
        for lat in (0.95, 0.05, -0.9)
    }
    for lat in (0.95, 0.05):  # a band's middle: about 1 - 0.3 (red 1 - 0.35, blue 1 - 0.27)
        assert np.median(ratio[lat][:, 1]) == pytest.approx(0.7, abs=0.06), lat
        assert np.median(ratio[lat][:, 2]) < np.median(ratio[lat][:, 0])  # wet: red loses most
    assert np.median(ratio[-0.9]) == pytest.approx(1.0, abs=0.01)  # the right half: untouched


def test_puddles_mirror_the_sky_on_the_surface_only(clean: GroundTexture) -> None:
    g = _ground(AppearanceConfig(puddles=PuddlesConfig(per_100m=20.0, reflect=0.8)))
    a, b = g.levels[0].astype(float), clean.levels[0].astype(float)
    changed = np.abs(a - b).sum(axis=2) > 20
    assert changed.sum() > 200
    v, u = np.nonzero(changed)
    xy = (np.linalg.inv(g.texture_T_world()) @ np.c_[u, v, np.ones(len(u))].T)[:2].T
    lateral = TRACK.project(xy).lateral_m
    assert np.abs(lateral).max() <= 1.5 + 0.15  # within the 3 m surface (and its soft rim)
    # the sky is bluer than dirt: a puddle's blue / red rises
    assert np.median(a[changed, 0] / a[changed, 2]) > 1.3 * np.median(b[changed, 0] / b[changed, 2])


@pytest.mark.parametrize("elev_deg", [15.0, 40.0])
def test_tree_shadows_fall_away_from_the_sun_longer_as_it_sinks(
    clean: GroundTexture, elev_deg: float
) -> None:
    """The shaded texels' long axis is the sun's azimuth, and a lower sun shades more ground."""
    light = Lighting(sun_azimuth_rad=0.5, sun_elevation_rad=math.radians(elev_deg), ambient=0.4)
    shadows = TreeShadowsConfig(per_100m=10.0, crown_radius_m=[0.6, 0.6], height_m=[5.0, 5.0])
    base = _ground(None, light)
    g = _ground(AppearanceConfig(tree_shadows=shadows), light)
    ratio = g.levels[0].astype(float).sum(axis=2) / np.maximum(
        base.levels[0].astype(float).sum(axis=2), 1.0
    )
    shaded = ratio < 0.8  # depth 0.9 of the 0.6 direct share: about 0.46 inside a shadow
    assert np.median(ratio[shaded]) == pytest.approx(1.0 - 0.9 * 0.6, abs=0.08)
    # each shadow on its own (a connected blob): its long axis along the sun's azimuth, and its
    # wide end (the crown) the one away from the sun
    n_blobs, blobs = cv2.connectedComponents(shaded.astype(np.uint8))
    off_axis, crown_away = [], []
    toward_sun = np.array([math.cos(0.5), math.sin(0.5)])
    for k in range(1, n_blobs):
        v, u = np.nonzero(blobs == k)
        if len(v) < 60:
            continue
        xy = np.c_[u, -v] / PPM  # world metres up to an offset (rows grow southwards)
        w, vec = np.linalg.eigh(np.cov(xy.T))
        if w[1] < 4.0 * w[0]:
            continue  # shadows merged into a round blob say nothing of the direction
        off_axis.append(abs(math.remainder(math.atan2(vec[1, 1], vec[0, 1]) - 0.5, math.pi)))
        t = xy @ toward_sun
        crown_away.append(np.mean(t < 0.5 * (t.min() + t.max())) > 0.5)
    assert len(off_axis) >= 3, len(off_axis)
    assert np.median(off_axis) < math.radians(8.0), np.degrees(off_axis)
    assert np.mean(crown_away) >= 0.75, crown_away
    area_m2 = shaded.sum() / PPM**2
    # one tree's shadow: trunk 5 / tan(e) x 0.25 m plus a crown ellipse 0.6 x 0.6 / sin(e)
    n = round(10.0 * TRACK.length_m / 100.0)
    one = 5.0 / math.tan(math.radians(elev_deg)) * 0.25 + math.pi * 0.36 / math.sin(
        math.radians(elev_deg)
    )
    assert area_m2 == pytest.approx(n * one, rel=0.35)


def test_a_family_sets_the_sun_and_every_family_file_composes_and_checks() -> None:
    names = family_names()
    assert names == sorted(p.stem for p in FAMILIES.glob("*.yaml"))
    assert "clean" in names
    assert sum(n.startswith("heldout_") for n in names) >= 2
    assert sum(n.startswith("train_") for n in names) >= 2
    for n in names:
        cfg = load_family(n)
        assert cfg.family == n  # load_family checked it
    low = AppearanceConfig(sun_elevation_deg=[5.0, 12.0])
    for seed in range(5):
        lit = apply_to_lighting(LIGHT, low, np.random.default_rng(seed))
        assert 5.0 <= math.degrees(lit.sun_elevation_rad) <= 12.0
    assert apply_to_lighting(LIGHT, AppearanceConfig(), np.random.default_rng(0)) is LIGHT


def test_a_held_out_family_shows_in_the_frame_below_the_horizon_only() -> None:
    cam = CameraModel.autorally(160, 128)
    xy = TRACK.position(10.0)
    pose = planar_matrix(float(xy[0]), float(xy[1]), float(TRACK.heading(10.0)))
    frames = {}
    for name in ("clean", "heldout_offset_tracks"):
        cfg = load_family(name)
        r = CameraRenderer(
            TRACK,
            cam,
            LIGHT,
            seed=2,
            noise_std=0.0,
            texture_ppm=PPM,
            appearance=cfg,
            appearance_rng=np.random.default_rng(1),
        )
        frames[name] = r.render(pose, [], None).astype(float)
    diff = np.abs(frames["clean"] - frames["heldout_offset_tracks"]).sum(axis=2)
    assert diff[:40].max() == 0.0  # the sky and the tree line: the same
    assert diff[80:].mean() > 5.0  # the worn line 0.4 m left, in the near ground


@pytest.mark.parametrize(
    ("cfg", "key"),
    [
        (AppearanceConfig(tyre_tracks=TyreTracksConfig(strength=1.5)), "tyre_tracks.strength"),
        (AppearanceConfig(puddles=PuddlesConfig(radius_m=[0.5, 0.2])), "puddles.radius_m"),
        (AppearanceConfig(sun_elevation_deg=[0.0, 10.0]), "sun_elevation_deg"),
    ],
)
def test_bad_settings_are_refused_naming_the_key(cfg: AppearanceConfig, key: str) -> None:
    with pytest.raises(TwopointError, match=f"camera.appearance.{key}"):
        check(cfg)


def test_the_group_composes_on_simulate_and_a_missing_family_is_one_line(tmp_path: Path) -> None:
    r = twopoint(None, "simulate", "appearance=heldout_low_sun", "--cfg", "job")
    assert r.returncode == 0, r.stderr
    assert "family: heldout_low_sun" in r.stdout and "- 5.0" in r.stdout
    r = twopoint(None, "simulate", "appearance=no_such_family", f"out={tmp_path / 'x'}")
    assert r.returncode != 0
    assert "appearance" in error_line(r, "simulate")
