"""The field world's ground (terrain, dirt patches), the body's suspension and IMU errors.

A shared 25 s ``solo`` bag per world (camera off): the car drives over the field world's seeded
height field, so base_link's height, roll and pitch (``/ground_truth/state``) vary and the IMU
measures the 3-D specific force and body rate; in the ideal world all of it is planar and exact.
A third bag drives the same ground with the suspension off (the body rigid on the contact plane):
the suspension passes the undulation, amplifies its ~3 Hz resonance and filters what is above.
The suspension's discretisation and its settling on a slope are checked on the model itself; the
camera's 6-DoF pose on the renderer (a pitched frame against the level one).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.signal import welch
from scipy.spatial.transform import Rotation

from twopoint import autorally as ar
from twopoint.bags import read_messages
from twopoint.camera import CameraModel
from twopoint.poses import planar_matrix
from twopoint.sim.render import CameraRenderer
from twopoint.sim.sensors import Imu, ImuSimConfig
from twopoint.sim.terrain import Ground, Suspension, body_kinematics, rotation_rpy
from twopoint.sim.tracks import load_track
from twopoint.sim.tyres import TyreParams, combined_forces_n
from twopoint.sim.vehicle import VehicleParams, VehicleState
from twopoint.sim.world import SurfaceConfig, TerrainConfig

SEED = 3
SOLO_S = 25.0
G = ar.GRAVITY_MPS2
RIGID = {f"terrain__suspension_{m}_hz": 0.0 for m in ("heave", "roll", "pitch")}
FIELD_TERRAIN = TerrainConfig(
    undulation_m=0.04,
    bump_m=0.015,
    suspension_heave_hz=3.0,
    suspension_roll_hz=3.0,
    suspension_pitch_hz=3.0,
    suspension_damping=0.6,
)


def _read(path: Path) -> dict[str, Any]:
    gt, imu = [], []
    for m in read_messages(path, [ar.TOPIC_GROUND_TRUTH, ar.TOPIC_IMU]):
        (gt if m.topic == ar.TOPIC_GROUND_TRUTH else imu).append(m.msg)
    pos = np.array(
        [[g.pose.pose.position.x, g.pose.pose.position.y, g.pose.pose.position.z] for g in gt]
    )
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
        "pos": pos,
        "z": pos[:, 2],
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
def field_rigid(sim_bag: Callable[..., Path]) -> dict[str, Any]:
    """The field world's bag with the body rigid on the contact plane (same seed: same ground)."""
    return _read(sim_bag("solo", SOLO_S, SEED, world="field", camera__enabled=False, **RIGID))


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
    # the IMU's specific force, rotated to the world with the ground truth's attitude, less g, is
    # the second difference of the IMU mount's true position (heave and lever arm), to its noise
    # (white 0.021 m/s^2, vibration 0.02 m/s^2 per m/s)
    R = Rotation.from_quat(field["q"])
    mount = field["pos"] + R.apply(np.array(ar.IMU_MOUNT_M))
    dt = float(np.median(np.diff(field["t_gt"]))) * 1e-9
    a_true = np.full_like(mount, np.nan)
    a_true[1:-1] = (mount[2:] - 2.0 * mount[1:-1] + mount[:-2]) / dt**2
    f_world = R[i_gt].apply(field["acc"][i_imu])
    ok = moving & np.isfinite(a_true[i_gt, 2])
    resid = f_world[ok, 2] - G - a_true[i_gt[ok], 2]
    assert float(a_true[i_gt[ok], 2].std()) > 1.0
    assert float(resid.std()) < 0.12
    assert abs(float(resid.mean())) < 0.02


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


def _band_power(x: np.ndarray, dt_s: float, lo_hz: float, hi_hz: float) -> float:
    f, p = welch(x - x.mean(), fs=1.0 / dt_s, nperseg=512)
    band = (f >= lo_hz) & (f < hi_hz)
    return float(np.trapezoid(p[band], f[band]))


def test_suspension_filters_the_contact_plane(
    field: dict[str, Any], field_rigid: dict[str, Any]
) -> None:
    # same seed, same ground and driver; the chassis' slope force comes from the contact plane in
    # both, so the planar paths agree and the rigid bag's attitude is the sprung bag's input
    assert np.array_equal(field["t_gt"], field_rigid["t_gt"])
    assert float(np.abs(field["speed"] - field_rigid["speed"]).max()) < 0.05
    dt = float(np.median(np.diff(field["t_gt"]))) * 1e-9
    moving = (field["speed"] > 1.0) & (field_rigid["speed"] > 1.0)
    sprung, rigid = _roll_pitch(field["q"][moving]), _roll_pitch(field_rigid["q"][moving])
    for body, plane in zip(sprung, rigid, strict=True):  # roll, pitch
        # the undulation (< 1 Hz) passes, the ~3 Hz resonance is amplified, above 6 Hz filtered
        # (transmissibility of zeta 0.6 at 2x / 3x the natural frequency: 0.68 / 0.46)
        low = _band_power(body, dt, 0.0, 1.0) / _band_power(plane, dt, 0.0, 1.0)
        res = _band_power(body, dt, 2.5, 4.0) / _band_power(plane, dt, 2.5, 4.0)
        high = _band_power(body, dt, 6.0, 100.0) / _band_power(plane, dt, 6.0, 100.0)
        assert 0.9 < low < 1.25, low
        assert res > 1.2, res
        assert high < 0.5, high
    z_high = _band_power(field["z"][moving], dt, 6.0, 100.0)
    assert z_high < 0.5 * _band_power(field_rigid["z"][moving], dt, 6.0, 100.0)
    # the heave's specific force: the bumps (3-8 Hz at 4 m/s) shaken less into the body
    i_imu, i_gt = _imu_at_gt(field)
    j_imu, j_gt = _imu_at_gt(field_rigid)
    az = field["acc"][i_imu[moving[i_gt]], 2]
    az_rigid = field_rigid["acc"][j_imu[moving[j_gt]], 2]
    assert float((az - G).std()) < 0.8 * float((az_rigid - G).std())


