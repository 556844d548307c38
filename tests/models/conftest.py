"""Fixtures of the lane-net tests: small autolabel-layout run directories, synthetic but consistent.

Each frame is a pinhole view (320x256, pitched 8 degrees down, camera 0.216 m above the ground
and 0.127 m ahead of base_link, as configs/camera/autorally.yaml) of a flat world: a 3 m grey lane around the centerline ``y_left = a + b x + c x^2``
(in base_link's heading frame) on green grass under a blue sky, with pixel noise, saved as JPEG.
Its cost map is the same centerline in the autolabel geometry: pixel (r, c) centre at
x = (127 - r + 0.5)/15 m, y = (79.5 - c)/15 m, cost = min((2 |y - y_c(x)| / w)^2, 1), 16-bit PNG.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

LANE_W_M = 3.0
CAM_H_M, CAM_X_M = 0.216, 0.127
PITCH_RAD = np.radians(8.0)  # configs/camera/autorally.yaml
IMG_W, IMG_H = 320, 256
FX = FY = 817.5 * IMG_W / 1280


def centerline_cost(a: float, b: float, c: float) -> np.ndarray:
    """The exact 128x160 cost map of the centerline y = a + b x + c x^2 (m, heading frame)."""
    r = np.arange(128)[:, None]
    col = np.arange(160)[None, :]
    x = (127 - r + 0.5) / 15.0
    y = (79.5 - col) / 15.0
    d = np.abs(y - (a + b * x + c * x * x))
    return np.minimum((2.0 * d / LANE_W_M) ** 2, 1.0)


def render_frame(a: float, b: float, c: float, rng: np.random.Generator) -> np.ndarray:
    """BGR uint8 (256, 320, 3) camera view of the lane (camera pitched down by PITCH_RAD)."""
    v, u = np.mgrid[0:IMG_H, 0:IMG_W].astype(np.float64) + 0.5
    xr, yr = (u - IMG_W / 2.0) / FX, (v - IMG_H / 2.0) / FY  # optical ray (right, down, 1)
    fwd = np.cos(PITCH_RAD) - yr * np.sin(PITCH_RAD)
    down = np.sin(PITCH_RAD) + yr * np.cos(PITCH_RAD)
    ground = down > 1e-3
    t = np.where(ground, CAM_H_M / np.maximum(down, 1e-3), 0.0)
    x, y = t * fwd + CAM_X_M, -t * xr
    on_lane = ground & (np.abs(y - (a + b * x + c * x * x)) < LANE_W_M / 2)
    img = np.empty((IMG_H, IMG_W, 3))
    img[:] = (60, 140, 70)  # grass (BGR)
    img[on_lane] = (105, 105, 110)  # asphalt
    img[~ground] = (220, 170, 120)  # sky
    img += rng.normal(0.0, 8.0, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def write_run(root: Path, n: int, seed: int, split: str = "train", manifest: bool = True) -> Path:
    """A run directory of ``n`` frames in the autolabel layout; its (a, b, c) in ``truth.json``."""
    rng = np.random.default_rng(seed)
    (root / "frames").mkdir(parents=True, exist_ok=True)
    (root / "costmaps").mkdir(exist_ok=True)
    truth = {}
    for i in range(n):
        a, b, c = rng.uniform(-0.5, 0.5), rng.uniform(-0.15, 0.15), rng.uniform(-0.04, 0.04)
        stamp = str(1_000_000_000 + 25_000_000 * i)
        cv2.imwrite(str(root / "frames" / f"{stamp}.jpg"), render_frame(a, b, c, rng))
        cost = np.rint(centerline_cost(a, b, c) * 65535).astype(np.uint16)
        cv2.imwrite(str(root / "costmaps" / f"{stamp}.png"), cost)
        truth[stamp] = [a, b, c]
    (root / "truth.json").write_text(json.dumps(truth))
    if manifest:
        m = {"format": "twopoint-autolabel/1", "split": split, "counts": {"labelled": n}}
        (root / "manifest.json").write_text(json.dumps(m))
    return root


@pytest.fixture(scope="session")
def lanecost_runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A parent of three runs: ``run_train`` (24 frames), ``run_val`` (8), ``run_test`` (8), and an
    incomplete ``run_partial`` without manifest (to be skipped)."""
    root = tmp_path_factory.mktemp("lanecost_runs")
    write_run(root / "run_train", 24, 1, "train")
    write_run(root / "run_val", 8, 2, "val")
    write_run(root / "run_test", 8, 3, "test")
    write_run(root / "run_partial", 2, 4, "train", manifest=False)
    return root


@pytest.fixture(scope="session")
def make_run() -> Callable[..., Path]:
    """``write_run`` as a fixture."""
    return write_run


@pytest.fixture(scope="session")
def lane_cost() -> Callable[[float, float, float], np.ndarray]:
    """``centerline_cost`` as a fixture: the exact cost map of y = a + b x + c x^2."""
    return centerline_cost


@pytest.fixture(scope="module")
def one_torch_thread() -> Iterator[None]:
    """One torch thread for a module's tests (restored after): the tiny nets gain nothing from two,
    and two threads crawl on a machine whose other core is busy."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
