"""Damaged data is refused in one line, or (``skip_damaged=true``) left out and counted: a
corrupt JPEG in a bag, poses covering a sliver of the bag, and, on the training side, a truncated
frame, a missing cost map, a box of negative size and a ``.partial`` run with a manifest."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from autolabel_helpers import FollowRun, label
from cli_helpers import error_line, files_under, twopoint

from twopoint.autorally import TOPIC_CAMERA_INFO, TOPIC_IMAGE_COMPRESSED
from twopoint.bags import AtomicBagWriter, read_messages, stamp_ns
from twopoint.errors import TwopointError
from twopoint.models.lanecost.data import LaneCostDataModule
from twopoint.models.lanecost.data import find_runs as lane_runs
from twopoint.models.lanecost.data import load_run as lane_load
from twopoint.models.yolov2.data import BoxDataModule
from twopoint.models.yolov2.data import find_runs as box_runs
from twopoint.models.yolov2.data import load_run as box_load
from twopoint.poses import read_tum, write_tum

STRIDE = 8  # label every 8th frame: a small run (about 60 frames) is enough here


@pytest.fixture(scope="module")
def damaged_bag(field_follow: FollowRun, tmp_path_factory: pytest.TempPathFactory):
    """(bag, stamp): the run's camera and CameraInfo with the 17th frame's JPEG cut in half (as a
    damaged chunk of a bag leaves it) -- frame 16 is one the stride keeps."""
    out = tmp_path_factory.mktemp("damaged") / "damaged.bag"
    hit = None
    with AtomicBagWriter(out) as w:
        for i, m in enumerate(read_messages(field_follow.bag, [TOPIC_IMAGE_COMPRESSED])):
            msg = m.msg
            if i == 2 * STRIDE:
                hit = stamp_ns(msg.header)
                data = np.asarray(msg.data)
                msg = dataclasses.replace(msg, data=data[: len(data) // 2].copy())
            w.write(m.topic, m.t_ns, msg)
        for m in read_messages(field_follow.bag, [TOPIC_CAMERA_INFO]):
            w.write(m.topic, m.t_ns, m.msg)
    return out, hit


def _autolabel(field_follow: FollowRun, bag: Path, out: Path, *extra: str, poses=None):
    return twopoint(
        None,
        "autolabel",
        f"bag={bag}",
        f"poses={poses or field_follow.gt}",
        f"centerline={field_follow.centerline}",
        f"out={out}",
        f"stride={STRIDE}",
        "progress=false",
        *extra,
    )


def test_a_corrupt_jpeg_in_the_bag_is_refused_or_counted(field_follow, damaged_bag, tmp_path):
    bag, stamp = damaged_bag
    out = tmp_path / "run"
    res = _autolabel(field_follow, bag, out)
    line = error_line(res, "autolabel")
    assert f"{bag}: {TOPIC_IMAGE_COMPRESSED} frame at {stamp} ns does not decode" in line
    assert "skip_damaged=true" in line
    assert files_under(tmp_path) == []

    res = _autolabel(field_follow, bag, out, "skip_damaged=true")
    assert res.returncode == 0, res.stderr
    counts = json.loads((out / "manifest.json").read_text())["counts"]
    assert counts["damaged_frames"] == 1
    assert not (out / "frames" / f"{stamp}.jpg").exists()
    assert counts["labelled"] == len(list((out / "frames").glob("*.jpg")))
    assert counts["labelled"] + counts["damaged_frames"] + counts["skipped_outside_poses"] == (
        counts["frames"] - counts["skipped_stride"]
    )


def test_poses_covering_a_sliver_of_the_bag_are_refused(field_follow, tmp_path):
    tr = read_tum(field_follow.gt)
    n = len(tr.t_ns) // 20  # 5 % of the run
    short = tmp_path / "short.tum"
    write_tum(short, type(tr)(tr.t_ns[:n], tr.world_T_base[:n], tr.velocity_world[:n]))
    out = tmp_path / "run"
    res = _autolabel(field_follow, field_follow.bag, out, poses=short)
    line = error_line(res, "autolabel")
    assert f"{short}: the poses" in line and "min_pose_coverage=0.5" in line
    assert files_under(tmp_path) == [short]
    res = _autolabel(field_follow, field_follow.bag, out, "min_pose_coverage=0", poses=short)
    assert res.returncode == 0, res.stderr
    counts = json.loads((out / "manifest.json").read_text())["counts"]
    kept = counts["frames"] - counts["skipped_stride"]
    assert 0 < counts["labelled"] <= 0.1 * kept


# ----- the training side ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def good_run(field_follow: FollowRun, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("good") / "follow"
    return label(field_follow, out, field_follow.gt, field_follow.lead_gt, stride=STRIDE)


def _copy(run: Path, dest: Path) -> Path:
    shutil.copytree(run, dest, ignore=shutil.ignore_patterns("cache"))
    return dest


def _frames(run: Path) -> list[Path]:
    return sorted((run / "frames").glob("*.jpg"))


def test_a_truncated_frame_is_refused_or_counted_by_the_lane_data(good_run, tmp_path):
    run = _copy(good_run, tmp_path / "run")
    victim = _frames(run)[3]
    victim.write_bytes(victim.read_bytes()[: victim.stat().st_size // 2])
    with pytest.raises(TwopointError, match=rf"^{victim}: a damaged frame \(truncated") as exc:
        lane_load(run, cache=False)
    assert "data.skip_damaged=true" in str(exc.value)
    n = len(_frames(run))
    data = lane_load(run, cache=True, skip_damaged=True)
    assert len(data["frames"]) == n - 1 and int(victim.stem) not in data["stamps"]
    assert int(data["damaged"][0]) == 1
    with pytest.raises(TwopointError, match="1 damaged frames"):  # the cache remembers them
        lane_load(run, cache=True)


def test_a_missing_cost_map_is_refused_or_counted(good_run, tmp_path):
    run = _copy(good_run, tmp_path / "run")
    frames = _frames(run)
    (run / "costmaps" / f"{frames[5].stem}.png").unlink()
    with pytest.raises(
        TwopointError, match=rf"^{run}: frames/{frames[5].stem}.jpg has no costmaps"
    ):
        lane_load(run, cache=False)
    data = lane_load(run, cache=False, skip_damaged=True)
    assert len(data["frames"]) == len(frames) - 1 and int(data["missing"][0]) == 1
    # a frame gone with its cost map: only the manifest's count tells
    frames[6].unlink()
    (run / "costmaps" / f"{frames[6].stem}.png").unlink()
    (run / "costmaps" / f"{frames[5].stem}.png").write_bytes(b"")  # and an undecodable one
    labelled = json.loads((run / "manifest.json").read_text())["counts"]["labelled"]
    with pytest.raises(TwopointError, match=f"1 of the manifest's {labelled} labelled frames"):
        lane_load(run, cache=False)

    # the training summary (train_summary.json's "data") counts what was left out
    dm = LaneCostDataModule(dirs=[str(run)], val_runs=[run.name], cache=False, skip_damaged=True)
    dm.setup("validate")
    skipped = dm.summary()["skipped"]
    assert skipped["missing_frames"] == 1 and skipped["damaged_frames"] == 1
    assert dm.summary()["val"]["frames"] == labelled - 2


def test_a_partial_run_with_a_manifest_is_not_trained_on(good_run, tmp_path):
    parent = tmp_path / "runs"
    parent.mkdir()
    _copy(good_run, parent / "done")
    partial = _copy(good_run, parent / ".late.partial")  # a job killed after its manifest
    for find in (lane_runs, box_runs):
        assert [p.name for p in find([str(parent)])] == ["done"]
        with pytest.raises(TwopointError, match="an unfinished autolabel run"):
            find([str(partial)])


def test_a_box_of_negative_width_is_refused_or_counted(good_run, tmp_path):
    run = _copy(good_run, tmp_path / "run")
    coco = json.loads((run / "boxes.json").read_text())
    assert len(coco["annotations"]) > 3
    ann = coco["annotations"][2]
    ann["bbox"][2] = -abs(ann["bbox"][2])
    (run / "boxes.json").write_text(json.dumps(coco))
    with pytest.raises(
        TwopointError, match=r"boxes.json: image \d+: annotation 3: bbox .* negative"
    ):
        box_load(run)
    counts: dict[str, int] = {}
    frames = box_load(run, skip_damaged=True, counts=counts)
    assert counts == {"damaged_boxes": 1} and len(frames) == len(coco["images"]) - 1
    assert ann["image_id"] not in {f.image_id for f in frames}

    ann["bbox"][2] = 5000.0  # beyond the frame's edge
    (run / "boxes.json").write_text(json.dumps(coco))
    with pytest.raises(TwopointError, match="outside the"):
        box_load(run)

    ann["bbox"][2] = 10.0  # a sound box, but a truncated frame
    (run / "boxes.json").write_text(json.dumps(coco))
    victim = run / coco["images"][0]["file_name"]
    victim.write_bytes(victim.read_bytes()[:1000])
    with pytest.raises(TwopointError, match="truncated"):
        box_load(run)
    dm = BoxDataModule(dirs=[str(run)], width=64, height=64, skip_damaged=True)
    assert dm.summary()["skipped"] == {"damaged_boxes": 0, "damaged_frames": 1, "missing_frames": 0}
