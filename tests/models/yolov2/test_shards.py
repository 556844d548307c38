"""The detector from a shard directory (``twopoint corpus pack``): an evaluation of one checkpoint
from the shards equals it from the run directories, and training from the shards runs."""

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
    "+trainer.enable_progress_bar=false",
]


def test_eval_from_shards_equals_eval_from_directories(box_run_factory, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    box_run_factory(runs / "run_a", 9, seed=1, split="train")
    box_run_factory(runs / "run_b", 7, seed=2, split="val")
    shards = tmp_path / "shards"
    res = twopoint(tmp_path, "corpus", "pack", f"dirs=[{runs}]", f"out={shards}", "shard_samples=4")
    assert res.returncode == 0, res.stderr
    out = tmp_path / "train"
    res = twopoint(
        tmp_path,
        "train",
        f"data.dirs=[{shards}]",  # training from the shards
        f"out={out}",
        "trainer.max_steps=3",
        "trainer.val_check_interval=3",
        "trainer.num_sanity_val_steps=0",
        "~callbacks.progress_bar",
        *TINY,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr
    assert json.loads((out / "train_summary.json").read_text())["global_step"] == 3
    metrics = {}
    for name, data in (("dirs", runs), ("shards", shards)):
        res = twopoint(
            tmp_path,
            "eval",
            f"data.dirs=[{data}]",
            f"ckpt={out / 'checkpoints' / 'last.ckpt'}",
            "split=val",
            f"out={tmp_path / f'eval_{name}'}",
            "examples=0",
            *TINY,
            timeout=300,
        )
        assert res.returncode == 0, res.stderr
        m = json.loads((tmp_path / f"eval_{name}" / "metrics.json").read_text())
        assert m["data"]["test"]["frames"] == 7
        metrics[name] = m["metrics"]
    assert metrics["dirs"]["precision"] > 0
    for k, v in metrics["dirs"].items():
        assert metrics["shards"][k] == pytest.approx(v, abs=1e-6), k
