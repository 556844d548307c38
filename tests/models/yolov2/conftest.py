"""Fixtures of the YOLOv2 tests: tiny autolabel-layout box runs, synthetic, written as JPEG.

Each frame (160x128, the camera's 5:4) is a noisy grey-green field; a frame with the car shows a
dark-red rectangle with a lighter "window" band, whose box is the COCO annotation (category 1).
Every third frame has no car and no annotation (a negative).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

IMG_W, IMG_H = 160, 128


def draw_frame(box: tuple[int, int, int, int] | None, rng: np.random.Generator) -> np.ndarray:
    """BGR uint8 (128, 160, 3); ``box`` x, y, w, h pixels of the car, or None."""
    img = np.empty((IMG_H, IMG_W, 3))
    img[:] = (90, 130, 110)
    img[IMG_H // 2 :] = (100, 105, 100)  # ground
    if box is not None:
        x, y, w, h = box
        img[y : y + h, x : x + w] = (30, 30, 170)
        img[y + h // 5 : y + 2 * h // 5, x + w // 6 : x + w - w // 6] = (200, 190, 180)
    img += rng.normal(0.0, 6.0, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def write_box_run(root: Path, n: int, seed: int, split: str = "train") -> Path:
    """A run directory of ``n`` frames (boxes.json, manifest.json, frames/<stamp_ns>.jpg)."""
    rng = np.random.default_rng(seed)
    (root / "frames").mkdir(parents=True, exist_ok=True)
    images, anns = [], []
    for i in range(n):
        stamp = 1_700_000_000_000_000_000 + 25_000_000 * i
        name = f"frames/{stamp}.jpg"
        box = None
        if i % 3 != 2:
            w = int(rng.integers(24, 60))
            h = int(w * rng.uniform(0.55, 0.8))
            x = int(rng.integers(0, IMG_W - w))
            y = int(rng.integers(IMG_H // 3, IMG_H - h))
            box = (x, y, w, h)
            anns.append(
                {
                    "id": len(anns) + 1,
                    "image_id": i + 1,
                    "category_id": 1,
                    "bbox": [x, y, w, h],
                    "area": w * h,
                    "iscrowd": 0,
                }
            )
        cv2.imwrite(str(root / name), draw_frame(box, rng), [cv2.IMWRITE_JPEG_QUALITY, 95])
        images.append(
            {"id": i + 1, "file_name": name, "width": IMG_W, "height": IMG_H, "stamp_ns": stamp}
        )
    coco = {
        "images": images,
        "annotations": anns,
        "categories": [{"id": 1, "name": "autorally"}],
    }
    (root / "boxes.json").write_text(json.dumps(coco))
    (root / "manifest.json").write_text(json.dumps({"split": split, "seed": seed}))
    return root


@pytest.fixture(scope="session")
def box_runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A parent directory of three runs: ``run_a`` (train, 9 frames), ``run_b`` (val, 6),
    ``run_c`` (test, 3)."""
    root = tmp_path_factory.mktemp("yolo_runs")
    write_box_run(root / "run_a", 9, seed=1, split="train")
    write_box_run(root / "run_b", 6, seed=2, split="val")
    write_box_run(root / "run_c", 3, seed=3, split="test")
    return root


@pytest.fixture(scope="session")
def box_run_factory() -> Callable[..., Path]:
    """``write_box_run`` as a fixture."""
    return write_box_run
