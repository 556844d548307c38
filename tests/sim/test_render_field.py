"""The field world's renderer: cloud shadows on the track (and none in the ideal world)."""

from __future__ import annotations

import numpy as np
import pytest

from twopoint.config import compose
from twopoint.sim.lighting import Lighting
from twopoint.sim.sensors import CameraSensor
from twopoint.sim.texture import build_ground_texture, cloud_shadow_map
from twopoint.sim.tracks import load_track

SEED = 1  # a run with a cloud cover of about 0.6: shadows and sun on the track
STEP_M = 0.5


def _sensor(world: str) -> CameraSensor:
    cfg = compose("simulate", [f"world={world}"])
    cfg.camera.width, cfg.camera.height = 160, 128
    return CameraSensor(load_track(cfg.track), cfg.camera, np.random.default_rng(SEED))


def _pose(track, s_m: float) -> np.ndarray:
    p, h = track.position(s_m), float(track.heading(s_m))
    T = np.eye(4)
    T[:2, :2] = [[np.cos(h), -np.sin(h)], [np.sin(h), np.cos(h)]]
    T[:2, 3] = p
    T[2, 3] = 0.095
    return T


def _road_brightness(cam: CameraSensor, s_m: np.ndarray) -> np.ndarray:
    """Mean grey level of the road just ahead of the car (lower middle of the frame) along s."""
    track = cam.renderer.track
    out = []
    for i, s in enumerate(s_m):
        img = cam.renderer.render(_pose(track, float(s)), [], np.random.default_rng(i))
        h, w = img.shape[:2]
        out.append(float(img[int(0.75 * h) :, w // 4 : 3 * w // 4].mean()))
    return np.asarray(out)


@pytest.fixture(scope="module")
def along_track() -> dict[str, np.ndarray]:
    field, ideal = _sensor("field"), _sensor("ideal")
    assert field.lighting == ideal.lighting  # the same run's light: only the shadows differ
    s = np.arange(0.0, field.renderer.track.length_m, STEP_M)
    return {"s": s, "field": _road_brightness(field, s), "ideal": _road_brightness(ideal, s)}


def test_cloud_shadows_darken_the_track_in_field_only(along_track: dict[str, np.ndarray]) -> None:
    ratio = along_track["field"] / along_track["ideal"]
    # the ideal world has no shadows: the field frame is never brighter, and darker in places
    assert ratio.max() < 1.01
    assert ratio.min() < 0.85
    shaded = ratio < 0.95
    assert 0.15 < shaded.mean() < 0.95  # shade and sun both on the lap
    # at the shadows' scale (metres), not pixel noise: neighbours 0.5 m and 1 m apart agree
    d = np.log(ratio) - np.log(ratio).mean()
    for lag in (1, 2):
        corr = float(np.sum(d[:-lag] * d[lag:]) / np.sum(d * d))
        assert corr > 0.8, (lag, corr)


def test_ground_brightness_varies_at_shadow_scale_in_field_not_ideal(
    along_track: dict[str, np.ndarray],
) -> None:
    """Smoothed over 3 m (longer than the dirt's blotches), the road's brightness along the lap
    varies much more in the field world than in the ideal one."""
    k = int(round(3.0 / STEP_M))
    kernel = np.ones(k) / k

    def smooth_std(b: np.ndarray) -> float:
        x = np.log(b)
        x = np.convolve(np.r_[x[-k:], x, x[:k]], kernel, mode="same")[k:-k]  # closed lap
        return float(x.std())

    field, ideal = smooth_std(along_track["field"]), smooth_std(along_track["ideal"])
    assert field > 2.0 * ideal, (field, ideal)


def test_ideal_world_has_no_shadows() -> None:
    cam = _sensor("ideal")
    assert cam.cfg.cloud_shadows == 0.0
    assert cam.renderer.cloud_shadows == 0.0
    assert _sensor("field").renderer.cloud_shadows > 0.0


def test_cloud_shadows_off_leave_the_texture_unchanged() -> None:
    track = load_track("paper_oval")
    light = Lighting(cloud_cover=0.6, ambient=0.6)
    a = build_ground_texture(track, light, 3, ppm=10.0)
    b = build_ground_texture(
        track, light, 3, ppm=10.0, cloud_shadows=0.0, shadow_rng=np.random.default_rng(0)
    )
    assert all(np.array_equal(x, y) for x, y in zip(a.levels, b.levels, strict=True))
    c = build_ground_texture(
        track, light, 3, ppm=10.0, cloud_shadows=0.8, shadow_rng=np.random.default_rng(0)
    )
    assert not np.array_equal(a.levels[0], c.levels[0])
    assert np.all(c.levels[0] <= a.levels[0])  # shadows only darken


@pytest.mark.parametrize("cover", [0.0, 0.2, 0.5, 0.8])
def test_shadow_coverage_follows_cloud_cover(cover: float) -> None:
    w = cloud_shadow_map(np.random.default_rng(4), (1500, 2000), 25.0, cover)
    assert w.shape == (1500, 2000) and w.min() >= 0.0 and w.max() <= 1.0
    assert abs(float((w > 0.5).mean()) - cover) < 0.05


@pytest.mark.parametrize("width", [320, 640])  # 640: the tilted sky at half resolution
def test_tilted_sky_fills_exactly_above_the_tilted_horizon(width: int) -> None:
    from twopoint.camera import CameraModel
    from twopoint.sim.render import CameraRenderer

    track = load_track("paper_oval")
    cam = CameraModel.autorally(width, width * 4 // 5)
    r = CameraRenderer(track, cam, Lighting(), seed=0, noise_std=0.0)
    tl = r._build_tilt()
    tl["sky"][0].image[:] = (255, 0, 255)  # a magenta sky: the pixels it covers are plain
    roll, pitch = np.radians(6.0), np.radians(-3.0)
    T = _pose(track, 3.0)
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    T[:3, :3] = T[:3, :3] @ Ry @ Rx
    img = r.render(T, [])
    sky = np.all(img == (255, 0, 255), axis=2)
    # the true horizon: rays through (u, v) with a zero world-vertical component
    w_R_c = (T @ cam.base_T_cam)[:3, :3]
    a, b, c = w_R_c[2] @ np.linalg.inv(cam.K)
    vv, uu = np.mgrid[0 : cam.height, 0 : cam.width].astype(float)
    up = a * uu + b * vv + c  # > 0: above the horizon
    dist_px = np.abs(up) / np.hypot(a, b)
    far = dist_px > 1.0
    assert np.array_equal(sky[far], (up > 0)[far])
    assert sky.any() and (~sky).any()


def _tilted(track, s_m: float, roll_deg: float, pitch_deg: float) -> np.ndarray:
    T = _pose(track, s_m)
    roll, pitch = np.radians(roll_deg), np.radians(pitch_deg)
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    T[:3, :3] = T[:3, :3] @ Ry @ Rx
    return T


@pytest.mark.parametrize("roll_deg, pitch_deg, lead", [(2.0, -1.5, False), (-3.0, 2.5, True)])
def test_effects_drawn_band_by_band_match_the_post_process(
    roll_deg: float, pitch_deg: float, lead: bool
) -> None:
    """The camera's effects applied to each band as the renderer draws it (at the band's own
    resolution, the cars gained at their centre, the noise after) give the frame of the
    post-process of the finished frame (blur, gains): the same exposure, white balance and
    vignette, the blur of the same motion."""
    from twopoint.camera import CameraModel
    from twopoint.sim.image_effects import ImageEffects
    from twopoint.sim.render import CameraRenderer

    track = load_track("paper_oval")
    cfg = compose("simulate", ["world=field"]).camera
    cam = CameraModel.autorally(cfg.width, cfg.height)
    r = CameraRenderer(track, cam, Lighting(cloud_cover=0.4), seed=2, noise_std=0.0)
    fused = ImageEffects(cfg, cam, np.random.default_rng(5))  # the two draw the same gains
    post = ImageEffects(cfg, cam, np.random.default_rng(5))
    for k, s in enumerate((10.0, 10.15, 10.3)):  # 6 m/s at 40 Hz: the ground blurs
        T = _tilted(track, s, roll_deg, pitch_deg)
        others = [_tilted(track, s + 2.5, -roll_deg, pitch_deg)] if lead else []
        fused.begin(k * 25_000_000, T)
        a = r.render(T, others, np.random.default_rng(k), post=fused).astype(np.float64)
        b = post.apply(r.render(T, others, np.random.default_rng(k)), k * 25_000_000, T)
        b = b.astype(np.float64)
    assert np.allclose(fused.last_gain_bgr, post.last_gain_bgr)
    assert abs(a.mean() - b.mean()) < 0.01 * b.mean()  # the same gains
    assert np.abs(a - b).mean() < 2.0  # the same picture, to rounding and band edges
    for rows in (slice(0, 150), slice(300, 512)):  # sky and near ground: the same gains
        assert abs(a[rows].mean() - b[rows].mean()) < 0.01 * b[rows].mean()
    # the blur: the near ground smoother than unblurred, as smooth as the post-process's
    sharp = r.render(T, others, np.random.default_rng(0)).astype(np.float64)
    near = slice(380, 512)

    def roughness(img: np.ndarray) -> float:
        return float(np.abs(np.diff(img[near], axis=0)).mean())

    assert roughness(a) < 0.8 * roughness(sharp)
    assert roughness(a) == pytest.approx(roughness(b), rel=0.35)
