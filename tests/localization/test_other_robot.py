"""A robot that is not AutoRally (issue 17): bag slicing, dead reckoning, the fused estimate's floor.

The bags come from ``twopoint.sim.other_robot``: a skid-steer robot whose IMU is mounted rotated
(tf roll +90 deg, yaw -90 deg, as the Husky's) and offset, whose accelerometer is 30 times noisier
than its covariance says, whose odometry carries its controller's fixed covariance. Before the
fixes the fused no-GPS estimate on such a bag (mount given) ended 7.2 m off on 82 m where dead
reckoning ended 0.22 m (the config's accelerometer density 0.003 trusted over the odometry); the
mount not given, 85 m. Measured after them: benchmarks/bench_other_robot.py, BENCHMARKS.md.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import twopoint
from rosbags.highlevel import AnyReader

from twopoint.bags import slice_bag
from twopoint.config import compose
from twopoint.localization.dead_reckoning import dead_reckon
from twopoint.localization.evaluate import first_pose_drift
from twopoint.localization.mounting import resolve_mounting
from twopoint.localization.pipeline import LocalizationResult, localize_samples, read_samples
from twopoint.poses import Trajectory, read_ground_truth, read_tum, rpy_matrix
from twopoint.sim.other_robot import OtherRobotConfig, simulate_other_robot

REAL_BAG = Path(__file__).resolve().parents[3] / "shared" / "data" / "robot_localization_test1.bag"
TRUE_RPY = [math.pi / 2, 0.0, -math.pi / 2]
MOUNT = [f"sensors.imu.base_rpy_imu_rad=[{TRUE_RPY[0]},0,{TRUE_RPY[2]}]"]
BASE = [
    "sensors=odometry_imu",
    "sensors.topics.odometry=/odom",
    "sensors.imu.base_p_imu_m=[0.12,-0.08,0.25]",
]


@pytest.fixture(scope="module")
def robot_bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """30 s bags, seed 2: starting at rest, and in motion (the latter also sliced 7.5 s in)."""
    d = tmp_path_factory.mktemp("other_robot")
    out = {}
    for start in ("rest", "motion"):
        out[start] = simulate_other_robot(
            OtherRobotConfig(seed=2, duration_s=30.0, start=start), d / f"{start}.bag"
        )
    slice_bag(out["motion"], d / "sliced.bag", 7.5)
    out["sliced"] = d / "sliced.bag"
    return out


def _cfg(*over: str):  # type: ignore[no-untyped-def]
    return compose("localize", ["bag=x", "out=y", "estimator.progress=false", *BASE, *over])


# ----- bag slice ---------------------------------------------------------------------------------
def test_bag_slice_keeps_connections_bytes_and_order(
    robot_bags: dict[str, Path], tmp_path: Path
) -> None:
    src, out = robot_bags["motion"], tmp_path / "cut.bag"
    r = twopoint(
        None,
        "bag",
        "slice",
        f"bag={src}",
        "start_s=10",
        "end_s=12.5",
        "drop_topics=[/ground_truth/state]",
        f"out={out}",
    )
    assert r.returncode == 0, r.stderr
    with AnyReader([src]) as a, AnyReader([out]) as b:
        t0 = a.start_time
        want = [
            (c.topic, t, raw)
            for c, t, raw in a.messages()
            if c.topic != "/ground_truth/state" and t0 + 10e9 <= t <= t0 + 12.5e9
        ]
        got = [(c.topic, t, raw) for c, t, raw in b.messages()]
        assert got == want and len(got) == 251 + 126  # 100 Hz IMU, 50 Hz odometry, ends kept
        conns = {c.topic: (c.msgtype, c.digest, c.msgdef.data) for c in a.connections}
        for c in b.connections:
            assert (c.msgtype, c.digest, c.msgdef.data) == conns[c.topic]
        assert {c.topic for c in b.connections} == {"/imu/data", "/odom"}
        for c, _, raw in b.messages():
            b.deserialize(raw, c.msgtype)


def test_bag_slice_bad_input_is_one_line_and_writes_nothing(
    robot_bags: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "cut.bag"
    for args, what in (
        (["start_s=5", "drop_topics=[/nope]"], "/nope"),
        (["start_s=500"], "past the bag's end"),
        (["start_s=5", "end_s=2"], "end_s=2"),
    ):
        r = twopoint(None, "bag", "slice", f"bag={robot_bags['rest']}", f"out={out}", *args)
        assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
        assert r.stderr.startswith("twopoint bag slice: error:") and what in r.stderr, r.stderr
        assert not out.exists() and not list(tmp_path.iterdir())


# ----- mounting, dead reckoning --------------------------------------------------------------------
def test_mounting_is_estimated_from_gravity_and_motion(robot_bags: dict[str, Path]) -> None:
    for start in ("rest", "motion"):
        cfg = _cfg()
        samples, _ = read_samples(robot_bags[start], cfg.sensors, progress=False)
        _, m = resolve_mounting(samples, cfg.sensors)
        assert m.source == "estimated" and m.yaw_from == "motion"
        assert m.at_rest == (start == "rest")
        err = rpy_matrix(TRUE_RPY).T @ m.base_R_imu
        angle = math.degrees(math.acos(np.clip((np.trace(err) - 1) / 2, -1, 1)))
        # gravity at rest gives roll, pitch to the accelerometer bias (0.08 m/s^2 ~ 0.5 deg)
        assert angle <= 1.5, (start, angle)


def test_dead_reckoning_command(robot_bags: dict[str, Path], tmp_path: Path) -> None:
    stem = tmp_path / "dr"
    r = twopoint(
        None,
        "localize",
        "mode=dead_reckoning",
        f"bag={robot_bags['rest']}",
        f"out={stem}",
        "estimator.progress=false",
        *BASE,
        "sensors.imu.use_orientation=true",
    )
    assert r.returncode == 0, r.stderr
    assert "IMU mounting not given" in r.stderr and "at rest" in r.stderr
    rep = json.loads(stem.with_suffix(".json").read_text())
    assert rep["mode"] == "dead_reckoning" and rep["attitude_source"] == "imu_orientation"
    assert rep["imu_mounting"]["source"] == "estimated"
    est = read_tum(stem.with_suffix(".tum"))
    assert len(est) == len(list(AnyReader([stem.with_suffix(".bag")]).__enter__().messages()))
    err, path = first_pose_drift(est, read_ground_truth(robot_bags["rest"]), align_yaw=False)
    assert path > 25.0 and err / path <= 0.01, (err, path)


# ----- the fused estimate ---------------------------------------------------------------------------
def _fused_and_dr(bag: Path, *over: str) -> tuple[LocalizationResult, Trajectory]:
    cfg = _cfg(*MOUNT, *over)
    samples, parser = read_samples(bag, cfg.sensors, progress=False)
    sensors, m = resolve_mounting(samples, cfg.sensors)
    dr = dead_reckon(samples, sensors, m).trajectory
    return localize_samples(samples, parser, cfg.sensors, cfg.estimator, "batch"), dr


@pytest.mark.parametrize("use_orientation", [True, False])
def test_fused_without_gps_is_never_worse_than_dead_reckoning(
    robot_bags: dict[str, Path], use_orientation: bool
) -> None:
    """The sliced bag (starts at 1.5 m/s): fused <= DR + 10 % + 0.05 m; drift <= 1 % / 3 %."""
    bag = robot_bags["sliced"]
    res, dr = _fused_and_dr(bag, f"sensors.imu.use_orientation={str(use_orientation).lower()}")
    gt = read_ground_truth(bag)
    f_fu, path = first_pose_drift(res.trajectory, gt, not use_orientation)
    f_dr, _ = first_pose_drift(dr, gt, not use_orientation)
    print(
        f"\nsliced other robot, orientation {use_orientation}: fused {f_fu:.3f} m, DR {f_dr:.3f} m of {path:.1f} m"
    )
    assert f_fu <= 1.1 * f_dr + 0.05, (f_fu, f_dr)
    assert 100 * f_fu / path <= (1.0 if use_orientation else 3.0), (f_fu, path)
    # the first state's velocity is the odometry's, not an assumed rest
    v0 = np.linalg.norm(res.trajectory.velocity_world[0, :2])
    assert abs(v0 - np.linalg.norm(gt.velocity_world[0, :2])) < 0.1, v0
    # the sigmas: the accelerometer's stated covariance is 30x optimistic; the bag says so
    s = res.sigmas
    assert s["imu.accel_sigma"]["source"] == "measured_on_bag"
    assert 0.02 < s["imu.accel_sigma"]["value"] < 0.04, s["imu.accel_sigma"]
    assert s["wheel.sigma_forward_mps"]["source"] == "message_covariance"
    assert math.isclose(s["wheel.sigma_forward_mps"]["value"], math.sqrt(1e-3))
    assert s["wheel.sigma_vertical_mps"]["source"] == "config"  # 1e6: "unknown"
    odo = res.residuals["odometry"]
    assert odo["rms_sigmas"][0] < 1.0 and odo["disagreement_episodes"] == 0 and not res.warnings
    assert "accelerometer" in res.residuals


def test_config_overrides_the_covariances(robot_bags: dict[str, Path]) -> None:
    cfg = _cfg(
        *MOUNT,
        "sensors.imu.use_covariance=false",
        "sensors.imu.noise_floor_from_data=false",
        "sensors.wheel.use_covariance=false",
        "sensors.wheel.sigma_forward_mps=0.07",
    )
    samples, parser = read_samples(robot_bags["sliced"], cfg.sensors, progress=False)
    from twopoint.localization.noise import resolve_noise

    _, rep = resolve_noise(samples, parser, cfg.sensors)
    assert rep["imu.accel_sigma"] == {
        "value": 0.003,
        "source": "config",
        "axes": [0.003, 0.003, 0.003],
        "config": 0.003,
        "message": rep["imu.accel_sigma"]["message"],
        "measured": rep["imu.accel_sigma"]["measured"],
    }
    assert rep["wheel.sigma_forward_mps"] == {"value": 0.07, "source": "config"}


def test_wrong_mount_is_flagged_in_one_warning_line(
    robot_bags: dict[str, Path], tmp_path: Path
) -> None:
    """The Jackal failure: the mount given as base_link axes (it is rotated) and the config's
    accelerometer density (10x too small) trusted over the odometry: the estimate runs away from
    the odometry, and the command says so in one line."""
    stem = tmp_path / "wrong"
    r = twopoint(
        None,
        "localize",
        f"bag={robot_bags['sliced']}",
        f"out={stem}",
        "estimator.progress=false",
        *BASE,
        "sensors.imu.base_rpy_imu_rad=[0,0,0]",
        "sensors.imu.use_covariance=false",
        "sensors.imu.noise_floor_from_data=false",
        "sensors.wheel.use_covariance=false",
    )
    assert r.returncode == 0, r.stderr
    lines = [x for x in r.stderr.splitlines() if "warning" in x]
    assert len(lines) == 1 and "fused velocity and odometry disagree" in lines[0], r.stderr
    rep = json.loads(stem.with_suffix(".json").read_text())
    assert rep["residuals"]["odometry"]["disagreement_episodes"] >= 1 and rep["warnings"] == [
        lines[0].split("warning: ")[1]
    ]


# ----- the real Husky bag, GPS withheld --------------------------------------------------------------
@pytest.mark.skipif(not REAL_BAG.is_file(), reason=f"real data not present at {REAL_BAG}")
def test_real_bag_without_gps_is_never_worse_than_dead_reckoning(
    real_all_gps: LocalizationResult, real_no_gps: tuple[dict, Path]
) -> None:
    cfg = compose(
        "localize",
        [
            "bag=x",
            "out=y",
            "estimator.progress=false",
            "sensors=robot_localization",
            "sensors.topics.gps=null",
        ],
    )
    samples, _ = read_samples(REAL_BAG, cfg.sensors, progress=False)
    fused = read_tum(real_no_gps[1].with_suffix(".tum"))  # the command's withheld-GPS run
    sensors, m = resolve_mounting(samples, cfg.sensors)
    dr = dead_reckon(samples, sensors, m).trajectory
    ref = real_all_gps.trajectory
    f_fu, path = first_pose_drift(fused, ref, True)
    f_dr, _ = first_pose_drift(dr, ref, True)
    print(f"\nHusky, GPS withheld: fused {f_fu:.2f} m, DR {f_dr:.2f} m of {path:.1f} m")
    assert f_fu <= 1.1 * f_dr + 0.05, (f_fu, f_dr)
