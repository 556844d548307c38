"""The validation score of a 2-process DDP run (gloo on the CPU) is the whole split's: it equals a
one-process ``twopoint eval`` of the run's checkpoint on the same runs. The validation run has
an odd number of frames, so the distributed sampler repeats one and the gather must drop it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from cli_helpers import twopoint

TINY = [
    "model.net.channels=4",
    "model.net.depth=3",
    "data.batch_size=4",
    "data.eval_batch_size=3",
    "threads=1",
]
QUIET = [
    "trainer.num_sanity_val_steps=0",
    "+trainer.enable_progress_bar=false",
    "+trainer.enable_model_summary=false",
    "~callbacks.progress_bar",
]


@pytest.fixture(scope="module")
def odd_runs(make_run, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("ddp_runs")
    make_run(root / "run_train", 12, 1, "train")
    make_run(root / "run_val", 7, 2, "val")  # 7 frames over 2 ranks: one repeated
    return root


def test_ddp_validation_equals_one_process_eval(odd_runs: Path, tmp_path: Path) -> None:
    out = tmp_path / "ddp"
    res = twopoint(
        tmp_path,
        "train",
        f"data.dirs=[{odd_runs}]",
        f"out={out}",
        "trainer=ddp",
        "trainer.accelerator=cpu",
        "trainer.devices=2",
        "trainer.max_steps=4",
        "trainer.val_check_interval=4",
        *TINY,
        *QUIET,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr
    assert "sync_dist=True" not in res.stderr, res.stderr  # no false "not synced" warnings
    summary = json.loads((out / "train_summary.json").read_text())
    assert summary["world_size"] == 2 and summary["global_step"] == 4
    ev = twopoint(
        tmp_path,
        "eval",
        f"data.dirs=[{odd_runs}]",
        f"ckpt={out / 'checkpoints' / 'last.ckpt'}",
        "split=val",
        f"out={tmp_path / 'eval'}",
        "examples=0",
        *TINY,
        "+trainer.enable_progress_bar=false",
        timeout=300,
    )
    assert ev.returncode == 0, ev.stderr
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())["metrics"]
    assert metrics["score"] < 0.99  # a barely trained net: the figures are not trivially equal
    for key in ("score", "l1", "theta_far_deg_median", "near_col_px_mean"):
        assert summary["metrics"][f"val/{key}"] == pytest.approx(metrics[key], abs=1e-4), key
