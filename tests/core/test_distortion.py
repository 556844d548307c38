"""The camera model with plumb-bob distortion: projection is OpenCV's, its inverse undoes it, and
the car side's rays (ground range, bearing) go through the lens."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np

from twopoint.autorally import AXLE_HEIGHT_M
from twopoint.camera import CameraModel, project_world_points, undistort_pixels
from twopoint.control.features import DetectionFeatureConfig, detection_feature
from twopoint.control.lead_tracker import ground_point_m
from twopoint.poses import planar_matrix

D = np.array([-0.27, 0.06, 0.0008, -0.0005, 0.0])


def _lens() -> CameraModel:
    return replace(CameraModel.autorally(), D=D)


def test_projection_is_opencvs_projectpoints() -> None:
    cam = _lens()
    rng = np.random.default_rng(1)
    pts = np.c_[
        rng.uniform(2.0, 12.0, 300), rng.uniform(-4.0, 4.0, 300), rng.uniform(-0.3, 1.0, 300)
    ]
    pose = planar_matrix(1.0, -2.0, 0.3)
    world = pts @ pose[:3, :3].T + pose[:3, 3]
    uv, z = project_world_points(cam, pose, world)
    cam_T_world = np.linalg.inv(pose @ cam.base_T_cam)
    rvec = cv2.Rodrigues(cam_T_world[:3, :3])[0]
    ref, _ = cv2.projectPoints(world, rvec, cam_T_world[:3, 3], cam.K, D)
    keep = (z > 0) & (np.hypot(*(ref.reshape(-1, 2) - [320, 256]).T) < 500)
    assert keep.sum() > 100
    assert np.abs(uv[keep] - ref.reshape(-1, 2)[keep]).max() < 1e-6


def test_a_ray_beyond_the_lens_never_lands_in_the_image() -> None:
    """Where k2 is too small for k1 the polynomial folds back (here beyond r = 1.05): a point
    56 deg off axis (r = 1.5) would land inside the image by the bare formula (r_d = 0.49)."""
    cam = replace(CameraModel.autorally(pitch_deg=0.0), D=np.array([-0.3, 0.0, 0.0, 0.0, 0.0]))
    pose = planar_matrix(0.0, 0.0, 0.0)
    height = cam.base_T_cam[2, 3] + AXLE_HEIGHT_M
    off_axis = np.array([[cam.base_T_cam[0, 3] + 2.0, 3.0, height]])  # 3 m left of 2 m ahead
    uv, z = project_world_points(cam, pose, off_axis)
    assert z[0] > 0 and not (0 <= uv[0, 0] < cam.width and 0 <= uv[0, 1] < cam.height), uv


def test_ground_range_and_bearing_see_through_the_lens() -> None:
    """A point on the ground seen by the distorted camera: the lead tracker's ground point and the
    detection bearing recover it; the pinhole reading of the same pixel does not."""
    cam = _lens()
    pose = planar_matrix(0.0, 0.0, 0.0)
    ground = np.array([[4.0, 1.5, 0.0]])  # x forward, y left, on the ground (world z = 0)
    uv, _ = project_world_points(cam, pose, ground)
    u, v = uv[0]
    x, y = ground_point_m(u, v, cam)  # type: ignore[misc]
    assert math.hypot(x - 4.0, y - 1.5) < 1e-6
    xp, yp = ground_point_m(u, v, replace(cam, D=np.zeros(5)))  # type: ignore[misc]
    assert math.hypot(xp - 4.0, yp - 1.5) > 0.1
    box = (u - 10.0, v - 10.0, u + 10.0, v + 10.0)
    ray = undistort_pixels(cam, np.array([[u, v]]))[0]
    f = detection_feature(box, cam.K, cam.width, DetectionFeatureConfig(), D=cam.D)
    assert f.valid and abs(f.theta_rad - math.atan(-ray[0])) < 1e-9
    pin = detection_feature(box, cam.K, cam.width, DetectionFeatureConfig())
    assert abs(pin.theta_rad - f.theta_rad) > math.radians(0.5)
