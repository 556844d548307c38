"""The boxes.json DataModule: runs, splits, negatives, augmentation moving boxes with the image."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch

from twopoint.errors import TwopointError
from twopoint.models.yolov2.data import BoxDataModule, BoxDataset, find_runs, load_run


def test_splits_by_run_and_negatives(box_runs: Path) -> None:
    dm = BoxDataModule([str(box_runs)], width=160, height=128, batch_size=4)
    dm.setup("fit")
    assert [len(dm.frames[s]) for s in ("train", "val", "test")] == [9, 6, 3]
    assert {f.run.name for f in dm.frames["train"]} == {"run_a"}
    negatives = [f for f in dm.frames["train"] if not f.boxes]
    assert len(negatives) == 3
    images, targets = next(iter(dm.val_dataloader()))
    assert images.shape == (4, 3, 128, 160) and images.dtype == torch.float32
    assert 0.0 <= float(images.min()) and float(images.max()) <= 1.0
    assert [len(t["boxes"]) for t in targets] == [1, 1, 0, 1]
    # no augmentation on val: boxes are the labels (same size frames)
    assert torch.allclose(targets[0]["boxes"], targets[0]["orig_boxes"])
    # a single run directory works as well as its parent
    assert find_runs([box_runs / "run_b"]) == [box_runs / "run_b"]


def test_resize_scales_boxes(box_runs: Path) -> None:
    frames = load_run(box_runs / "run_a")
    ds = BoxDataset(frames, 320, 256)
    x, t = ds[0]
    assert x.shape == (3, 256, 320)
    assert torch.allclose(t["boxes"], t["orig_boxes"] * 2)


def _red(x: torch.Tensor) -> torch.Tensor:
    return (x[0] > x[1] + 0.25) & (x[0] > x[2] + 0.25)  # the car's body (dark red)


def test_augmentation_moves_boxes_with_the_image(box_runs: Path) -> None:
    frames = [f for f in load_run(box_runs / "run_a") if f.boxes]
    ds = BoxDataModule([str(box_runs)], 160, 128, jitter=0.3, hue=0.0, saturation=1.0, exposure=1.0)
    ds.setup("fit")
    data = BoxDataset(frames, 160, 128, ds.aug, seed=7)
    moved = 0
    for i in range(len(frames)):
        for _ in range(2):
            x, t = data[i]
            red = _red(x)
            if not len(t["boxes"]):
                assert red.sum() < 10  # the car was cropped away
                continue
            x0, y0, x1, y1 = t["boxes"][0].tolist()
            rows, cols = torch.nonzero(red, as_tuple=True)
            # the red pixels' extent is the box, within the resize's blur
            assert float(cols.min()) == pytest.approx(x0, abs=2.5)
            assert float(cols.max()) + 1 == pytest.approx(x1, abs=2.5)
            assert float(rows.min()) == pytest.approx(y0, abs=2.5)
            moved += not torch.allclose(t["boxes"][0], t["orig_boxes"][0], atol=1.0)
    assert moved >= 6


def test_augmentation_is_seeded(box_runs: Path) -> None:
    dm = BoxDataModule([str(box_runs)], 160, 128, seed=3)
    a = [dm.dataset("train")[i] for i in range(4)]
    b = [dm.dataset("train")[i] for i in range(4)]
    for (xa, ta), (xb, tb) in zip(a, b, strict=True):
        assert torch.equal(xa, xb) and torch.equal(ta["boxes"], tb["boxes"])
    ds = dm.dataset("train")
    assert not torch.equal(ds[0][0], ds[0][0])  # a second draw of the same frame differs
    c = BoxDataModule([str(box_runs)], 160, 128, seed=4).dataset("train")[0]
    assert not torch.equal(a[0][0], c[0])


def test_bad_inputs(box_runs: Path, tmp_path: Path) -> None:
    with pytest.raises(TwopointError, match="neither a run"):
        find_runs([tmp_path])
    run = tmp_path / "r"
    shutil.copytree(box_runs / "run_c", run)
    (run / "manifest.json").write_text(json.dumps({"split": "holdout"}))
    with pytest.raises(TwopointError, match="not one of train, val, test"):
        BoxDataModule([str(run)]).setup("fit")
    (run / "manifest.json").write_text(json.dumps({"split": "test"}))
    with pytest.raises(TwopointError, match="no train run"):
        BoxDataModule([str(run)]).setup("fit")
    with pytest.raises(TwopointError, match="multiple of 32"):
        BoxDataModule([str(run)], width=100)
