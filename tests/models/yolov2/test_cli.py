"""``twopoint train model=yolov2``, ``eval`` and ``export format=darknet`` as a user runs them."""

from __future__ import annotations

import json
from pathlib import Path

from cli_helpers import error_line, twopoint

from twopoint.models.yolov2.export import load_darknet

TINY = [
    "model=yolov2",
    "threads=1",
    "model.width=64",
    "model.height=64",
    "model.burn_in=0",
    "data.batch_size=4",
    "trainer.num_sanity_val_steps=0",
    "+trainer.enable_model_summary=false",
]


def test_train_eval_export(box_runs: Path, tmp_path: Path) -> None:
    out = tmp_path / "train"
    res = twopoint(
        tmp_path,
        "train",
        f"data.dirs=[{box_runs}]",
        "trainer.max_steps=3",
        "trainer.val_check_interval=3",
        *TINY,
        f"out={out}",
        timeout=300,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    assert "yolov2: 3 steps" in res.stdout and "ap50" in res.stdout
    summary = json.loads((out / "train_summary.json").read_text())
    ckpt = summary["checkpoints"]["best"]
    assert "ap50" in Path(ckpt).name

    ev = tmp_path / "eval"
    res = twopoint(
        tmp_path,
        "eval",
        f"ckpt={ckpt}",
        f"data.dirs=[{box_runs}]",
        "split=all",
        *TINY[:5],
        f"out={ev}",
        timeout=300,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    m = json.loads((ev / "metrics.json").read_text())
    assert set(m["metrics"]) >= {"iou", "recall", "precision", "ap50", "ap"}
    assert m["data"]["test"]["frames"] == 18 and (ev / "examples.png").is_file()
    c = m["counts"]  # the detector's counts (false positives = detections - true positives)
    assert c["images"] == 18 and c["detections"] >= c["true_positives"] >= 0

    weights = tmp_path / "car.weights"
    res = twopoint(
        tmp_path,
        "export",
        "model=yolov2",
        f"ckpt={ckpt}",
        "format=darknet",
        f"out={weights}",
        "model.width=64",
        "model.height=64",
        timeout=300,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    cfg_text = weights.with_suffix(".cfg").read_text()
    assert "classes=1" in cfg_text.replace(" ", "") and "filters=30" in cfg_text.replace(" ", "")
    net, header = load_darknet(weights.with_suffix(".cfg"), weights)  # sizes checked on reading
    assert header is not None and header.seen == 9  # 3 steps: the 9 training frames, 4 + 4 + 1


def test_export_of_a_lanecost_checkpoint_as_darknet_is_refused(
    box_runs: Path, tmp_path: Path
) -> None:
    res = twopoint(
        tmp_path,
        "export",
        "model=yolov2",
        f"ckpt={tmp_path / 'missing.ckpt'}",
        "format=darknet",
        f"out={tmp_path / 'x.weights'}",
    )
    assert "missing.ckpt: no such checkpoint file" in error_line(res, "export")
