"""``twopoint calibrate camera`` on a simulated checkerboard recording of a drawn camera, judged
against the recording's truth.json (which only this test reads)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from cli_helpers import twopoint
from scipy.spatial.transform import Rotation

from twopoint.camera import BODY_R_OPTICAL, load_extrinsics, load_intrinsics


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict]:
    d = tmp_path_factory.mktemp("calcam")
    sim, cal = d / "sim", d / "cal"
    r = twopoint(
        None,
        "simulate",
        "scenario=calibration",
        "world=field",
        "car_id=3",
        "seed=3",
        "calibration.poses=30",
        f"out={sim}",
        "progress=false",
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    r = twopoint(
        None,
        "calibrate",
        "camera",
        f"bag={sim / 'calibration.bag'}",
        f"ground_board={sim / 'board_on_ground.yaml'}",
        f"out={cal}",
        "progress=false",
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    return sim, cal, json.loads((sim / "truth.json").read_text())["camera"]


def test_intrinsics_are_the_drawn_lens(calibrated: tuple[Path, Path, dict]) -> None:
    """The lens is strongly barrel (k1 < -0.1) and its K is not the bag's nominal one: a fit that
    kept the CameraInfo or dropped the distortion misses by far more than these bounds."""
    sim, cal, truth = calibrated
    rep = json.loads((cal / "calibration.json").read_text())
    K, Kt = np.asarray(rep["K"]), np.asarray(truth["K"])
    print(f"\nK {K.round(2).tolist()} vs {Kt.round(2).tolist()}, D {rep['D']} vs {truth['D']}")
    assert rep["reprojection_rms_px"] <= 0.3
    assert abs(K[0, 0] / Kt[0, 0] - 1) <= 0.005 and abs(K[1, 1] / Kt[1, 1] - 1) <= 0.005
    assert abs(K[0, 2] - Kt[0, 2]) <= 2.0 and abs(K[1, 2] - Kt[1, 2]) <= 2.0
    assert truth["D"][0] < -0.1 and abs(rep["D"][0] - truth["D"][0]) <= 0.02
    # the ROS YAML reads back as the same camera (twopoint.camera.load_intrinsics)
    cam = load_intrinsics(cal / "camera_info.yaml", np.eye(4))
    assert np.allclose(cam.K, K) and np.allclose(cam.D, rep["D"])
    info = yaml.safe_load((cal / "camera_info.yaml").read_text())
    assert info["distortion_model"] == "plumb_bob" and len(info["projection_matrix"]["data"]) == 12
    assert (cal / "corners.png").stat().st_size > 10_000


def test_mount_is_the_drawn_mount(calibrated: tuple[Path, Path, dict]) -> None:
    sim, cal, truth = calibrated
    T = load_extrinsics(cal / "extrinsics.yaml")  # the configs/camera/autorally.yaml format
    yaw, pitch, roll = Rotation.from_matrix(T[:3, :3] @ BODY_R_OPTICAL.T).as_euler(
        "ZYX", degrees=True
    )
    d_rpy = np.array([roll, pitch, yaw]) - truth["rpy_deg"]
    d_t = T[:3, 3] - truth["translation_m"]
    print(f"\nmount error rpy {d_rpy.round(3)} deg, translation {(100 * d_t).round(2)} cm")
    assert abs(d_rpy[0]) <= 0.2 and abs(d_rpy[1]) <= 0.2 and abs(d_rpy[2]) <= 0.3
    assert np.all(np.abs(d_t) <= 0.015)
    # and far nearer the truth than the nominal mount the car side assumed before
    nominal_rpy = np.array([0.0, 8.0, 0.0]) - truth["rpy_deg"]
    nominal_t = np.array([0.127, 0.0, 0.216]) - truth["translation_m"]
    assert np.linalg.norm(d_rpy) < 0.5 * np.linalg.norm(nominal_rpy)
    assert np.linalg.norm(d_t) < 0.5 * np.linalg.norm(nominal_t)


def _refused(sim: Path, tmp_path: Path, board_line: str, *args: str) -> tuple[str, Path, Path]:
    """``calibrate camera`` with the ground board file's board line replaced: (stderr, the
    file, out); asserts a one-line refusal that wrote nothing."""
    yml = tmp_path / "board.yaml"
    yml.write_text((sim / "board_on_ground.yaml").read_text().replace("board: 9x6", board_line))
    out = tmp_path / "cal"
    r = twopoint(
        None,
        "calibrate",
        "camera",
        f"bag={sim / 'calibration.bag'}",
        f"ground_board={yml}",
        f"out={out}",
        *args,
        timeout=300,
    )
    assert r.returncode != 0 and r.stderr.count("\n") == 1, r.stderr
    assert not out.exists() or not any(out.iterdir())
    return r.stderr, yml, out


def test_a_ground_board_of_another_board_is_refused_and_nothing_written(
    calibrated: tuple[Path, Path, dict], tmp_path: Path
) -> None:
    err, yml, _ = _refused(calibrated[0], tmp_path, "board: 8x6")
    assert "is not board=9x6" in err and str(yml) in err


def test_a_recording_without_that_board_is_refused_and_nothing_written(
    calibrated: tuple[Path, Path, dict], tmp_path: Path
) -> None:
    err, _, _ = _refused(
        calibrated[0], tmp_path, "board: 7x5", "board=7x5", "min_interval_s=2.0", "progress=false"
    )
    assert "board views found" in err
