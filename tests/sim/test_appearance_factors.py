"""Appearance factors of issue 20's second part, each seen where its geometry says and nowhere
else: ragged grassy edges, gravel and stones, leaves, wet and dry patches (ground texture);
overcast (the light); lens dirt, glare and rolling-shutter skew (the finished frame). Off, each
leaves every byte as it was; on, it does not move what the other factors draw; the same seed
gives the same bytes."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from twopoint.camera import CameraModel, project_world_points
from twopoint.config import compose
from twopoint.errors import TwopointError
from twopoint.poses import planar_matrix
from twopoint.sim.appearance import (
    AppearanceConfig,
    DustConfig,
    EdgesConfig,
    GlareConfig,
    GravelConfig,
    LeavesConfig,
    LensDirtConfig,
    RollingShutterConfig,
    TreeShadowsConfig,
    TyreTracksConfig,
    WetDryConfig,
    apply_to_lighting,
    check,
)
from twopoint.sim.frame_factors import FrameFactors
from twopoint.sim.ground_factors import GroundPainter
from twopoint.sim.lighting import Lighting
from twopoint.sim.render import CameraRenderer
from twopoint.sim.sensors import CameraSensor
from twopoint.sim.texture import GroundTexture, build_ground_texture
from twopoint.sim.tracks import load_track

PPM = 20.0
TRACK = load_track("paper_oval")
LIGHT = Lighting(sun_azimuth_rad=0.5, sun_elevation_rad=math.radians(20.0), ambient=0.4)
TYRES = TyreTracksConfig(strength=0.2, wander_m=0.3)  # on in every comparison: left as it was
CAM = CameraModel.autorally(160, 128)


def _ground(cfg: AppearanceConfig, light: Lighting = LIGHT, rng: int = 9) -> GroundTexture:
    return build_ground_texture(
        TRACK, light, 4, ppm=PPM, appearance=cfg, appearance_rng=np.random.default_rng(rng)
    )


def _with(**factors: object) -> AppearanceConfig:
    return AppearanceConfig(tyre_tracks=TYRES, **factors)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def tyres() -> GroundTexture:
    return _ground(_with())


@pytest.fixture(scope="module")
def signed_m(tyres: GroundTexture) -> np.ndarray:
    """Each texel's distance inside the surface's edge (m; negative outside)."""
    h, w = tyres.levels[0].shape[:2]
    return GroundPainter(TRACK, tyres.x0_m, tyres.y1_m, PPM, (h, w)).signed_distance()


def _changed(a: GroundTexture, b: GroundTexture, dn: int = 0) -> np.ndarray:
    diff = np.abs(a.levels[0].astype(int) - b.levels[0].astype(int)).max(axis=2)
    return diff > dn


def _share(changed: np.ndarray, signed_m: np.ndarray, lo: float, hi: float) -> float:
    band = (signed_m >= lo) & (signed_m < hi)
    return float(changed[band].mean())


def test_ragged_edges_grass_in_the_surface_bare_dirt_beyond_and_the_middle_untouched(
    tyres: GroundTexture, signed_m: np.ndarray
) -> None:
    edges = EdgesConfig(grass_m=0.4, dirt_m=0.4, wander=0.8)
    g = _ground(_with(edges=edges))
    changed = _changed(g, tyres)
    assert not changed[signed_m > 0.4 * 2.6 + 0.06].any()  # the middle: byte for byte
    assert not changed[signed_m < -(0.12 + 0.4 * 2.6 + 0.06)].any()  # the far grass too
    inner = _share(changed, signed_m, 0.0, 0.15)
    assert inner > 0.5  # grass at the edge ...
    assert 0.05 < _share(changed, signed_m, 0.5, 0.7) < 0.6 * inner  # ... ragged: bays and spurs
    assert _share(changed, signed_m, -0.5, -0.2) > 0.3  # bare dirt out into the grass
    # the grass in the surface is greener than the dirt it covers: green / red rises
    a, b = g.levels[0].astype(float), tyres.levels[0].astype(float)
    grass = changed & (signed_m > 0.05) & (signed_m < 0.3)
    assert np.median(a[grass, 1] / a[grass, 2]) > 1.2 * np.median(b[grass, 1] / b[grass, 2])


def test_gravel_and_stones_grey_the_surface_and_stay_near_it(
    tyres: GroundTexture, signed_m: np.ndarray
) -> None:
    g = _ground(_with(gravel=GravelConfig(cover=0.3, stones_per_m2=5.0)))
    changed = _changed(g, tyres, 2)
    # stones 0.3 m beyond the edge at most, their shadows up to two lengths (0.14 m) further
    assert not changed[signed_m < -(0.3 + 0.035 + 0.14 + 0.05)].any()
    assert 0.15 < _share(changed, signed_m, 0.2, 1.5) < 0.45  # the patches' cover, grains
    a, b = g.levels[0].astype(float), tyres.levels[0].astype(float)

    def chroma(x: np.ndarray) -> float:  # red minus blue: dirt is red, gravel grey
        return float(np.median(x[changed & (signed_m > 0.2), 2] - x[changed & (signed_m > 0.2), 0]))

    assert chroma(a) < 0.5 * chroma(b)


def test_leaves_lie_more_at_the_edges_than_in_the_middle(
    tyres: GroundTexture, signed_m: np.ndarray
) -> None:
    g = _ground(_with(leaves=LeavesConfig(per_m2=4.0, edge_gain=4.0, spill_m=1.0)))
    changed = _changed(g, tyres, 8)
    assert not changed[signed_m < -(1.0 + 0.04 + 0.12)].any()  # spill, half a leaf, texels
    middle, edge = _share(changed, signed_m, 1.2, 1.6), _share(changed, signed_m, 0.0, 0.3)
    assert middle > 0.0
    assert edge > 2.0 * middle


def test_wet_and_dry_patches_cover_their_shares_of_the_surface(
    tyres: GroundTexture, signed_m: np.ndarray
) -> None:
    g = _ground(_with(wet_dry=WetDryConfig(wet_cover=0.3, dry_cover=0.2, scale_m=3.0)))
    a, b = g.levels[0].astype(float).sum(axis=2), tyres.levels[0].astype(float).sum(axis=2)
    surface = signed_m > 0.3
    ratio = a[surface] / np.maximum(b[surface], 1.0)
    assert np.mean(ratio < 0.85) == pytest.approx(0.3, abs=0.12)  # wet: darker
    assert np.mean(ratio > 1.1) == pytest.approx(0.2, abs=0.12)  # dry: paler
    assert not _changed(g, tyres)[signed_m < -0.25].any()  # the grass: untouched


def test_overcast_takes_the_hard_shadows_contrast_away() -> None:
    shadows = TreeShadowsConfig(per_100m=15.0, height_m=[5.0, 5.0])
    ratios = {}
    for o in (0.0, 1.0):
        cfg = AppearanceConfig(tree_shadows=shadows, overcast=o)
        light = apply_to_lighting(LIGHT, cfg, np.random.default_rng(0))
        base = _ground(AppearanceConfig(overcast=o), light)
        lit = _ground(cfg, light)
        r = lit.levels[0].astype(float).sum(axis=2) / np.maximum(
            base.levels[0].astype(float).sum(axis=2), 1.0
        )
        ratios[o] = float(np.quantile(r, 0.01))  # the deepest shade
    assert ratios[0.0] < 0.6  # hard shadows in the sun
    assert ratios[1.0] > 0.93  # under overcast at most 0.9 x (1 - 0.95) of the light
    over = apply_to_lighting(LIGHT, AppearanceConfig(overcast=1.0), np.random.default_rng(0))
    assert over.ambient == pytest.approx(0.95) and over.cloud_cover == pytest.approx(1.0)
    # in the frame: a grey sky (blue no longer above red) and a darker exposure
    clear, _ = _frame(light=LIGHT)
    grey, _ = _frame(light=over)
    sky_c, sky_g = clear[:30].reshape(-1, 3).astype(float), grey[:30].reshape(-1, 3).astype(float)
    assert np.mean(sky_c[:, 0] - sky_c[:, 2]) > 30.0
    assert abs(np.mean(sky_g[:, 0] - sky_g[:, 2])) < 0.3 * np.mean(sky_c[:, 0] - sky_c[:, 2])
    assert grey[70:].mean() < clear[70:].mean()


def _frame(s_m: float = 10.0, light: Lighting = LIGHT) -> tuple[np.ndarray, np.ndarray]:
    """A clean frame (with its sensor noise) at ``s_m`` and its pose."""
    pose = _pose_at(s_m)
    r = CameraRenderer(TRACK, CAM, light, seed=2, texture_ppm=PPM)
    return r.render(pose, [], np.random.default_rng(0)), pose


def test_lens_dirt_blurs_and_darkens_its_blobs_and_nothing_else() -> None:
    img, pose = _frame()
    cfg = AppearanceConfig(lens_dirt=LensDirtConfig(blobs=5, darken=[0.4, 0.6]))
    ff = FrameFactors(cfg, CAM, LIGHT, np.random.default_rng(3))
    out = ff.apply(img.copy(), 0, pose)
    assert ff.dirt is not None and len(ff.dirt.blobs) >= 3
    boxes = np.zeros(img.shape[:2], bool)
    core = np.zeros(img.shape[:2], bool)
    for rows, cols, alpha, _ in ff.dirt.blobs:
        boxes[rows, cols] = True
        core[rows, cols] |= alpha > 0.9
    assert np.array_equal(out[~boxes], img[~boxes])  # outside every blob: byte for byte
    a, b = out.astype(float), img.astype(float)
    assert a[core].mean() < 0.7 * b[core].mean()  # darkened by 0.4-0.6
    lap_out = np.abs(cv2.Laplacian(cv2.cvtColor(out, cv2.COLOR_BGR2GRAY), cv2.CV_32F))
    lap_in = np.abs(cv2.Laplacian(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), cv2.CV_32F))
    assert lap_out[core].mean() < 0.3 * lap_in[core].mean()  # and blurred (noise and detail gone)
    again = FrameFactors(cfg, CAM, LIGHT, np.random.default_rng(3)).apply(img.copy(), 0, pose)
    assert np.array_equal(again, out)  # the same seed: the same blobs


def test_glare_brightens_about_the_sun_only_when_it_is_near_the_view() -> None:
    s = 10.0
    heading = float(TRACK.heading(s))
    sun = Lighting(sun_azimuth_rad=heading + 0.25, sun_elevation_rad=math.radians(8.0))
    img, pose = _frame(s_m=s, light=sun)
    cfg = AppearanceConfig(glare=GlareConfig(strength=0.8, within_deg=40.0))
    ff = FrameFactors(cfg, CAM, sun, np.random.default_rng(0))
    out = ff.apply(img.copy(), 0, pose)
    assert ff.glare is not None and ff.glare.last_sun_px is not None
    u, v = ff.glare.last_sun_px
    assert u < CAM.width / 2  # the sun 14 degrees left of the heading
    lift = out.astype(float).sum(axis=2) - img.astype(float).sum(axis=2)
    near = lift[max(0, int(v) - 5) : int(v) + 5, max(0, int(u) - 5) : int(u) + 5]
    assert near.mean() > 60.0 and near.mean() > 2.0 * lift[-10:, -10:].mean()  # the bloom
    assert lift.min() >= -3 * 20  # the veil lifts, never darkens much (its 1 - veil gain)
    # the sun behind the car, or an overcast sky: no glare at all
    behind = Lighting(sun_azimuth_rad=heading + math.pi, sun_elevation_rad=math.radians(8.0))
    ff = FrameFactors(cfg, CAM, behind, np.random.default_rng(0))
    assert np.array_equal(ff.apply(img.copy(), 0, pose), img)
    grey = AppearanceConfig(glare=cfg.glare, overcast=1.0)
    ff = FrameFactors(grey, CAM, sun, np.random.default_rng(0))
    assert np.array_equal(ff.apply(img.copy(), 0, pose), img)


def _shift_px(a: np.ndarray, b: np.ndarray) -> float:
    """The horizontal shift of band ``b`` against ``a`` (phase correlation, grey)."""
    ga, gb = (cv2.cvtColor(x, cv2.COLOR_BGR2GRAY).astype(np.float32) for x in (a, b))
    (dx, _), _ = cv2.phaseCorrelate(ga, gb)
    return float(dx)


def test_rolling_shutter_shears_the_bottom_rows_against_the_top_by_the_yaw_rate() -> None:
    img, pose = _frame(s_m=30.0)
    readout_s, w_rps = 0.05, 1.5  # a left turn of 86 deg/s
    cfg = AppearanceConfig(rolling_shutter=RollingShutterConfig(readout_s=readout_s))
    ff = FrameFactors(cfg, CAM, LIGHT, np.random.default_rng(0))
    yaw = math.atan2(pose[1, 0], pose[0, 0])
    before = planar_matrix(pose[0, 3], pose[1, 3], yaw - w_rps * 0.025)
    assert np.array_equal(ff.apply(img.copy(), 0, before), img)  # the first frame: no rate yet
    out = ff.apply(img.copy(), 25_000_000, pose)
    k = CAM.fx * w_rps * readout_s / CAM.height  # px per row
    assert ff.shutter is not None and ff.shutter.last_shear_px_per_row == pytest.approx(k)
    top, bottom = slice(4, 36), slice(92, 124)  # the sky and trees; the ground
    d_top = _shift_px(img[top, 16:-16], out[top, 16:-16])
    d_bottom = _shift_px(img[bottom, 16:-16], out[bottom, 16:-16])
    expected = k * (108 - 20)  # between the bands' middle rows
    assert expected > 4.0
    assert d_bottom - d_top == pytest.approx(expected, abs=0.6)
    assert d_bottom > 0 > d_top  # the later rows see the scene moved right (a left turn)


def test_the_ground_factors_are_seeded_and_off_by_default(tyres: GroundTexture) -> None:
    every = _with(
        edges=EdgesConfig(grass_m=0.3, dirt_m=0.2),
        gravel=GravelConfig(cover=0.2, stones_per_m2=2.0),
        leaves=LeavesConfig(per_m2=2.0),
        wet_dry=WetDryConfig(wet_cover=0.2, dry_cover=0.1),
    )
    a, b, c = _ground(every), _ground(every), _ground(every, rng=10)
    assert np.array_equal(a.levels[0], b.levels[0])
    assert not np.array_equal(a.levels[0], c.levels[0])
    off = _ground(_with(edges=EdgesConfig(), gravel=GravelConfig(), wet_dry=WetDryConfig()))
    assert all(np.array_equal(x, y) for x, y in zip(off.levels, tyres.levels, strict=True))


def test_the_camera_applies_the_frame_factors_and_its_other_streams_stay() -> None:
    """Through the field world's camera: lens dirt changes its blobs' boxes only; the texture,
    the light and the noise (the camera's earlier streams) are those of the run without it."""
    frames = {}
    for blobs in (0, 4):
        cfg = compose("simulate", ["world=field", f"camera.appearance.lens_dirt.blobs={blobs}"])
        cfg.camera.width, cfg.camera.height, cfg.camera.raw = 160, 128, True
        cam = CameraSensor(TRACK, cfg.camera, np.random.default_rng(1))
        assert (cam.frame_factors is None) == (blobs == 0)
        xy = TRACK.position(5.0)
        pose = planar_matrix(float(xy[0]), float(xy[1]), float(TRACK.heading(5.0)))
        msg = cam.messages(1_000_000_000, pose, [])[0][2]
        frames[blobs] = (cam, np.frombuffer(bytes(msg.data), np.uint8).reshape(128, 160, 3))
    (c0, f0), (c4, f4) = frames[0], frames[4]
    assert c0.lighting == c4.lighting
    assert np.array_equal(c0.renderer.ground.levels[0], c4.renderer.ground.levels[0])
    boxes = np.zeros(f0.shape[:2], bool)
    for rows, cols, _, _ in c4.frame_factors.dirt.blobs:  # type: ignore[union-attr]
        boxes[rows, cols] = True
    assert boxes.any() and np.array_equal(f0[~boxes], f4[~boxes])
    assert not np.array_equal(f0[boxes], f4[boxes])


@pytest.mark.parametrize(
    ("cfg", "key"),
    [
        (AppearanceConfig(edges=EdgesConfig(grass_m=-0.1)), "edges.grass_m"),
        (AppearanceConfig(edges=EdgesConfig(tuft_m=0.0)), "edges.tuft_m"),
        (AppearanceConfig(gravel=GravelConfig(cover=1.2)), "gravel.cover"),
        (AppearanceConfig(gravel=GravelConfig(stone_size_m=[0.1, 0.05])), "gravel.stone_size_m"),
        (AppearanceConfig(leaves=LeavesConfig(size_m=[0.05])), "leaves.size_m"),
        (AppearanceConfig(wet_dry=WetDryConfig(wet_cover=0.7, dry_cover=0.5)), "wet_dry"),
        (AppearanceConfig(overcast=1.5), "overcast"),
        (AppearanceConfig(lens_dirt=LensDirtConfig(darken=[0.2, 1.5])), "lens_dirt.darken"),
        (AppearanceConfig(glare=GlareConfig(within_deg=95.0)), "glare.within_deg"),
        (
            AppearanceConfig(rolling_shutter=RollingShutterConfig(readout_s=-0.01)),
            "rolling_shutter.readout_s",
        ),
    ],
)
def test_bad_settings_of_the_new_factors_are_refused_naming_the_key(
    cfg: AppearanceConfig, key: str
) -> None:
    with pytest.raises(TwopointError, match=f"camera.appearance.{key}"):
        check(cfg)


def test_dust_trails_a_fast_leading_car_and_none_behind_a_slow_one() -> None:
    s, ahead_m, dt_ns = 8.0, 3.0, 25_000_000
    cfg = AppearanceConfig(dust=DustConfig(opacity=0.8, from_mps=3.0, full_mps=8.0))
    r = CameraRenderer(TRACK, CAM, LIGHT, seed=2, texture_ppm=PPM, noise_std=0.0)
    me = _pose_at(s)
    frames = {}
    for v_mps in (2.0, 10.0):
        ff = FrameFactors(cfg, CAM, LIGHT, np.random.default_rng(5))
        lead0, lead1 = _pose_at(s + ahead_m), _pose_at(s + ahead_m + v_mps * dt_ns * 1e-9)
        img = r.render(me, [lead1], None)
        ff.apply(r.render(me, [lead0], None), 0, me, [lead0])  # the frame before: the speed
        frames[v_mps] = (img, ff.apply(img.copy(), dt_ns, me, [lead1]), ff)
    img, out, _ = frames[2.0]
    assert np.array_equal(img, out)  # below from_mps: no dust
    img, out, ff = frames[10.0]
    assert ff.dust is not None and len(ff.dust.last_boxes) == 1
    rows, cols = ff.dust.last_boxes[0]
    box = np.zeros(img.shape[:2], bool)
    box[rows, cols] = True
    assert np.array_equal(out[~box], img[~box])  # outside the cloud's box: byte for byte
    a, b = out.astype(float), img.astype(float)
    moved = np.abs(a - b).sum(axis=2) > 6
    assert moved.sum() > 100
    # towards the dust's colour, and the cloud about the car: its rear is nearer the camera
    dust = ff.dust.colour_bgr
    assert (
        np.linalg.norm(a[moved] - dust, axis=1).mean()
        < np.linalg.norm(b[moved] - dust, axis=1).mean()
    )
    uv, _ = project_world_points(CAM, me, _pose_at(s + ahead_m)[:3, 3][None])
    v_rows, u_cols = np.nonzero(moved)
    assert abs(np.median(u_cols) - uv[0, 0]) < 25
    again = FrameFactors(cfg, CAM, LIGHT, np.random.default_rng(5))
    again.apply(r.render(me, [_pose_at(s + ahead_m)], None), 0, me, [_pose_at(s + ahead_m)])
    assert np.array_equal(again.apply(img.copy(), dt_ns, me, [lead1]), out)  # seeded


def _pose_at(s_m: float) -> np.ndarray:
    xy = TRACK.position(s_m)
    return planar_matrix(float(xy[0]), float(xy[1]), float(TRACK.heading(s_m)))


@pytest.mark.parametrize(
    "factor",
    [
        {"edges": EdgesConfig(grass_m=0.5, dirt_m=0.4)},
        {"gravel": GravelConfig(cover=0.3, stones_per_m2=5.0)},
        {"leaves": LeavesConfig(per_m2=5.0)},
        {"wet_dry": WetDryConfig(wet_cover=0.4, dry_cover=0.3, scale_m=2.0)},
    ],
    ids=lambda f: next(iter(f)),
)
def test_each_ground_factor_shows_in_the_frame_below_the_horizon_only(
    factor: dict[str, object],
) -> None:
    """Frames along the track, with the factor and without: the sky and the tree line are the
    same, the ground differs; the ragged edges leave the near middle of the surface alone."""
    frames = {}
    for name, cfg in (("off", AppearanceConfig()), ("on", AppearanceConfig(**factor))):  # type: ignore[arg-type]
        r = CameraRenderer(
            TRACK, CAM, LIGHT, seed=2, noise_std=0.0, texture_ppm=PPM, appearance=cfg,
            appearance_rng=np.random.default_rng(1),
        )  # fmt: skip
        frames[name] = np.stack([r.render(_pose_at(s), [], None) for s in (5.0, 25.0, 45.0)])
    diff = np.abs(frames["on"].astype(int) - frames["off"].astype(int)).sum(axis=3)
    assert diff[:, :40].max() == 0  # above the horizon: byte for byte
    assert (diff[:, 70:] > 6).mean() > 0.01  # the ground: the factor shows
    if "edges" in factor:  # the surface's middle ahead: the lane, untouched
        assert diff[:, 100:, 64:96].max() == 0


def test_the_held_out_families_show_what_training_never_does() -> None:
    """Glare and dust only in held-out families; wet ground under hard shadows (overcast below
    0.5) only in held-out ones too."""
    from twopoint.sim.appearance import family_names, load_family

    def wet_under_hard_shadows(c: AppearanceConfig) -> bool:
        wet = c.puddles.per_100m > 0 or c.wet_dry.wet_cover > 0
        return wet and c.tree_shadows.per_100m > 0 and c.overcast < 0.5

    families = {n: load_family(n) for n in family_names()}
    training = [c for n, c in families.items() if n.startswith("train_")]
    held = [c for n, c in families.items() if n.startswith("heldout_")]
    assert training and held
    for c in training:
        assert c.glare.strength == 0.0 and c.dust.opacity == 0.0, c.family
        assert not wet_under_hard_shadows(c), c.family
    assert any(c.glare.strength > 0 and c.dust.opacity > 0 for c in held)
    assert any(wet_under_hard_shadows(c) for c in held)