def _slope_pose(ground: Ground) -> tuple[float, float, float]:
    """A pose on the ground whose contact plane is tilted by more than 1 deg."""
    for k in range(200):
        x, y, yaw = 0.37 * k, -0.21 * k, 0.1 * k
        att = ground.attitude(x, y, yaw)
        if math.hypot(att.roll_rad, att.pitch_rad) > math.radians(1.0):
            return x, y, yaw
    raise AssertionError("no slope found")


def test_suspension_settles_on_a_slope() -> None:
    car = VehicleParams()
    ground = Ground(FIELD_TERRAIN, SurfaceConfig(), np.random.default_rng(5), car)
    assert ground.suspended
    x, y, yaw = _slope_pose(ground)
    u, ud = ground.contact_plane(x, y, yaw, 0.0, 0.0, 0.0)
    assert ud == (0.0, 0.0, 0.0)
    sus = Suspension(ground, car.dt_s)
    sus.reset(u, ud)
    e0 = [0.02, math.radians(2.0), math.radians(-2.0)]  # put down off its equilibrium
    sus.q = [a + b for a, b in zip(u, e0, strict=True)]
    errs = []
    for _ in range(round(2.0 / car.dt_s)):
        sus.advance(u, ud)
        errs.append([q - a for q, a in zip(sus.q, u, strict=True)])
    e = np.array(errs) / np.array(e0)
    # the free response of a mode of zeta 0.6 at 3 Hz: overshoot exp(-pi zeta / sqrt(1 - zeta^2))
    # half a damped period (1 / (2 * 3 Hz * 0.8)) after the release
    zeta = 0.6
    overshoot = math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta))
    t_peak = 1.0 / (2.0 * 3.0 * math.sqrt(1.0 - zeta * zeta))
    for i in range(3):
        k = int(np.argmin(e[:, i]))
        assert -e[k, i] == pytest.approx(overshoot, rel=0.02)
        assert abs((k + 1) * car.dt_s - t_peak) < 2.0 * car.dt_s
    # settled: the body's attitude and height are the contact plane's ...
    assert np.abs(np.array(sus.q) - np.array(u)).max() < 1e-7
    (z, _, _), (roll, _, _), (pitch, _, _) = sus.states()
    # ... and the IMU's gravity direction is that attitude (at rest: f = R^T (0, 0, g))
    kin = body_kinematics(
        ground, x, y, yaw, (0.0, 0.0), (0.0, 0.0), 0.0, 0.0, ar.IMU_MOUNT_M, body=sus.states()
    )
    fx, fy, fz = kin.imu_specific_force
    assert math.hypot(fx, fy, fz) == pytest.approx(G, abs=1e-6)
    assert math.atan2(fy, fz) == pytest.approx(roll, abs=1e-7)
    assert math.atan2(-fx, math.hypot(fy, fz)) == pytest.approx(pitch, abs=1e-7)
    assert (kin.z_m, kin.roll_rad, kin.pitch_rad) == (z, roll, pitch)
    assert max(abs(w) for w in kin.imu_rate) < 1e-6
    assert math.hypot(roll, pitch) > math.radians(1.0)


def test_suspension_integrates_exactly() -> None:
    """The per-step exact discretisation against an accurate ODE solver along a moving path."""
    car = VehicleParams()
    ground = Ground(FIELD_TERRAIN, SurfaceConfig(), np.random.default_rng(2), car)

    def plane(t: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        # 4 m/s with a gentle weave; yaw along the path
        vx, vy, ay = 4.0, 0.5 * math.cos(t), -0.5 * math.sin(t)
        yaw, r = math.atan2(vy, vx), vx * ay / (vx * vx + vy * vy)
        return ground.contact_plane(4.0 * t, 0.5 * math.sin(t), yaw, vx, vy, r)

    sus = Suspension(ground, car.dt_s)
    sus.reset(*plane(0.0))
    n = 400
    for k in range(n):
        sus.advance(*plane((k + 1) * car.dt_s))
    wn, c = 2.0 * math.pi * 3.0, 2.0 * 0.6 * 2.0 * math.pi * 3.0

    def f(t: float, s: np.ndarray) -> list[float]:
        u, ud = plane(t)
        acc = [wn * wn * (u[i] - s[i]) + c * (ud[i] - s[3 + i]) for i in range(3)]
        return [s[3], s[4], s[5], *acc]

    u0, ud0 = plane(0.0)
    ref = solve_ivp(f, (0.0, n * car.dt_s), [*u0, *ud0], method="DOP853", rtol=1e-10, atol=1e-12)
    assert np.abs(np.array(sus.q) - ref.y[:3, -1]).max() < 1e-7
    assert np.abs(np.array(sus.qd) - ref.y[3:, -1]).max() < 1e-6
    assert np.abs(np.array(sus.q) - np.array(sus.u)).max() > 1e-3  # the body is not on the plane
    # the contact plane's rates are the time derivatives of its values
    eps = 1e-6
    (up, _), (um, _) = plane(1.0 + eps), plane(1.0 - eps)
    _, ud1 = plane(1.0)
    assert np.allclose((np.array(up) - np.array(um)) / (2 * eps), ud1, rtol=1e-5, atol=1e-8)
    # the suspension is all or nothing
    with pytest.raises(ValueError, match="suspension"):
        Ground(
            TerrainConfig(undulation_m=0.04, suspension_heave_hz=3.0),
            SurfaceConfig(),
            np.random.default_rng(0),
            car,
        )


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
