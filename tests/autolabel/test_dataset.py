"""``twopoint autolabel`` on real simulated field-world bags: layout, COCO, determinism, the
agreement of labels from estimated and ground-truth poses, and bad input."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from autolabel_helpers import FollowRun, label, run_dir_files
from cli_helpers import error_line, twopoint
from pycocotools.coco import COCO

from twopoint.autolabel.compare import CompareConfig, compare_runs
from twopoint.autorally import TOPIC_IMAGE_COMPRESSED
from twopoint.bags import read_messages, stamp_ns
from twopoint.poses import read_tum, write_tum
from twopoint.track import Track


@pytest.fixture(scope="module")
def labelled(field_follow: FollowRun, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "follow_gt"
    label(field_follow, out, poses=field_follow.gt, lead_poses=field_follow.lead_gt, split="val")
    return out


def test_layout_frames_costmaps_and_coco(labelled: Path, field_follow: FollowRun) -> None:
    man = json.loads((labelled / "manifest.json").read_text())
    coco = json.loads((labelled / "boxes.json").read_text())
    c = man["counts"]
    assert man["split"] == "val" and man["mode"] == "follow"
    assert c["labelled"] == len(coco["images"]) == len(list((labelled / "costmaps").iterdir()))
    assert c["labelled"] + c["skipped_outside_poses"] == c["frames"] > 700  # 40 Hz for 20 s
    assert c["boxes"] == len(coco["annotations"]) > 0.9 * c["labelled"]  # the lead is ahead
    assert (
        man["sources"]["bag"]["sha256"] == hashlib.sha256(field_follow.bag.read_bytes()).hexdigest()
    )
    # the recorded JPEG bytes, untouched, under their exposure stamps
    first = next(iter(read_messages(field_follow.bag, [TOPIC_IMAGE_COMPRESSED]))).msg
    name = labelled / "frames" / f"{stamp_ns(first.header)}.jpg"
    assert name.read_bytes() == bytes(first.data)
    png = cv2.imread(
        str(labelled / "costmaps" / f"{stamp_ns(first.header)}.png"), cv2.IMREAD_UNCHANGED
    )
    assert png.dtype == np.uint16 and png.shape == (128, 160) and png.min() < 2000
    # COCO as pycocotools reads it: one category, boxes inside the image
    api = COCO(str(labelled / "boxes.json"))
    assert api.getCatIds() == [1] and api.loadCats(1)[0]["name"] == "autorally"
    for ann in api.loadAnns(api.getAnnIds()):
        im = api.loadImgs(ann["image_id"])[0]
        x, y, w, h = ann["bbox"]
        assert 0 <= x and 0 <= y and x + w <= im["width"] + 1e-6 and y + h <= im["height"] + 1e-6
        assert w > 10 and h > 10
        assert im["file_name"] == f"frames/{im['stamp_ns']}.jpg"


def test_same_inputs_same_bytes_skip_and_force(
    field_follow: FollowRun, labelled: Path, tmp_path: Path
) -> None:
    again = tmp_path / "again"
    label(field_follow, again, poses=field_follow.gt, lead_poses=field_follow.lead_gt, split="val")
    assert run_dir_files(again, ignore_paths=True) == run_dir_files(labelled, ignore_paths=True)
    res = twopoint(
        None,
        "autolabel",
        f"bag={field_follow.bag}",
        f"poses={field_follow.gt}",
        f"centerline={field_follow.centerline}",
        f"out={again}",
        "progress=false",
    )
    assert res.returncode == 0 and "already labelled" in res.stdout
    before = (again / "manifest.json").stat().st_mtime_ns
    res = twopoint(
        None,
        "autolabel",
        f"bag={field_follow.bag}",
        f"poses={field_follow.gt}",
        f"centerline={field_follow.centerline}",
        f"out={again}",
        "progress=false",
        "force=true",
    )
    assert res.returncode == 0, res.stderr
    man = json.loads((again / "manifest.json").read_text())
    assert man["mode"] == "solo" and man["counts"]["boxes"] == 0  # relabelled without the lead
    assert (again / "manifest.json").stat().st_mtime_ns != before
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())


def test_estimated_poses_give_the_ground_truth_labels(
    field_follow: FollowRun, labelled: Path, tmp_path: Path
) -> None:
    """Labels from batch-localized poses against labels from the ground truth (20 s field run;
    the 5-lap figures of the issue are in benchmarks/autolabel_accuracy.py)."""
    est = tmp_path / "follow_est"
    label(
        field_follow,
        est,
        poses=field_follow.estimated("trail"),
        lead_poses=field_follow.estimated("lead"),
        split="val",
    )
    res = compare_runs(CompareConfig(a=str(est), b=str(labelled)))
    assert res["frames_compared"] > 700
    assert res["costmap"]["fraction_within_tolerance"] >= 0.90
    assert res["costmap"]["row_min_col_diff_mean_px"] < 0.6
    # across the lane (1-2 cm of pose error): 0.27 px median, 0.58 px at worst when measured
    assert res["costmap"]["lane_shift_fraction_within_tolerance"] >= 0.99
    assert res["costmap"]["lane_shift_px"]["median"] < 0.5
    assert res["boxes"]["mean_iou"] >= 0.80
    assert res["boxes"]["frames_with_one_only_away_from_border"] == 0


def test_a_wrong_calibration_moves_the_boxes(
    field_follow: FollowRun, labelled: Path, tmp_path: Path
) -> None:
    """The extrinsics file is what the labels use: 2 degrees more pitch moves every box down."""
    ext = tmp_path / "pitched.yaml"
    ext.write_text("translation_m: [0.127, 0.0, 0.216]\nrpy_deg: [0.0, 10.0, 0.0]\n")
    out = tmp_path / "pitched"
    label(field_follow, out, poses=field_follow.gt, lead_poses=field_follow.lead_gt, extrinsics=ext)
    a = {
        i["image_id"]: i["bbox"]
        for i in json.loads((out / "boxes.json").read_text())["annotations"]
    }
    b = {
        i["image_id"]: i["bbox"]
        for i in json.loads((labelled / "boxes.json").read_text())["annotations"]
    }
    dy = [a[k][1] - b[k][1] for k in set(a) & set(b)]
    # looking 2 degrees further down puts the scene higher in the image: ~ fy * tan(2 deg) = 14 px
    assert -16 < np.median(dy) < -12 and np.ptp(dy) > 0.01
    # and the cost maps do not depend on the camera at all
    name = sorted((labelled / "costmaps").iterdir())[100].name
    assert (out / "costmaps" / name).read_bytes() == (labelled / "costmaps" / name).read_bytes()


# ----- bad input: one line, exit 2, nothing written -------------------------------------------------
def _refused(tmp_path: Path, out: Path, res, needle: str) -> None:  # noqa: ANN001
    line = error_line(res, "autolabel")
    assert needle in line, line
    assert not out.exists()
    assert not any(p.name.startswith(".") for p in out.parent.iterdir())


def test_bag_without_camera_is_refused(sim_bag, field_follow: FollowRun, tmp_path: Path) -> None:  # noqa: ANN001
    bag = sim_bag("solo", 20.0, 0, camera__enabled=False)
    out = tmp_path / "run"
    res = twopoint(
        None,
        "autolabel",
        f"bag={bag}",
        f"poses={field_follow.gt}",
        f"centerline={field_follow.centerline}",
        f"out={out}",
    )
    _refused(tmp_path, out, res, "no camera topic")


def test_poses_that_do_not_cover_the_bag_are_refused(
    field_follow: FollowRun, tmp_path: Path
) -> None:
    tr = read_tum(field_follow.gt)
    shifted = tmp_path / "later.tum"
    write_tum(shifted, type(tr)(tr.t_ns + 3_600_000_000_000, tr.world_T_base, tr.velocity_world))
    out = tmp_path / "run"
    res = twopoint(
        None,
        "autolabel",
        f"bag={field_follow.bag}",
        f"poses={shifted}",
        f"centerline={field_follow.centerline}",
        f"out={out}",
        "progress=false",
    )
    _refused(tmp_path, out, res, "cover none of the")


def test_centerline_of_another_track_is_refused(field_follow: FollowRun, tmp_path: Path) -> None:
    elsewhere = tmp_path / "elsewhere.csv"
    tr = Track.from_csv(field_follow.centerline)
    Track(tr.xy_m + [500.0, 0.0], tr.width_m, name="elsewhere").to_csv(elsewhere)
    out = tmp_path / "run"
    res = twopoint(
        None,
        "autolabel",
        f"bag={field_follow.bag}",
        f"poses={field_follow.gt}",
        f"centerline={elsewhere}",
        f"out={out}",
        "progress=false",
    )
    _refused(tmp_path, out, res, "no labelled frame")


def test_unreadable_poses_file_is_refused(field_follow: FollowRun, tmp_path: Path) -> None:
    bad = tmp_path / "poses.tum"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00garbage\xff\xfe")
    out = tmp_path / "run"
    res = twopoint(
        None,
        "autolabel",
        f"bag={field_follow.bag}",
        f"poses={bad}",
        f"centerline={field_follow.centerline}",
        f"out={out}",
    )
    _refused(tmp_path, out, res, "poses.tum")


def test_multirun_a_bad_bag_fails_alone(field_follow: FollowRun, tmp_path: Path) -> None:
    missing = tmp_path / "missing.bag"
    res = twopoint(
        tmp_path,
        "autolabel",
        "-m",
        f"bag={field_follow.bag},{missing}",
        f"poses={field_follow.gt}",
        f"centerline={field_follow.centerline}",
        "out=" + str(tmp_path / "runs" / "job${hydra:job.num}"),
        "progress=false",
        "hydra/launcher=joblib",
        "hydra.launcher.n_jobs=2",
        timeout=300,
    )
    assert res.returncode == 1, res.stderr
    assert "1 job(s) failed" in res.stderr and "missing.bag: bag not found" in res.stderr
    assert (tmp_path / "runs" / "job0" / "manifest.json").is_file()
    assert not (tmp_path / "runs" / "job1").exists()
