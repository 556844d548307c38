"""``twopoint demo`` end to end, shortened (1 drive lap, no baselines), through the CLI."""

from __future__ import annotations

import csv
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import error_line, twopoint
from yolo_helpers import micro_cfg

from twopoint.control.vehicle_model import load_vehicle_overrides
from twopoint.deploy.bundle import load_bundle
from twopoint.sim.tracks import load_track


def _mean_abs_lateral_error(trace: Path) -> float:
    """Mean |lateral offset| of base_link from paper_oval's true centerline over the driven ticks
    of a drive's ``trace.csv``."""
    with trace.open() as f:
        rows = [r for r in csv.DictReader(f) if r["driving"] == "1"]
    xy = np.array([[float(r["x_m"]), float(r["y_m"])] for r in rows])
    return float(np.abs(load_track("paper_oval").project(xy).lateral_m).mean())


def _demo(tmp_path: Path, *overrides: str) -> subprocess.CompletedProcess[str]:
    return twopoint(
        None, "demo", f"out={tmp_path}", "progress=false", "survey_laps=1", *overrides, timeout=300
    )


def test_demo_runs_every_stage_and_writes_the_report(tmp_path: Path) -> None:
    r = _demo(tmp_path / "d", "laps=1", "baselines=[]", "vision=false")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    last = r.stdout.strip().splitlines()[-1]
    assert last.startswith("twopoint demo: ok")
    report = (tmp_path / "d" / "report.md").read_text()
    metrics = json.loads((tmp_path / "d" / "drive_tpvdcm" / "metrics.json").read_text())
    # our figure recomputed from the run's own per-tick log against the true track, not the
    # paper's constants the report template prints: a wrong metric or a stale report fails
    ours = _mean_abs_lateral_error(tmp_path / "d" / "drive_tpvdcm" / "trace.csv")
    assert ours == pytest.approx(metrics["mean_abs_lateral_error_m"], abs=1e-5)
    assert f"{ours:.4f}" in report and f"{ours:.4f}" in last
    assert metrics["centerline"].endswith("survey/centerline.csv")  # the surveyed one was used
    assert metrics["laps_completed"] == 1 and metrics["boundary_contacts"] == 0
    assert metrics["mean_abs_lateral_error_m"] < 0.3
    for png in ("trajectory.png", "signals.png"):
        assert (tmp_path / "d" / "drive_tpvdcm" / png).stat().st_size > 1000
        assert f"drive_tpvdcm/{png}" in report
    assert (
        "camera is off in experiment 1" in report and "World `field`" in report
    )  # the default world
    assert "FAILED" not in report


def test_demo_refuses_a_corpus_without_follow_runs(tmp_path: Path) -> None:
    r = twopoint(None, "demo", f"out={tmp_path / 'd'}", "corpus_scenarios=[solo]", timeout=120)
    assert "corpus_scenarios=['solo']: follow and optionally solo" in error_line(r, "demo")
    assert not (tmp_path / "d").exists()
    r = twopoint(None, "demo", f"out={tmp_path / 'd'}", "corpus_appearances=[heldout_low_sun]")
    assert "corpus_appearances: heldout_low_sun is held out" in error_line(r, "demo")
    assert not (tmp_path / "d").exists()


def test_demo_reports_a_failed_stage_and_exits_nonzero(tmp_path: Path) -> None:
    r = _demo(tmp_path / "bad", f"track={tmp_path / 'missing.csv'}", "baselines=[]", "vision=false")
    assert r.returncode != 0
    assert "FAILED" in r.stdout.strip().splitlines()[-1]
    report = (tmp_path / "bad" / "report.md").read_text()
    assert "| simulate survey | FAILED |" in report and "skipped" in report


