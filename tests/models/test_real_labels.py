"""Both data modules on a real labelled run: autolabel's output of a simulated field-world
following run (ground-truth poses), not a synthetic directory."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from autolabel_helpers import FollowRun, label

from twopoint.models.lanecost.data import LaneCostDataModule
from twopoint.models.yolov2.data import BoxDataModule


@pytest.fixture(scope="module")
def real_run(field_follow: FollowRun, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("real") / "follow"
    label(field_follow, out, poses=field_follow.gt, lead_poses=field_follow.lead_gt, stride=8)
    return out


def test_lanecost_data_of_a_real_run(real_run: Path) -> None:
    dm = LaneCostDataModule(dirs=[str(real_run)], cache=False, augment=False)
    dm.use_for_test("all")
    dm.setup("test")
    ds = dm.datasets["test"]
    names = sorted((real_run / "costmaps").iterdir())
    assert len(ds) == len(names) > 90
    item = ds[0]
    image, target = item["image"], item["cost"]
    assert tuple(image.shape) == (3, 128, 160) and tuple(target.shape) == (1, 128, 160)
    label16 = cv2.imread(str(names[0]), cv2.IMREAD_UNCHANGED).astype(np.float32) / 65535
    np.testing.assert_allclose(target.numpy()[0], label16, atol=1e-6)


def test_yolov2_data_of_a_real_run(real_run: Path) -> None:
    dm = BoxDataModule(dirs=[str(real_run)], width=160, height=128, augment=False)
    ds = dm.dataset("train", train=False)
    image, target = ds[0]
    assert tuple(image.shape) == (3, 128, 160)
    x0, y0, x1, y1 = target["orig_boxes"][0].tolist()
    assert 0 <= x0 < x1 <= 640 and 0 <= y0 < y1 <= 512  # the lead, in frame pixels
