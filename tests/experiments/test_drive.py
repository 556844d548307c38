"""Closed loop: the simulated car driven by the TPVDCM (and the baselines), short real runs."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import twopoint
from leak_helpers import reachable_sim_objects

from twopoint.bags import bag_topics, read_messages
from twopoint.config import compose
from twopoint.experiments.drive import DriveConfig, drive
from twopoint.sim.tracks import paper_oval
from twopoint.track import Track


def drive_config(**fields: object) -> DriveConfig:
    """configs/drive.yaml as the CLI composes it, with ``controller=`` picked and fields set."""
    controller = str(fields.pop("controller", "tpvdcm"))
    world = str(fields.pop("world", "ideal"))
    cfg = compose("drive", [f"controller={controller}", f"world={world}"])
    for k, v in fields.items():
        setattr(cfg, k, v)
    return cfg


def gt_pose_config(out: Path, **fields: object) -> DriveConfig:
    """A quick drive on the ground-truth pose (debug), no bag, no progress bar: for tests of the
    control loop itself; ``centerline`` defaults to the true track."""
    fields.setdefault("centerline", "truth")
    return drive_config(
        pose_source="ground_truth", out=str(out), progress=False, write_bag=False, **fields
    )


def _offset_centerline(tmp_path: Path, lateral_m: float) -> str:
    """The true oval's centerline moved ``lateral_m`` to the left (inside), as a CSV."""
    tr = paper_oval()
    shifted = Track(tr.offset_point(tr.s_m, lateral_m), 3.0, name="shifted")
    path = tmp_path / f"shifted_{lateral_m}.csv"
    shifted.to_csv(path)
    return str(path)


def test_online_drive_writes_outputs_and_stays_on_track(tmp_path: Path) -> None:
    """20 s with the online localizer in the loop: files, bag topics, sane figures."""
    cfg = drive_config(duration_s=20.0, centerline="truth", out=str(tmp_path / "d"), progress=False)
    o = drive(cfg)
    m = o.metrics
    assert m.boundary_contacts == 0
    assert m.mean_abs_lateral_error_m < 0.35
    assert m.mean_speed_mps == pytest.approx(4.0, abs=0.4)
    data = json.loads((tmp_path / "d" / "metrics.json").read_text())
    for key in (
        "mean_abs_lateral_error_m",
        "std_abs_lateral_error_m",
        "max_abs_lateral_error_m",
        "boundary_contacts",
        "lap_times_s",
    ):
        assert key in data
    assert data["pose_source"] == "online" and data["pose_error_rms_m"] < 0.2
    assert 0.0 < data["pose_age_max_s"] <= 0.0051  # features from a pose up to the last IMU msg
    for f in ("trajectory.png", "signals.png", "trace.csv", "run.bag"):
        assert (tmp_path / "d" / f).stat().st_size > 1000
    topics = bag_topics(tmp_path / "d" / "run.bag")
    assert {"/tpvdcm/chassisCommand", "/pose_estimate", "/imu/imu", "/ground_truth/state"} <= set(
        topics
    )
    steer = [
        mm.msg.steering
        for mm in read_messages(tmp_path / "d" / "run.bag", ["/tpvdcm/chassisCommand"])
    ]
    assert len(steer) == pytest.approx(20.0 * 40, abs=2)
    assert min(steer) < -0.05  # CCW laps turn left: negative AutoRally steering
    tr = o.result.trace
    drv = tr.array("driving") > 0
    assert np.nanmean(tr.array("theta_far_rad")[drv]) > 0  # the far point is left in a CCW lap


def test_features_follow_the_given_centerline_not_the_true_track(tmp_path: Path) -> None:
    """A centerline surveyed 0.4 m inside: the car drives ~0.4 m inside the true centerline."""
    base = drive(gt_pose_config(tmp_path / "a", duration_s=18.0))
    moved = drive(
        gt_pose_config(
            tmp_path / "b", duration_s=18.0, centerline=_offset_centerline(tmp_path, 0.4)
        )
    )
    shift = moved.metrics.mean_lateral_error_m - base.metrics.mean_lateral_error_m
    assert shift == pytest.approx(0.4, abs=0.08)


@pytest.mark.parametrize("controller", ["pure_pursuit", "stanley"])
def test_baselines_drive_a_lap(tmp_path: Path, controller: str) -> None:
    o = drive(gt_pose_config(tmp_path / controller, controller=controller, laps=1))
    assert o.metrics.laps_completed == 1
    assert o.metrics.boundary_contacts == 0
    assert o.metrics.mean_abs_lateral_error_m < 0.2


def test_noise_and_dropped_frames_keep_the_car_on_track(tmp_path: Path) -> None:
    cfg = gt_pose_config(tmp_path / "n", laps=1)
    cfg.perturb.noise_deg, cfg.perturb.drop_fraction = 1.0, 0.1
    o = drive(cfg)
    assert o.metrics.boundary_contacts == 0
    assert o.metrics.min_clearance_m > 0.2
    # the noise reached the controller: the logged angles are rougher than in a clean run
    near = o.result.trace.array("theta_near_rad")
    assert np.nanstd(np.diff(near[np.isfinite(near)])) > np.radians(0.5)


