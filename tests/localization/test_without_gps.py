"""Localization without GPS (``sensors.topics.gps=null``): IMU + wheel-odometry dead reckoning.

Drift is the horizontal distance from the reference after mapping the first common pose of the
estimate onto the reference's (position and yaw: the no-GPS frame has its origin at the first pose
and x along the initial heading), as a fraction of the reference's path length. Measured (batch):
- robot_localization_test1.bag, ``sensors=robot_localization sensors.topics.gps=null``, against
  the all-GPS smoothed track: final 11.0 m = 3.1 % of 353.7 m (the maximum); online 12.8 m final;
  without the odometry's yaw rate (``sensors.wheel.yaw_rate_sigma_rps=0``) 143.7 m = 40.6 %; with
  the IMU's orientation (``sensors.imu.use_orientation=true``) 65.3 m = 18.5 % (its magnetometer
  yaw wanders 40 deg against the GPS track), its end point 15 m from robot_localization's own.
- the simulated solo lap (ideal world, seeds 1-3) as an IMU + /odom bag, ``sensors=odometry_imu``,
  against the ground truth: final 0.08 m = 0.11-0.12 % of 70 m, max 0.14-0.21 m = 0.20-0.30 %
  (online: final 0.11 %, max 0.30 %).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import gtsam
import numpy as np
import pytest
from cli_helpers import twopoint

import twopoint.localization.localize as localize_cmd
from twopoint import autorally as ar
from twopoint.bags import (
    IMU,
    AtomicBagWriter,
    bag_topics,
    header,
    msg,
    odometry,
    read_messages,
    stamp_ns,
    vector3,
)
from twopoint.config import compose
from twopoint.errors import TwopointError
from twopoint.localization.config import LocalizeConfig
from twopoint.localization.factors import tilt_factor, yaw_factor, yaw_rate_factor
from twopoint.localization.measurements import ImuSample, MessageParser
from twopoint.localization.pipeline import LocalizationResult, localize_samples, read_samples
from twopoint.poses import Trajectory, planar_of, read_ground_truth, read_tum

REAL_BAG = Path(__file__).resolve().parents[3] / "shared" / "data" / "robot_localization_test1.bag"
NO_REAL_BAG = f"real data not present at {REAL_BAG}"
ODOM = "/odom"
T0 = 1_600_000_000_000_000_000
# robot_localization's own regression test on this bag (its EKF on the odometry twist and the IMU,
# orientation included, no GPS): the final position in its odom frame (origin at the start, axes
# from the IMU's orientation), /work/shared/data/README.md
RL_FINAL_XY_M = (-40.0454, -76.9988)


def localize_cfg(*overrides: str) -> LocalizeConfig:
    return compose("localize", ["bag=x", "out=y", "estimator.progress=false", *overrides])  # type: ignore[no-any-return]


def odometry_bag(src: Path, dst: Path) -> Path:
    """An IMU + wheel-odometry bag from a simulated AutoRally bag (until the sim publishes /odom).

    /imu/imu is copied; each /wheelSpeeds becomes the nav_msgs/Odometry on /odom a wheel controller
    would publish from the encoders: forward speed the mean of the rear wheels, yaw rate
    ``(rbSpeed - lbSpeed) / TRACK_WIDTH_M`` (its pose is left at the identity: the localizer reads
    the twist). No GPS; /ground_truth/state is kept for scoring only.
    """
    with AtomicBagWriter(dst) as w:
        for m in read_messages(src, [ar.TOPIC_IMU, ar.TOPIC_WHEELS, ar.TOPIC_GROUND_TRUTH]):
            if m.topic != ar.TOPIC_WHEELS:
                w.write(m.topic, m.t_ns, m.msg)
                continue
            lb, rb = float(m.msg.lbSpeed), float(m.msg.rbSpeed)
            twist = ((lb + rb) / 2, 0.0, 0.0), (0.0, 0.0, (rb - lb) / ar.TRACK_WIDTH_M)
            w.write(ODOM, m.t_ns, odometry(stamp_ns(m.msg.header), (0, 0, 0), (0, 0, 0, 1), *twist))
    return dst


def aligned_errors(est: Trajectory, ref: Trajectory) -> tuple[np.ndarray, float]:
    """Horizontal error (m) of ``est`` at its stamps inside ``ref``, first common pose aligned.

    ``est``'s pose at the first common stamp is mapped onto ``ref``'s (translation and yaw, the
    no-GPS frame rule); returns the errors and ``ref``'s horizontal path length (m) over the span.
    """
    t = est.t_ns[np.asarray(ref.covers(est.t_ns))]
    e, r = est.at_many(t), ref.at_many(t)
    xe, ye, yaw_e = planar_of(e[0])
    xr, yr, yaw_r = planar_of(r[0])
    c, s = math.cos(yaw_r - yaw_e), math.sin(yaw_r - yaw_e)
    p = (e[:, :2, 3] - [xe, ye]) @ np.array([[c, -s], [s, c]]).T + [xr, yr]
    length = float(np.sum(np.linalg.norm(np.diff(r[:, :2, 3], axis=0), axis=1)))
    return np.linalg.norm(p - r[:, :2, 3], axis=1), length


# ----- the attitude and yaw-rate factors ----------------------------------------------------------
def _numerical_jacobian(f: gtsam.CustomFactor, key: int, x: object, dim: int) -> np.ndarray:
    cols = []
    for i in range(dim):
        d = np.zeros(dim)
        d[i] = 1e-6
        plus, minus = gtsam.Values(), gtsam.Values()
        if isinstance(x, gtsam.Pose3):
            plus.insert(key, x.retract(d))
            minus.insert(key, x.retract(-d))
        else:
            plus.insert(key, gtsam.imuBias.ConstantBias(d[:3], d[3:]))
            minus.insert(key, gtsam.imuBias.ConstantBias(-d[:3], -d[3:]))
        cols.append((f.whitenedError(plus) - f.whitenedError(minus)) / 2e-6)
    return np.array(cols).T


def test_attitude_and_yaw_rate_factors_match_numerical() -> None:
    rng = np.random.default_rng(5)
    x, b = gtsam.symbol("x", 0), gtsam.symbol("b", 0)
    for _ in range(5):
        rot = gtsam.Rot3.Ypr(rng.uniform(-3, 3), rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4))
        pose = gtsam.Pose3(rot, rng.normal(size=3))
        measured = gtsam.Rot3.Ypr(rng.uniform(-3, 3), rng.normal() * 0.1, rng.normal() * 0.1)
        vals = gtsam.Values()
        vals.insert(x, pose)
        f = yaw_factor(x, measured.yaw(), 0.1)
        # the error itself: yaw difference wrapped to (-pi, pi], whitened
        want = math.remainder(rot.yaw() - measured.yaw(), math.tau) / 0.1
        assert f.whitenedError(vals)[0] == pytest.approx(want, abs=1e-9)
        A, _ = f.linearize(vals).jacobian()
        np.testing.assert_allclose(A, _numerical_jacobian(f, x, pose, 6), atol=1e-5)
        f = tilt_factor(x, measured.matrix(), 0.02)
        up = rot.matrix()[2, :2] - measured.matrix()[2, :2]
        np.testing.assert_allclose(f.whitenedError(vals), up / 0.02, atol=1e-9)
        A, _ = f.linearize(vals).jacobian()
        np.testing.assert_allclose(A, _numerical_jacobian(f, x, pose, 6), atol=1e-5)
    # yaw rate: the raw gyro's base yaw rate less the bias's equals the odometry rate
    row = np.array([0.0, 1.0, 0.0])  # base z = IMU y, as robot_localization's mount
    f = yaw_rate_factor(b, row, gyro_rate_rps=0.31, measured_rps=0.30, sigma_rps=0.1, huber_k=0.0)
    bias = gtsam.imuBias.ConstantBias(np.array([0.3, -0.2, 0.1]), np.array([0.5, 0.01, -0.7]))
    vals = gtsam.Values()
    vals.insert(b, bias)
    assert f.whitenedError(vals)[0] == pytest.approx((0.31 - 0.01 - 0.30) / 0.1, abs=1e-9)
    A, _ = f.linearize(vals).jacobian()
    np.testing.assert_allclose(A, [[0, 0, 0, 0, -10.0, 0]], atol=1e-9)
    np.testing.assert_allclose(A, _numerical_jacobian(f, b, bias, 6), atol=1e-5)


# ----- a bag made here: the robot at rest, tilted, facing 0.5 rad -----------------------------------
def _rest_bag(path: Path, orientation: bool, seconds: float = 3.0) -> Path:
    """IMU (100 Hz, mount yaw 0.2 rad) and /odom (20 Hz, zero twist) of a robot at rest.

    base_link is at roll 0.03, pitch -0.05, yaw 0.5 rad in the IMU's reference; its orientation is
    published (covariance >= 0) only when ``orientation``.
    """
    world_R_base = gtsam.Rot3.Ypr(0.5, -0.05, 0.03)
    base_R_imu = gtsam.Rot3.Ypr(0.2, 0.0, 0.0)
    world_R_imu = world_R_base.compose(base_R_imu)
    f = world_R_imu.matrix().T @ np.array([0.0, 0.0, 9.80665])  # specific force at rest
    q = world_R_imu.toQuaternion()
    cov0 = 1e-3 if orientation else -1.0
    with AtomicBagWriter(path) as w:
        for i in range(int(seconds * 100)):
            t = T0 + i * 10_000_000
            imu = msg(
                IMU,
                header=header(t, "imu_link"),
                orientation=msg("geometry_msgs/msg/Quaternion", x=q.x(), y=q.y(), z=q.z(), w=q.w()),
                orientation_covariance=np.r_[cov0, np.zeros(8)],
                angular_velocity=vector3(0.0, 0.0, 0.0),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=vector3(*f),
                linear_acceleration_covariance=np.zeros(9),
            )
            w.write("/imu/data", t, imu)
            if i % 5 == 0:
                w.write(ODOM, t + 1_000_000, odometry(t + 1_000_000, (0, 0, 0), (0, 0, 0, 1)))
    return path


REST = (
    "sensors=odometry_imu",
    "sensors.imu.base_rpy_imu_rad=[0.0,0.0,0.2]",
    "sensors.imu.orientation_tilt_sigma_rad=0.01",
)


@pytest.mark.parametrize("use_orientation", [False, True])
def test_start_without_gps_defines_the_frame(tmp_path: Path, use_orientation: bool) -> None:
    bag = _rest_bag(tmp_path / "rest.bag", orientation=True)
    cfg = localize_cfg(*REST, f"sensors.imu.use_orientation={str(use_orientation).lower()}")
    samples, parser = read_samples(bag, cfg.sensors, progress=False)
    res = localize_samples(samples, parser, cfg.sensors, cfg.estimator, "batch")
    kind = "first_pose_imu_orientation" if use_orientation else "first_pose_initial_heading"
    assert res.frame[0] == kind and res.origin_lla is None and res.outages == []
    T = res.trajectory.world_T_base
    # origin at the first pose, and the robot at rest stays there
    assert np.abs(T[:, :3, 3]).max() <= 0.01
    # roll and pitch from gravity; yaw 0, or the IMU's through its mount (0.5 rad)
    ypr = gtsam.Rot3(T[0, :3, :3]).ypr()
    want_yaw = 0.5 if use_orientation else 0.0
    np.testing.assert_allclose(ypr, [want_yaw, -0.05, 0.03], atol=2e-3)
    ypr_last = gtsam.Rot3(T[-1, :3, :3]).ypr()
    np.testing.assert_allclose(ypr_last, [want_yaw, -0.05, 0.03], atol=2e-3)


def test_orientation_asked_of_an_imu_without_one_is_refused(tmp_path: Path) -> None:
    bag = _rest_bag(tmp_path / "rest.bag", orientation=False)
    cfg = localize_cfg(*REST, "sensors.imu.use_orientation=true")
    with pytest.raises(TwopointError, match=r"/imu/data has an orientation.*use_orientation=false"):
        read_samples(bag, cfg.sensors, progress=False)


# ----- topic mistakes -------------------------------------------------------------------------------
@pytest.mark.parametrize("key", ["gps", "odometry", "imu", "wheel"])
def test_empty_topic_name_is_refused_with_its_key(key: str) -> None:
    cfg = localize_cfg("sensors=odometry_imu", f"sensors.topics.{key}=")
    with pytest.raises(TwopointError, match=rf"^sensors\.topics\.{key}: empty topic name"):
        MessageParser(cfg.sensors)


def test_empty_gps_topic_is_one_line_exit_2(tmp_path: Path) -> None:
    bag = _rest_bag(tmp_path / "rest.bag", orientation=False)
    out = tmp_path / "out" / "est"
    args = [f"bag={bag}", f"out={out}", "sensors=odometry_imu", "sensors.topics.gps="]
    r = twopoint(None, "localize", *args)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == [
        "twopoint localize: error: sensors.topics.gps: empty topic name; give a topic (null: no GPS)"
    ]
    assert not out.parent.exists()


def test_topic_of_another_type_is_refused_by_name(tmp_path: Path) -> None:
    bag = _rest_bag(tmp_path / "rest.bag", orientation=False)
    cfg = localize_cfg("sensors=odometry_imu", f"sensors.topics.gps={ODOM}")
    want = r"sensors\.topics\.gps=/odom: the topic carries nav_msgs/msg/Odometry, expected sensor_msgs/msg/NavSatFix"
    with pytest.raises(TwopointError, match=rf"^{bag}: {want}"):
        read_samples(bag, cfg.sensors, progress=False)
    # the online estimator's parser refuses the first such message the same way
    parser = MessageParser(cfg.sensors)
    with pytest.raises(TwopointError, match=rf"^{want}"):
        parser.parse(ODOM, T0, odometry(T0, (0, 0, 0), (0, 0, 0, 1)))
    # an IMU topic pointed at the odometry: named by its key too
    cfg = localize_cfg("sensors=odometry_imu", f"sensors.topics.imu={ODOM}")
    with pytest.raises(TwopointError, match=r"sensors\.topics\.imu=/odom: the topic carries nav"):
        read_samples(bag, cfg.sensors, progress=False)


def test_without_gps_the_odometry_topic_is_required(tmp_path: Path) -> None:
    bag = _rest_bag(tmp_path / "rest.bag", orientation=False)
    cfg = localize_cfg("sensors=odometry_imu", "sensors.topics.odometry=/x/odom")
    with pytest.raises(TwopointError, match=r"missing topic\(s\) /x/odom .*the bag has: /imu/data"):
        read_samples(bag, cfg.sensors, progress=False)
    # the yaw rate exists only in an Odometry twist
    cfg = localize_cfg("sensors.wheel.yaw_rate_sigma_rps=0.1")
    with pytest.raises(TwopointError, match=r"yaw_rate_sigma_rps > 0 needs a nav_msgs/Odometry"):
        MessageParser(cfg.sensors)


# ----- a simulated IMU + /odom bag ------------------------------------------------------------------
# (world, limit as % of the distance for the final and the largest error); the field world's line
# (3 %) joins this list when that world exists
WORLDS = [("ideal", 1.0)]


@pytest.mark.parametrize(("world", "limit_pct"), WORLDS)
def test_sim_imu_and_odometry_dead_reckon(
    sim_bag, tmp_path: Path, world: str, limit_pct: float
) -> None:  # type: ignore[no-untyped-def]
    src = sim_bag("solo", None, 1, camera__enabled=False, laps=1, world=world)
    bag = odometry_bag(src, tmp_path / "odom.bag")
    assert set(bag_topics(bag)) == {ar.TOPIC_IMU, ODOM, ar.TOPIC_GROUND_TRUTH}
    overrides = ("sensors=odometry_imu", f"sensors.topics.imu={ar.TOPIC_IMU}")
    stem = tmp_path / "dr"
    cfg = localize_cfg(f"bag={bag}", f"out={stem}", *overrides)
    rep = localize_cmd.run(cfg)
    j = json.loads(stem.with_suffix(".json").read_text())
    assert j["frame"] == rep["frame"] == "first_pose_initial_heading"
    assert j["enu_origin_lla"] is None and j["gps_fixes_used"] == 0 and j["outages_s"] == []
    est = read_tum(stem.with_suffix(".tum"))
    x, y, yaw = planar_of(est.world_T_base[0])
    assert abs(x) < 0.005 and abs(y) < 0.005 and abs(yaw) < 0.005  # origin at the first pose
    gt = read_ground_truth(bag)
    err, length = aligned_errors(est, gt)
    assert length > 50.0
    final_pct, max_pct = 100 * err[-1] / length, 100 * err.max() / length
    # the online pass (what the car would run) within the same limit
    samples, parser = read_samples(bag, cfg.sensors, progress=False)
    online = localize_samples(samples, parser, cfg.sensors, cfg.estimator, "online")
    err_online, _ = aligned_errors(online.trajectory, gt)
    print(
        f"\nsim {world} IMU + /odom over {length:.1f} m: batch final {err[-1]:.3f} m "
        f"({final_pct:.2f} %), max {err.max():.3f} m ({max_pct:.2f} %); online final "
        f"{100 * err_online[-1] / length:.2f} %, max {100 * err_online.max() / length:.2f} %"
    )
    assert final_pct <= limit_pct and max_pct <= limit_pct, (final_pct, max_pct, length)
    assert 100 * err_online.max() / length <= limit_pct


# ----- the real bag, its GPS topic withheld ----------------------------------------------------------
@pytest.mark.skipif(not REAL_BAG.is_file(), reason=NO_REAL_BAG)
def test_real_bag_without_gps_against_the_all_gps_track(
    real_all_gps: LocalizationResult, real_no_gps: tuple[dict, Path]
) -> None:
    cfg = localize_cfg("sensors=robot_localization", "sensors.topics.gps=null")
    assert "/fix" not in MessageParser(cfg.sensors).topics  # withheld: the topic is not read
    rep, stem = real_no_gps
    assert rep["frame"] == "first_pose_initial_heading" and rep["enu_origin_lla"] is None
    assert rep["gps_fixes_used"] == rep["gps_fixes_no_fix"] == rep["gps_fixes_rejected"] == 0
    est = read_tum(stem.with_suffix(".tum"))
    assert np.abs(est.world_T_base[0, :2, 3]).max() < 0.01
    err, length = aligned_errors(est, real_all_gps.trajectory)
    print(
        f"\nreal bag, GPS withheld: final {err[-1]:.2f} m = {100 * err[-1] / length:.2f} % of "
        f"{length:.1f} m, max {err.max():.2f} m"
    )
    assert 330.0 < length < 380.0  # measured 353.7 m
    # measured 11.0 m = 3.1 % (without the odometry's yaw rate 143.7 m = 40.6 %)
    assert 100 * err[-1] / length <= 5.0, (err[-1], length)


@pytest.mark.skipif(not REAL_BAG.is_file(), reason=NO_REAL_BAG)
def test_real_bag_without_gps_with_the_imu_orientation(real_all_gps: LocalizationResult) -> None:
    cfg = localize_cfg(
        "sensors=robot_localization", "sensors.topics.gps=null", "sensors.imu.use_orientation=true"
    )
    samples, parser = read_samples(REAL_BAG, cfg.sensors, progress=False)
    res = localize_samples(samples, parser, cfg.sensors, cfg.estimator, "batch")
    assert res.frame[0] == "first_pose_imu_orientation"
    tr = res.trajectory
    # the axes are the IMU's reference: on average the yaw is the IMU's own (through the mount);
    # measured mean -0.35 deg, RMS 9.5 deg (the initial-heading frame: mean 4.8, RMS 15.1 deg)
    est = res.estimator
    assert est is not None
    dev = []
    for s in samples[::10]:
        if isinstance(s, ImuSample) and s.orientation is not None and tr.covers(s.t_ns):
            own = est.model.base_attitude(s.orientation)
            yaw = planar_of(tr.at(s.t_ns))[2]
            dev.append(math.remainder(yaw - math.atan2(own[1, 0], own[0, 0]), math.tau))
    dev_deg = np.degrees(dev)
    assert len(dev) > 1000 and abs(dev_deg.mean()) <= 1.0, dev_deg.mean()
    assert np.sqrt(np.mean(dev_deg**2)) <= 12.0
    # robot_localization's EKF, same frame rule: measured 15 m apart at the end (the initial-heading
    # frame's end point is 63 m from it)
    assert math.dist(tr.world_T_base[-1, :2, 3], RL_FINAL_XY_M) <= 20.0
    # the magnetometer yaw wanders 40 deg against the GPS track: measured 65.3 m = 18.5 %
    err, length = aligned_errors(tr, real_all_gps.trajectory)
    print(
        f"\nreal bag, GPS withheld, IMU orientation: final {err[-1]:.2f} m = "
        f"{100 * err[-1] / length:.2f} % of {length:.1f} m; end point "
        f"{math.dist(tr.world_T_base[-1, :2, 3], RL_FINAL_XY_M):.1f} m from robot_localization's; "
        f"yaw - IMU's yaw: mean {dev_deg.mean():.2f} deg, RMS {np.sqrt(np.mean(dev_deg**2)):.1f}"
    )
    assert 100 * err[-1] / length <= 25.0, (err[-1], length)


@pytest.mark.parametrize(("world", "limit_pct"), [("ideal", 1.0), ("field", 3.0)])
def test_sim_native_odom_without_gps(sim_bag, tmp_path: Path, world: str, limit_pct: float) -> None:  # type: ignore[no-untyped-def]
    """The simulator's own /odom (a wheel controller's twist from the Hall sensors) and the IMU,
    no GPS topic at all: dead reckoning within ``limit_pct`` of the distance travelled."""
    bag = sim_bag(
        "solo",
        None,
        1,
        camera__enabled=False,
        laps=1,
        world=world,
        wheels__odometry_topic=ODOM,
        gps__rate_hz=0,
    )
    assert ar.TOPIC_GPS not in bag_topics(bag) and ODOM in bag_topics(bag)
    stem = tmp_path / "dr"
    cfg = localize_cfg(
        f"bag={bag}", f"out={stem}", "sensors=odometry_imu", f"sensors.topics.imu={ar.TOPIC_IMU}"
    )
    localize_cmd.run(cfg)
    err, length = aligned_errors(read_tum(stem.with_suffix(".tum")), read_ground_truth(bag))
    final_pct, max_pct = 100 * err[-1] / length, 100 * err.max() / length
    print(
        f"\nsim {world} native /odom over {length:.1f} m: final {final_pct:.2f} %, max {max_pct:.2f} %"
    )
    assert length > 50.0
    assert final_pct <= limit_pct and max_pct <= limit_pct, (final_pct, max_pct)
