"""``twopoint eval model=yolov2 corruptions=[...]`` on a tiny trained detector (issue 20)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from eval_helpers import scored, trained_ckpt

pytestmark = pytest.mark.usefixtures("one_torch_thread")

YOLO = [
    "model=yolov2",
    "model.width=64",
    "model.height=64",
    "model.burn_in=0",
    "data.batch_size=4",
    "trainer.num_sanity_val_steps=0",
    "+trainer.enable_progress_bar=false",
    "+trainer.enable_model_summary=false",
]


def test_yolov2_eval_under_corruptions(box_runs: Path, tmp_path: Path) -> None:
    ckpt = trained_ckpt(box_runs, tmp_path / "train", 3, YOLO)
    plain = scored(box_runs, tmp_path / "plain", ckpt, YOLO, "split=all")
    res = scored(
        box_runs,
        tmp_path / "rob",
        ckpt,
        YOLO,
        "split=all",
        "corruptions=[defocus_blur]",
        "severities=[3]",
    )
    assert res["metrics"] == plain["metrics"]
    rob = json.loads((tmp_path / "rob" / "robustness.json").read_text())
    assert rob["clean"] == plain["metrics"]
    row = rob["corruptions"]["defocus_blur"]["3"]
    assert {"recall", "precision", "iou"} <= set(row)
    assert row != plain["metrics"]  # the frames the detector saw were not the clean ones


def test_detector_photometric_on_training_frames_only(box_runs: Path) -> None:
    import torch

    from twopoint.models.yolov2.data import BoxDataModule

    plain = BoxDataModule(dirs=[str(box_runs)], width=64, height=64)
    jit = BoxDataModule(
        dirs=[str(box_runs)], width=64, height=64, photometric={"enabled": True, "p": 1.0}
    )
    assert plain.photometric is None and jit.photometric is not None
    (xa, ta), (xb, tb) = plain.dataset("train")[0], jit.dataset("train")[0]
    assert torch.equal(ta["boxes"], tb["boxes"])  # the same crop and flip: only the colours move
    assert not torch.equal(xa, xb)
    assert torch.equal(plain.dataset("val")[1][0], jit.dataset("val")[1][0])  # eval: untouched
