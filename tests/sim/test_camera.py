"""The simulated AutoRally camera: geometry, occlusion, determinism, intrinsics, image messages."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from twopoint.autorally import AXLE_HEIGHT_M as BASE_HEIGHT_M
from twopoint.autorally import car_box_corners_base
from twopoint.bags import CAMERA_INFO, COMPRESSED_IMAGE, IMAGE, msg, typestore
from twopoint.bags import header as make_header
from twopoint.camera import CameraModel, cam_T_world, project_world_points
from twopoint.camera import camera_info_message as camera_info_msg
from twopoint.images import decode_image, encode_compressed, encode_raw
from twopoint.sim.lighting import Lighting
from twopoint.sim.render import CameraRenderer
from twopoint.sim.texture import PIPE_WIDTH_M
from twopoint.sim.tracks import load_track

W, H = 320, 256


def pose_on_track(track, s_m: float, lateral_m: float = 0.0, dyaw_rad: float = 0.0) -> np.ndarray:
    p = track.offset_point(s_m, lateral_m)
    h = float(track.heading(s_m)) + dyaw_rad
    T = np.eye(4)
    T[:2, :2] = [[np.cos(h), -np.sin(h)], [np.sin(h), np.cos(h)]]
    T[:2, 3] = p
    T[2, 3] = BASE_HEIGHT_M
    return T


@pytest.fixture(scope="module")
def track():
    return load_track("paper_oval")


@pytest.fixture(scope="module")
def quiet(track):
    """A noise-free renderer, so pixel checks see the scene itself."""
    cam = CameraModel.autorally(W, H)
    return CameraRenderer(track, cam, Lighting(), seed=3, texture_ppm=40.0, noise_std=0.0)


def _cv_project(camera: CameraModel, world_T_base: np.ndarray, pts: np.ndarray) -> np.ndarray:
    T = cam_T_world(camera, world_T_base)
    rvec, _ = cv2.Rodrigues(T[:3, :3])
    uv, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), rvec, T[:3, 3], camera.K, camera.D)
    return uv.reshape(-1, 2)


def test_projection_matches_opencv_and_the_rendered_pipe(track, quiet) -> None:
    cam = quiet.camera
    ego = pose_on_track(track, 12.0, lateral_m=-0.6)
    # a point on the outer (right) boundary pipe, 2.5 m ahead along the track
    pipe_lat = -(track.width_at(14.5) / 2.0 + PIPE_WIDTH_M / 2.0)
    p = np.r_[track.offset_point(14.5, pipe_lat), 0.0]
    uv, z = project_world_points(cam, ego, p[None, :])
    np.testing.assert_allclose(uv, _cv_project(cam, ego, p[None, :]), atol=1e-6)
    assert z[0] > 1.0
    u, v = np.round(uv[0]).astype(int)
    assert 0 <= u < W and quiet.ground_row0 <= v < H
    img = quiet.render(ego, [], np.random.default_rng(0))
    pipe = img[v, u - 2 : u + 3].astype(int)  # across the pipe (dark band, grey highlight on top)
    # the dirt 0.5 m inside the pipe, on the same image row region
    d = np.r_[track.offset_point(14.5, pipe_lat + 0.5), 0.0]
    ud, vd = np.round(project_world_points(cam, ego, d[None, :])[0][0]).astype(int)
    dirt = img[vd, ud].astype(int)
    assert pipe.min() < 40 and pipe.max() < 90, f"pipe pixels {pipe.tolist()} are not dark"
    assert dirt.sum() > pipe.sum(axis=1).min() + 150, f"dirt {dirt} vs pipe {pipe.tolist()}"
    # sky above the horizon row, ground below: sky is bright and bluish here
    sky = img[2, W // 2].astype(int)
    assert sky[0] > 150 and sky[0] >= sky[2]


def test_car_ahead_covers_its_box_and_occludes_the_ground(track, quiet) -> None:
    cam = quiet.camera
    ego = pose_on_track(track, 30.0)
    lead = pose_on_track(track, 32.5)
    empty = quiet.render(ego, [], np.random.default_rng(1))
    with_car = quiet.render(ego, [lead], np.random.default_rng(1))
    changed = np.any(empty != with_car, axis=2)
    corners = car_box_corners_base() @ lead[:3, :3].T + lead[:3, 3]
    uv = _cv_project(cam, ego, corners)
    hull = np.zeros((H, W), np.uint8)
    cv2.fillConvexPoly(
        hull, np.round(cv2.convexHull(uv.astype(np.float32))[:, 0]).astype(np.int32), 1
    )
    # everything that changed is the car or its contact shadow (footprint + 6 cm, on the ground)
    lo, hi = corners.min(axis=0) - [0.1, 0.1, 0], corners.max(axis=0) + [0.1, 0.1, 0]
    shadow = np.array([[x, y, 0.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
    suv = _cv_project(cam, ego, np.vstack([corners, shadow]))
    allowed = np.zeros((H, W), np.uint8)
    cv2.fillConvexPoly(
        allowed, np.round(cv2.convexHull(suv.astype(np.float32))[:, 0]).astype(np.int32), 1
    )
    allowed = cv2.dilate(allowed, np.ones((7, 7), np.uint8))  # anti-aliasing, soft shadow edge
    assert changed.sum() > 0.6 * hull.sum()
    assert not np.any(changed & (allowed == 0))
    # the centre of the rear face is car-coloured where the empty frame showed ground behind it
    rear = lead[:3, :3] @ np.array([-0.445, 0.0, 0.18 - BASE_HEIGHT_M]) + lead[:3, 3]
    u, v = np.round(_cv_project(cam, ego, rear[None, :])[0]).astype(int)
    assert v > quiet.ground_row0  # that ray hits the ground beyond the car
    body, ground = with_car[v, u].astype(int), empty[v, u].astype(int)
    assert body[2] > body[0] + 80 and body[2] > body[1] + 60, f"car pixel {body} is not red"
    assert abs(ground[2] - ground[0]) < 80, f"ground pixel {ground} looks like the car"


def test_car_behind_the_camera_draws_nothing(track, quiet) -> None:
    ego = pose_on_track(track, 40.0)
    behind = pose_on_track(track, 37.5)
    empty = quiet.render(ego, [], np.random.default_rng(2))
    np.testing.assert_array_equal(quiet.render(ego, [behind], np.random.default_rng(2)), empty)
    # a car straddling the near plane (0.3 m ahead of base_link, overlapping the camera) is clipped,
    # not mirrored: it fills the lower middle of the view and leaves the sky alone
    close = pose_on_track(track, 40.9)
    img = quiet.render(ego, [close], np.random.default_rng(2))
    np.testing.assert_array_equal(img[:20], empty[:20])
    assert np.any(img[H - 10, W // 2] != empty[H - 10, W // 2])


def test_same_seed_same_frame_other_lighting_differs(track) -> None:
    cam = CameraModel.autorally(160, 128)
    ego, lead = pose_on_track(track, 5.0), pose_on_track(track, 7.0)
    frames = []
    for light_seed in (1, 1, 2):
        light = Lighting.random(np.random.default_rng(light_seed))
        r = CameraRenderer(track, cam, light, seed=11, texture_ppm=20.0)
        frames.append(r.render(ego, [lead], np.random.default_rng(5)))
    np.testing.assert_array_equal(frames[0], frames[1])
    assert np.abs(frames[0].astype(int) - frames[2].astype(int)).mean() > 5.0
    # the sensor noise differs between draws of the frame rng
    r = CameraRenderer(track, cam, Lighting(), seed=11, texture_ppm=20.0)
    a = r.render(ego, [lead], np.random.default_rng(5))
    b = r.render(ego, [lead], np.random.default_rng(6))
    diff = a.astype(int) - b.astype(int)
    assert 1.0 < diff.std() < 8.0


def test_intrinsics_scale_with_resolution() -> None:
    full = CameraModel.autorally(1280, 1024)
    np.testing.assert_allclose(full.K, [[817.5, 0, 621.3], [0, 821.1, 532.6], [0, 0, 1]])
    half = CameraModel.autorally(640, 512)
    assert half.fx == pytest.approx(408.75) and half.fy == pytest.approx(410.55)
    assert half.cx == pytest.approx((621.3 + 0.5) / 2 - 0.5)
    assert half.cy == pytest.approx((532.6 + 0.5) / 2 - 0.5)
    small = CameraModel.autorally(160, 128)
    hfov = [2 * np.degrees(np.arctan(c.width / 2 / c.fx)) for c in (full, half, small)]
    np.testing.assert_allclose(hfov, 76.0, atol=0.3)
    # the optical axis points forward and 8 degrees down; the mount is at (0.127, 0, 0.216) m
    z_axis = half.base_T_cam[:3, 2]
    np.testing.assert_allclose(
        z_axis, [np.cos(np.radians(8)), 0.0, -np.sin(np.radians(8))], atol=1e-12
    )
    np.testing.assert_allclose(half.base_T_cam[:3, 0], [0, -1, 0], atol=1e-12)  # x right
    np.testing.assert_allclose(half.base_T_cam[:3, 3], [0.127, 0.0, 0.216])
    np.testing.assert_array_equal(half.D, np.zeros(5))


def test_image_messages_round_trip(track, quiet) -> None:
    store = typestore()
    img = quiet.render(
        pose_on_track(track, 8.0), [pose_on_track(track, 10.0)], np.random.default_rng(0)
    )
    t_ns = 1_600_000_000_250_000_000
    comp = store.deserialize_ros1(
        store.serialize_ros1(encode_compressed(img, t_ns, 90), COMPRESSED_IMAGE), COMPRESSED_IMAGE
    )
    assert comp.format.endswith("jpeg compressed bgr8") and comp.header.frame_id == "left_camera"
    back = decode_image(comp)
    assert back.shape == img.shape and back.dtype == np.uint8
    assert np.abs(back.astype(int) - img.astype(int)).mean() < 3.0
    raw = store.deserialize_ros1(store.serialize_ros1(encode_raw(img, t_ns), IMAGE), IMAGE)
    assert raw.encoding == "bgr8" and raw.step == W * 3
    np.testing.assert_array_equal(decode_image(raw), img)
    rgb = msg(
        IMAGE,
        header=make_header(t_ns, "left_camera"),
        height=H,
        width=W,
        encoding="rgb8",
        is_bigendian=0,
        step=W * 3,
        data=img[:, :, ::-1].copy().reshape(-1),
    )
    np.testing.assert_array_equal(decode_image(rgb), img)
    info = store.deserialize_ros1(
        store.serialize_ros1(camera_info_msg(quiet.camera, t_ns), CAMERA_INFO), CAMERA_INFO
    )
    np.testing.assert_allclose(np.reshape(info.K, (3, 3)), quiet.camera.K)
    assert (info.width, info.height, info.distortion_model) == (W, H, "plumb_bob")
    np.testing.assert_allclose(np.reshape(info.P, (3, 4))[:, :3], quiet.camera.K)


def test_full_resolution_horizon_and_sky(track) -> None:
    """At 1280x1024 (sky drawn at half resolution) the horizon sits at cy - fy tan(8 deg)."""
    cam = CameraModel.autorally(1280, 1024)
    r = CameraRenderer(
        track, cam, Lighting(cloud_cover=0.0), seed=4, texture_ppm=20.0, noise_std=0.0
    )
    assert r.horizon_row == pytest.approx(cam.cy - cam.fy * np.tan(np.radians(8.0)), abs=1e-6)
    img = r.render(pose_on_track(track, 3.0), [], np.random.default_rng(0)).astype(int)
    top = img[: int(r.horizon_row) - 80]  # above the tree line: clear sky, blue over red
    assert np.all(top[..., 0] > top[..., 2] + 20)
    ground = img[int(r.horizon_row) + 200 :, 500:780]  # dirt ahead: red over blue
    assert np.all(ground[..., 2] > ground[..., 0])