def test_demo_vision_stages_run_and_a_stage_reruns_alone(tmp_path: Path) -> None:
    """The whole paper, shrunk to seconds, on a drawn car (car_id=3) calibrated first: a short
    corpus of follow runs only, a few training steps, tiny nets (a micro YOLOv2 of the tiny cfg's
    layers), 3 s vision drives (with nets this untrained the drives are not expected to stay on
    the track)."""
    out = tmp_path / "v"
    small = [
        "car_id=3",
        "calibration_poses=16",
        "calibration_drive_s=45",
        "corpus_scenarios=[follow]",
        "corpus_appearances=[train_worn]",
        f"yolov2_cfg={micro_cfg(tmp_path / 'yolov2-micro.cfg')}",
        "laps=1",
        "survey_laps=1",
        "baselines=[]",
        "corpus_laps=0.2",
        "corpus_seeds=[1]",
        "corpus_val_seeds=[2]",
        "lanecost_steps=4",
        "yolov2_steps=2",
        "yolov2_size=[64,64]",
        "drive_overrides=['duration_s=3','fail_on_contact=false','write_bag=false']",
    ]
    r = twopoint(None, "demo", f"out={out}", "progress=false", *small, timeout=1200)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    report = (out / "report.md").read_text()
    for stage in ("corpus", "train lanecost", "train yolov2", "export", "bundle", "drive follow"):
        assert f"| {stage} | ok |" in report
    assert "0.3905" in report and "0.4048" in report  # the paper's modes beside ours
    assert (out / "bundle" / "manifest.json").is_file()
    assert (out / "train" / "lanecost" / "train_summary.json").is_file()
    assert any((out / "data").rglob("boxes.json"))
    # the corpus labels against the demo's own survey instead of surveying again
    assert not (out / "data" / "paper_oval" / "survey").exists()
    man = json.loads(next((out / "data").rglob("manifest.json")).read_text())
    assert man["centerline"]["path"] == str((out / "survey" / "centerline.csv").resolve())
    follow = json.loads((out / "drive_follow" / "metrics.json").read_text())
    assert follow["mode"] == "follow" and "lead_mean_abs_lateral_error_m" in follow
    # the calibration went everywhere: the labels' camera, the bundle's camera and vehicle model
    # (the nets learnt this car's frames: no warp), the centerline drive's vehicle model
    cal = out / "calibration"
    for stage in ("calibrate camera", "calibrate vehicle"):
        assert f"| {stage} | ok |" in report
    assert "## Calibration: the car's camera and steering, measured" in report
    assert man["calibration"]["intrinsics"] == str((cal / "camera" / "camera_info.yaml").resolve())
    run_truth = json.loads(next((out / "data").rglob("truth.json")).read_text())
    assert run_truth["car_id"] == "3"  # the corpus's runs are of the calibrated car
    assert run_truth["appearance"] == "train_worn"  # and in the family the demo was given
    b = load_bundle(out / "bundle")
    assert b.net_camera is None and b.camera.D[0] < -0.05  # car 3's barrel lens, calibrated
    veh = load_vehicle_overrides(cal / "vehicle.yaml")
    assert b.vehicle.car.vehicle.steering_offset_rad == veh.steering_offset_rad != 0.0
    tpvdcm = json.loads((out / "drive_tpvdcm" / "metrics.json").read_text())
    assert tpvdcm["vehicle_file"] == str(cal / "vehicle.yaml")
    assert f"{follow['lead_mean_abs_lateral_error_m']:.3f}" in report
    # rerun one stage: the others are reused, the report is rebuilt
    before = (out / "bundle" / "manifest.json").stat().st_mtime_ns
    r2 = twopoint(
        None, "demo", f"out={out}", "progress=false", *small, "stages=[drive lanecost]", timeout=300
    )
    assert r2.returncode == 0, r2.stdout[-3000:] + r2.stderr[-2000:]
    report2 = (out / "report.md").read_text()
    assert "| corpus | ok |" not in report2 and "| corpus | reused |" in report2
    assert "| drive lanecost | ok |" in report2
    assert (out / "bundle" / "manifest.json").stat().st_mtime_ns == before
