"""The warp of a calibrated camera's frames into the nets' camera (twopoint.rectify), on
rendered frames: the ground must look as the training camera sees it."""

from __future__ import annotations

import numpy as np
import pytest

from twopoint.autorally import AXLE_HEIGHT_M
from twopoint.camera import CameraModel, mount_matrix, project_world_points
from twopoint.control.lead_tracker import ground_point_m
from twopoint.rectify import GroundRectifier, ground_maps, same_camera
from twopoint.sim.lens import LensWarp
from twopoint.sim.lighting import Lighting
from twopoint.sim.render import CameraRenderer
from twopoint.sim.tracks import load_track

W, H = 640, 512


def _drawn() -> CameraModel:
    """A camera at the edges of issue 19's draws: pitch +1.5, roll -0.7, yaw +1 deg, 2 cm off in
    each axis, focal +2 % / -1.5 %, principal point (+6, -5) px, strong barrel distortion."""
    K = CameraModel.autorally(W, H).K.copy()
    K[0, 0] *= 1.02
    K[1, 1] *= 0.985
    K[0, 2] += 6.0
    K[1, 2] -= 5.0
    mount = mount_matrix([0.147, -0.02, 0.196], np.deg2rad([-0.7, 9.5, 1.0]))
    return CameraModel(
        K=K, width=W, height=H, base_T_cam=mount, D=np.array([-0.25, 0.045, 0, 0, 0])
    )


def _pose(track, s_m: float) -> np.ndarray:
    p = track.offset_point(s_m, 0.2)
    h = float(track.heading(s_m))
    T = np.eye(4)
    T[:2, :2] = [[np.cos(h), -np.sin(h)], [np.sin(h), np.cos(h)]]
    T[:2, 3] = p
    T[2, 3] = AXLE_HEIGHT_M
    return T


def test_the_same_camera_maps_each_pixel_to_itself() -> None:
    nominal = CameraModel.autorally(W, H)
    mx, my = ground_maps(nominal, nominal)
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    assert np.abs(mx - u).max() < 1e-3 and np.abs(my - v).max() < 1e-3
    assert same_camera(nominal, CameraModel.autorally(W, H)) and not same_camera(nominal, _drawn())


def test_a_ground_point_lands_where_the_nets_camera_sees_it() -> None:
    """Each nominal pixel below the horizon samples the drawn pixel of the same ground point."""
    nominal, drawn = CameraModel.autorally(W, H), _drawn()
    mx, my = ground_maps(drawn, nominal)
    for u, v in ((320, 480), (40, 300), (600, 260), (320, 230)):
        g = ground_point_m(u, v, nominal)
        assert g is not None
        world = np.r_[g[0], g[1], -AXLE_HEIGHT_M]
        uv, _ = project_world_points(drawn, np.eye(4), world[None, :])
        assert np.hypot(mx[v, u] - uv[0, 0], my[v, u] - uv[0, 1]) < 0.05, (u, v)


@pytest.mark.parametrize("s_m", [12.0, 40.0])
def test_a_rectified_frame_shows_the_ground_as_the_nominal_camera_does(s_m: float) -> None:
    track = load_track("paper_oval")
    nominal, drawn = CameraModel.autorally(W, H), _drawn()
    lens = LensWarp(drawn)
    kw = dict(lighting=Lighting(), seed=3, texture_ppm=40.0, noise_std=0.0)
    want = CameraRenderer(track, nominal, **kw).render(
        _pose(track, s_m), [], np.random.default_rng(0)
    )
    raw = lens.apply(
        CameraRenderer(track, lens.canvas, **kw).render(
            _pose(track, s_m), [], np.random.default_rng(0)
        )
    )
    got = GroundRectifier(drawn, nominal).apply(raw)
    mx, my = ground_maps(drawn, nominal)
    ground = (mx >= 1) & (mx < W - 2) & (my >= 1) & (my < H - 2)
    horizon = nominal.cy - nominal.fy * np.tan(np.deg2rad(8.0))
    ground &= np.arange(H)[:, None] > horizon + 30  # the ground only (trees stand on it)
    assert ground.mean() > 0.45

    def err(img: np.ndarray) -> float:
        return float(np.abs(img.astype(float) - want.astype(float)).mean(axis=2)[ground].mean())

    assert err(got) < 1.5, err(got)  # grey levels: resampling only
    assert err(raw) > 4.0 * err(got)  # what the warp removes
