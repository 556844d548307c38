"""Training throughput: images/s per device of both nets through the real data modules and loaders.

``python benchmarks/bench_train_throughput.py [steps]`` prints a table and writes
``benchmarks/results/train_throughput.json``. For each net (the lane net at its default size, the
YOLOv2-tiny at its default 320x256), batch 8 and 16, 1 and 2 loader workers (pinned memory and
persistent workers where the device is a GPU), a Lightning ``fit`` of ``steps`` steps on one device
(the GPU when there is one, else the CPU; bf16 mixed precision and channels_last on a GPU, as
``trainer=gpu``); the rate is over the steps after the first 5. The runs are synthetic autolabel
runs written to a temporary directory (the frames' content does not change the speed).
"""

from __future__ import annotations

import importlib.util
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import lightning as L
import torch

from twopoint.atomic import write_json
from twopoint.models.common.run import prepare_model

ROOT = Path(__file__).resolve().parents[1]
WARMUP = 5


def _helpers(rel: str) -> Any:
    spec = importlib.util.spec_from_file_location(rel.replace("/", "_"), ROOT / rel)
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class _Clock(L.Callback):
    """Wall time of the training steps after the first ``WARMUP``."""

    def __init__(self) -> None:
        self.t0 = self.t1 = 0.0
        self.steps = 0

    def on_train_batch_end(self, trainer: L.Trainer, *args: Any) -> None:
        if trainer.global_step == WARMUP:
            self.t0 = time.perf_counter()
        elif trainer.global_step > WARMUP:
            self.t1 = time.perf_counter()
            self.steps = trainer.global_step - WARMUP


def _modules(net: str, runs: Path, batch: int, workers: int, gpu: bool) -> tuple[Any, Any]:
    if net == "lanecost":
        from twopoint.models.lanecost.data import LaneCostDataModule
        from twopoint.models.lanecost.module import LaneCostModule

        dm = LaneCostDataModule(
            dirs=[str(runs)],
            batch_size=batch,
            num_workers=workers,
            pin_memory=gpu,
            persistent_workers=True,
            cache_dir=str(runs.parent / "cache"),
        )
        return LaneCostModule(), dm
    from twopoint.models.yolov2.data import BoxDataModule
    from twopoint.models.yolov2.module import YoloV2Module

    dm = BoxDataModule(dirs=[str(runs)], batch_size=batch, num_workers=workers, pin_memory=gpu)
    return YoloV2Module(burn_in=0), dm


def measure(net: str, runs: Path, batch: int, workers: int, steps: int) -> dict[str, Any]:
    gpu = torch.cuda.is_available()
    model, dm = _modules(net, runs, batch, workers, gpu)
    prepare_model(model, {"channels_last": gpu})
    clock = _Clock()
    trainer = L.Trainer(
        accelerator="gpu" if gpu else "cpu",
        devices=1,
        precision="bf16-mixed" if gpu else "32-true",
        max_steps=steps + WARMUP,
        limit_val_batches=0,
        num_sanity_val_steps=0,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        callbacks=[clock],
    )
    trainer.fit(model, datamodule=dm)
    rate = clock.steps * batch / max(clock.t1 - clock.t0, 1e-9)
    return {
        "net": net,
        "batch": batch,
        "workers": workers,
        "images_per_s": rate,
        "steps": clock.steps,
    }


def main(steps: int = 20) -> list[dict[str, Any]]:
    torch.manual_seed(0)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-throughput-") as tmp:
        lane = _helpers("tests/models/conftest.py")
        box = _helpers("tests/models/yolov2/conftest.py")
        lane_runs, box_runs = Path(tmp, "lane", "runs"), Path(tmp, "box", "runs")
        lane.write_run(lane_runs / "train", 96, 1, "train")
        lane.write_run(lane_runs / "val", 4, 2, "val")  # the data modules want one (not run)
        box.write_box_run(box_runs / "train", 96, seed=1, split="train")
        box.write_box_run(box_runs / "val", 4, seed=2, split="val")
        for net, runs in (("lanecost", lane_runs), ("yolov2", box_runs)):
            for batch in (8, 16):
                for workers in (1, 2):
                    row = measure(net, runs, batch, workers, steps)
                    rows.append(row)
                    print(
                        f"{net:9s} batch {batch:2d} workers {workers}: "
                        f"{row['images_per_s']:8.1f} images/s",
                        flush=True,
                    )
    device = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "cpu"
    result = {
        "device": device,
        "machine": f"{platform.processor() or platform.machine()}, {torch.get_num_threads()} torch threads",
        "torch": torch.__version__,
        "steps_timed": steps,
        "rows": rows,
    }
    out = ROOT / "benchmarks" / "results" / "train_throughput.json"
    write_json(out, result)
    print(f"-> {out} ({device})")
    return rows


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:2]))