def test_bad_mode_is_a_one_line_error(tmp_path: Path) -> None:
    r = twopoint(None, "drive", "mode=costmap", f"out={tmp_path}", timeout=60)
    assert r.returncode == 2
    assert "mode=costmap" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_without_a_centerline_the_drive_surveys_one_first(tmp_path: Path) -> None:
    """centerline= empty: a survey lap is simulated and localised; the features use its CSV."""
    o = drive(
        drive_config(duration_s=12.0, out=str(tmp_path / "s"), progress=False, write_bag=False)
    )
    csv_path = tmp_path / "s" / "survey" / "centerline.csv"
    assert o.centerline_source == str(csv_path) and csv_path.stat().st_size > 1000
    surveyed = Track.from_csv(csv_path)
    assert np.abs(paper_oval().project(surveyed.xy_m).lateral_m).mean() < 0.05
    assert o.metrics.boundary_contacts == 0 and o.metrics.mean_abs_lateral_error_m < 0.3


def _stack_and_run(tmp_path: Path, to_car: bool) -> tuple[object, list[tuple[float, float]]]:
    from twopoint.experiments.drive import build_stack
    from twopoint.experiments.loop import run_loop

    cfg = drive_config(
        duration_s=10.0, centerline="truth", progress=False, write_bag=False, world="field"
    )
    cfg.ground_truth_to_car = to_car
    track = paper_oval()
    stack = build_stack(cfg, track)
    res = run_loop(track, stack, cfg, cfg, cfg.seed)
    return stack, [(c.steering, c.throttle) for c in res.commands]


def test_commands_do_not_depend_on_the_ground_truth_topic(tmp_path: Path) -> None:
    """The car-side stack sees only the car's messages: handing it /ground_truth/state as well
    changes no command of a run (online localizer in the loop, 10 s, 400 ticks)."""
    _, without = _stack_and_run(tmp_path, to_car=False)
    stack, with_gt = _stack_and_run(tmp_path, to_car=True)
    assert len(without) == 400 and any(abs(s) > 0.05 for s, _ in without)
    assert with_gt == without


def test_car_side_stack_holds_no_simulator_object(tmp_path: Path) -> None:
    """After a whole run, nothing reachable from the stack is an object of twopoint.sim."""
    stack, _ = _stack_and_run(tmp_path, to_car=False)
    sim_objects, visited = reachable_sim_objects(stack)
    assert visited > 50  # the walk did reach into the stack (controller, estimator, configs)
    assert sim_objects == []


def _cli(tmp_path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return twopoint(tmp_path, "drive", *args, timeout=300)


def test_a_refused_input_leaves_no_output_directory(tmp_path: Path) -> None:
    r = _cli(tmp_path, f"centerline={tmp_path / 'missing.csv'}", f"out={tmp_path / 'o'}")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "missing.csv" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


def test_leaving_the_track_is_a_failed_run(tmp_path: Path) -> None:
    """speed=100 m/s cannot hold the curve: one line naming the contacts, non-zero exit."""
    r = _cli(
        tmp_path,
        "speed=100",
        "duration_s=8",
        "centerline=truth",
        "pose_source=ground_truth",
        "write_bag=false",
        "progress=false",
        f"out={tmp_path / 'fast'}",
    )
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "boundary contact" in lines[0] and "Traceback" not in r.stderr
    data = json.loads((tmp_path / "fast" / "metrics.json").read_text())
    assert data["boundary_contacts"] > 0  # the outputs stay for a look at what happened


def test_a_vehicle_file_is_the_car_sides_model(tmp_path: Path) -> None:
    """vehicle_file= (twopoint calibrate vehicle's overrides) reaches the car-side stack: a
    linkage that steers 20 mrad left at a zero command is steered right by the map (each command
    about 0.02 rad / 21 deg = 0.055 further right at first), the assumed delay is the file's."""
    cal = tmp_path / "vehicle.yaml"
    cal.write_text("steering_offset_rad: 0.02\nactuation_delay_s: 0.07\n")
    runs = {}
    for name, extra in (("nominal", {}), ("calibrated", {"vehicle_file": str(cal)})):
        o = drive(gt_pose_config(tmp_path / name, duration_s=3.0, **extra))
        runs[name] = o.result.trace.array("steering")[o.result.trace.array("driving") > 0]
        report = json.loads((tmp_path / name / "metrics.json").read_text())
        assert report["vehicle_file"] == extra.get("vehicle_file", "")
        assert report["assumed_actuation_delay_s"] == (0.07 if extra else 0.04)
    first = slice(0, 10)  # the first 0.25 s of driving, before the loop answers the offset
    shift = float(np.mean(runs["calibrated"][first] - runs["nominal"][first]))
    assert 0.04 < shift < 0.07, shift


def test_a_vehicle_file_is_refused_in_the_vision_modes_and_when_bad(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("steering_gain: 1.1\nwheel_radius_m: 0.1\n")
    r = _cli(tmp_path, "mode=lanecost", "bundle=b", f"vehicle_file={bad}", f"out={tmp_path / 'o'}")
    assert r.returncode == 2 and "vehicle_file=" in r.stderr and "bundle build" in r.stderr
    r = _cli(tmp_path, f"vehicle_file={bad}", "duration_s=2", f"out={tmp_path / 'o'}")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "bad.yaml" in r.stderr and "wheel_radius_m" in r.stderr
    assert not (tmp_path / "o").exists()
