"""The field world's ground (terrain, dirt patches) and IMU errors, checked from the bags.

A shared 25 s ``solo`` bag per world (camera off): the car drives over the field world's seeded
height field, so base_link's height, roll and pitch (``/ground_truth/state``) vary and the IMU
measures the 3-D specific force and body rate; in the ideal world all of it is planar and exact.
The camera's 6-DoF pose is checked on the renderer (a pitched frame against the level one).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from twopoint import autorally as ar
from twopoint.bags import read_messages
from twopoint.camera import CameraModel
from twopoint.poses import planar_matrix
from twopoint.sim.render import CameraRenderer
from twopoint.sim.sensors import Imu, ImuSimConfig
from twopoint.sim.terrain import Ground, rotation_rpy
from twopoint.sim.tracks import load_track
from twopoint.sim.tyres import TyreParams, combined_forces_n
from twopoint.sim.vehicle import VehicleParams, VehicleState
from twopoint.sim.world import SurfaceConfig, TerrainConfig

SEED = 3
SOLO_S = 25.0
G = ar.GRAVITY_MPS2


def _read(path: Path) -> dict[str, Any]:
    gt, imu = [], []
    for m in read_messages(path, [ar.TOPIC_GROUND_TRUTH, ar.TOPIC_IMU]):
        (gt if m.topic == ar.TOPIC_GROUND_TRUTH else imu).append(m.msg)
    p = np.array([[g.pose.pose.position.z] for g in gt])[:, 0]
    q = np.array(
        [
            [o.x, o.y, o.z, o.w]
            for o in (g.pose.pose.orientation for g in gt)  # type: ignore[union-attr]
        ]
    )
    lin = np.array([[g.twist.twist.linear.x, g.twist.twist.linear.y] for g in gt])
    ang = np.array([[g.twist.twist.angular.x, g.twist.twist.angular.y] for g in gt])
    acc = np.array(
        [[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z] for m in imu]
    )
    gyr = np.array(
        [[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for m in imu]
    )
    t_gt = np.array([g.header.stamp.sec * 10**9 + g.header.stamp.nanosec for g in gt])
    t_imu = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in imu])
    return {
        "z": p,
        "q": q,
        "speed": np.hypot(lin[:, 0], lin[:, 1]),
        "w_xy": ang,
        "acc": acc,
        "gyr": gyr,
        "t_gt": t_gt,
        "t_imu": t_imu,
    }


@pytest.fixture(scope="module")
def field(sim_bag: Callable[..., Path]) -> dict[str, Any]:
    return _read(sim_bag("solo", SOLO_S, SEED, world="field", camera__enabled=False))


@pytest.fixture(scope="module")
def ideal(sim_bag: Callable[..., Path]) -> dict[str, Any]:
    return _read(sim_bag("solo", SOLO_S, SEED, camera__enabled=False))


def _roll_pitch(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    _, pitch, roll = Rotation.from_quat(q).as_euler("ZYX").T
    return roll, pitch


def _imu_at_gt(d: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """Indices into the IMU and ground-truth series at the same stamps."""
    common, i_imu, i_gt = np.intersect1d(d["t_imu"], d["t_gt"], return_indices=True)
    assert len(common) > 1000
    return i_imu, i_gt


def test_base_link_follows_the_terrain(field: dict[str, Any], ideal: dict[str, Any]) -> None:
    roll, pitch = _roll_pitch(field["q"])
    assert field["z"].std() > 0.005  # several cm of undulation under the car
    assert np.degrees(np.ptp(pitch)) > 0.5
    assert np.degrees(np.ptp(roll)) > 0.5
    # the ideal world is flat: base_link at axle height, level, exactly
    assert np.all(ideal["z"] == ar.AXLE_HEIGHT_M)
    assert np.all(ideal["q"][:, :2] == 0.0)
    assert np.all(ideal["w_xy"] == 0.0)


def test_imu_measures_the_vertical_specific_force(
    field: dict[str, Any], ideal: dict[str, Any]
) -> None:
    ideal_std = float((ideal["acc"][:, 2] - G).std())  # white noise only
    assert ideal_std < 0.05
    i_imu, i_gt = _imu_at_gt(field)
    moving = field["speed"][i_gt] > 1.0
    assert moving.sum() > 1000
    az = field["acc"][i_imu[moving], 2]
    assert float((az - G).std()) > 20.0 * ideal_std  # heave over the height profile
    # the IMU's roll rate is the ground truth's body roll rate (plus noise)
    wx_imu = field["gyr"][i_imu[moving], 0]
    wx_gt = field["w_xy"][i_gt[moving], 0]
    assert float(wx_gt.std()) > 0.05
    assert np.corrcoef(wx_imu, wx_gt)[0, 1] > 0.95
    assert float(np.abs(ideal["gyr"][:, 0]).max()) < 0.05  # planar: no roll rate


def test_gravity_direction_at_rest_matches_the_ground_truth_attitude(
    field: dict[str, Any],
) -> None:
    i_imu, i_gt = _imu_at_gt(field)
    rest = field["speed"][i_gt] < 1e-6
    assert rest.sum() > 100  # the driver holds the car on the brake before driving off
    f = field["acc"][i_imu[rest]].mean(axis=0)
    roll_imu = math.atan2(f[1], f[2])
    pitch_imu = math.atan2(-f[0], math.hypot(f[1], f[2]))
    roll, pitch = _roll_pitch(field["q"][i_gt[rest]])
    assert np.ptp(roll) < 1e-9 and np.ptp(pitch) < 1e-9  # held still on the slope
    tilt = math.degrees(math.hypot(roll[0], pitch[0]))
    assert tilt > 0.5  # the start is on a slope (the check below would miss a level IMU)
    # turn-on bias 0.01 m/s^2 (0.06 deg), misalignment 0.05 deg: agreement within 0.25 deg
    assert abs(math.degrees(roll_imu - roll[0])) < 0.25
    assert abs(math.degrees(pitch_imu - pitch[0])) < 0.25


def test_pitched_camera_moves_the_horizon() -> None:
    track = load_track("paper_oval")
    cam = CameraModel.autorally(640, 512)
    r = CameraRenderer(track, cam, seed=1, noise_std=0.0)
    p = track.offset_point(5.0, 0.0)
    yaw = float(track.heading(5.0))
    level = r.render(planar_matrix(float(p[0]), float(p[1]), yaw)).astype(np.float64)
    pitch = math.radians(3.0)  # nose down: the world moves up in the image
    T = np.eye(4)
    T[:3, :3] = rotation_rpy(np.float64(0.0), np.float64(pitch), np.float64(yaw))
    T[0, 3], T[1, 3], T[2, 3] = float(p[0]), float(p[1]), ar.AXLE_HEIGHT_M + 0.03
    pitched = r.render(T).astype(np.float64)
    expected = cam.fy * math.tan(pitch)
    # rows around the level horizon, central columns: the shift that aligns the two frames
    h = int(r.horizon_row)
    cols = slice(200, 440)
    band = level[h - 60 : h + 60, cols].mean(axis=(1, 2))
    errs = {
        s: float(np.mean((pitched[h - 60 - s : h + 60 - s, cols].mean(axis=(1, 2)) - band) ** 2))
        for s in range(0, 41)
    }
    best = min(errs, key=errs.__getitem__)
    assert abs(best - expected) <= 3.0, (best, expected)
    assert errs[0] > 10.0 * errs[best]  # the frames differ where the lane meets the horizon
    # a level pose with a height offset renders exactly as before (ground plane under base_link)
    T0 = planar_matrix(float(p[0]), float(p[1]), yaw, ar.AXLE_HEIGHT_M + 0.03)
    assert np.array_equal(r.render(T0), level.astype(np.uint8))


def test_friction_varies_along_the_track() -> None:
    car = VehicleParams()
    rng = np.random.default_rng(0)
    patches = Ground(TerrainConfig(), SurfaceConfig(friction_variation=0.1), rng, car)
    s = np.linspace(0.0, 300.0, 3001)
    k = np.array([patches.mu_scale(float(x), 0.5 * float(x)) for x in s])
    assert 0.06 < k.std() < 0.14
    assert abs(k.mean() - 1.0) < 0.05
    flat = Ground(TerrainConfig(), SurfaceConfig(), np.random.default_rng(0), car)
    assert flat.trivial and flat.mu_scale(3.0, 4.0) == 1.0
    # the tyres' grip follows: the lateral force limit scales with the factor
    tyre = TyreParams()
    _, fy1 = combined_forces_n(0.0, 0.5, 100.0, tyre, 1.0)
    _, fy2 = combined_forces_n(0.0, 0.5, 100.0, tyre, 0.8)
    assert fy2 == pytest.approx(0.8 * fy1)


def test_imu_errors_of_the_field_world() -> None:
    st = VehicleState(vx_mps=5.0)
    ideal = Imu(ImuSimConfig(), np.random.default_rng(1))
    field_cfg = ImuSimConfig(
        accel_scale_sigma=1e-3,
        misalignment_sigma_deg=0.05,
        accel_vibration_per_mps=0.02,
        gyro_vibration_per_mps=5e-4,
        accel_bias_instability=4e-4,
        gyro_bias_instability=5e-5,
    )
    field = Imu(field_cfg, np.random.default_rng(1))
    a_i = np.array([ideal.message(0, st).linear_acceleration.x for _ in range(2000)])
    a_f = np.array([field.message(0, st).linear_acceleration.x for _ in range(2000)])
    # vibration noise 0.02 m/s^2 per m/s at 5 m/s on top of the white noise (0.021)
    assert a_i.std() == pytest.approx(0.0212, rel=0.1)
    assert a_f.std() == pytest.approx(math.hypot(0.0212, 0.1), rel=0.1)
    # the white-noise stream is the same: the errors come from a stream of their own
    b_i = Imu(ImuSimConfig(), np.random.default_rng(1))
    b_f = Imu(field_cfg, np.random.default_rng(1))
    assert b_i.ba == b_f.ba and b_i.bg == b_f.bg
