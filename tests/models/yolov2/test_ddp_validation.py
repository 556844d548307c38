"""The detector's validation figures of a 2-process DDP run (gloo on the CPU) are the whole
split's: equal to a one-process ``twopoint eval`` of the checkpoint (7 validation frames over 2
ranks: the sampler repeats one, the gather drops it)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from cli_helpers import twopoint

TINY = [
    "model=yolov2",
    "model.width=64",
    "model.height=64",
    "model.burn_in=0",
    "model.conf_thresh=0.001",
    "data.batch_size=4",
    "threads=1",
]


def test_ddp_validation_equals_one_process_eval(box_run_factory, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    box_run_factory(runs / "run_a", 9, seed=1, split="train")
    box_run_factory(runs / "run_b", 7, seed=2, split="val")
    out = tmp_path / "ddp"
    res = twopoint(
        tmp_path,
        "train",
        f"data.dirs=[{runs}]",
        f"out={out}",
        "trainer=ddp",
        "trainer.accelerator=cpu",
        "trainer.devices=2",
        "trainer.max_steps=3",
        "trainer.val_check_interval=3",
        "trainer.num_sanity_val_steps=0",
        "+trainer.enable_progress_bar=false",
        "+trainer.enable_model_summary=false",
        "~callbacks.progress_bar",
        *TINY,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr
    assert "sync_dist=True" not in res.stderr, res.stderr
    summary = json.loads((out / "train_summary.json").read_text())
    assert summary["world_size"] == 2
    ev = twopoint(
        tmp_path,
        "eval",
        f"data.dirs=[{runs}]",
        f"ckpt={out / 'checkpoints' / 'last.ckpt'}",
        "split=val",
        f"out={tmp_path / 'eval'}",
        "examples=0",
        "+trainer.enable_progress_bar=false",
        *TINY,
        timeout=300,
    )
    assert ev.returncode == 0, ev.stderr
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())["metrics"]
    assert metrics["precision"] > 0  # some detections at this threshold: the figures mean something
    for key in ("iou", "recall", "precision", "ap50", "ap"):
        assert summary["metrics"][f"val/{key}"] == pytest.approx(metrics[key], abs=1e-4), key
