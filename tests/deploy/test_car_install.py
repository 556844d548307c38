"""The car-sized install: a fresh virtual environment with the project (``--no-deps``) and only the
car's packages runs ``twopoint replay`` in both modes (the same commands as the full install; in
following mode the detector runs on every frame) and imports the ROS node's modules, with no
torch, torchvision, lightning, gtsam or onnx among its modules.

The car set is numpy, opencv-python-headless, onnxruntime, pyyaml and hydra-core, plus what the
runtime still imports beyond it (:data:`STILL_NEEDED`: scipy for the track spline and the TPVDCM
discretisation, rosbags for reading bags, tqdm for replay's progress).
"""

from __future__ import annotations

import itertools
import subprocess
import sys
import venv
from pathlib import Path

import numpy as np
import pytest
import torch
from cli_helpers import twopoint

from twopoint.bags import read_messages
from twopoint.camera import CameraModel
from twopoint.deploy.bundle import build_bundle
from twopoint.deploy.config import VehicleConfig
from twopoint.models.common.onnx_export import export_onnx
from twopoint.models.lanecost.module import LaneCostModule
from twopoint.models.yolov2.module import YoloV2Module

CAR_SET = ("numpy", "opencv-python-headless", "onnxruntime", "pyyaml", "hydra-core")
STILL_NEEDED = ("scipy", "rosbags", "tqdm")
REPO = Path(__file__).resolve().parents[2]
MODES = ("lanecost", "follow")
HEAVY = ("torch", "torchvision", "lightning", "gtsam", "onnx", "matplotlib")


@pytest.mark.slow
def test_car_venv_replays_and_imports_the_node(tmp_path: Path) -> None:
    env_dir = tmp_path / "car"
    venv.create(env_dir, with_pip=True)
    py = str(env_dir / "bin" / "python")
    pip = [py, "-m", "pip", "install", "-q", "--disable-pip-version-check"]
    subprocess.run([*pip, *CAR_SET, *STILL_NEEDED], check=True, timeout=900)
    subprocess.run([*pip, "--no-deps", str(REPO)], check=True, timeout=600)
    # a bag and a bundle from the full install
    res = twopoint(
        tmp_path,
        "simulate",
        "world=ideal",
        "scenario=follow",
        "duration_s=3",
        "seed=0",
        f"out={tmp_path / 'sim'}",
        "progress=false",
        timeout=600,
    )
    assert res.returncode == 0, res.stderr
    bag = tmp_path / "sim" / "follow.bag"
    torch.manual_seed(0)
    export_onnx(LaneCostModule(net={"channels": 4, "depth": 3}).eval(), tmp_path / "lane.onnx")
    det = YoloV2Module("yolov2-tiny-voc", classes=1, width=160, height=128).eval()
    export_onnx(det, tmp_path / "det.onnx")
    bundle = build_bundle(
        tmp_path / "bundle",
        tmp_path / "lane.onnx",
        tmp_path / "det.onnx",
        VehicleConfig(),
        CameraModel.autorally(),
    )
    outs = {}
    for (name, exe), mode in itertools.product((("car", py), ("full", sys.executable)), MODES):
        out = tmp_path / f"replay_{name}_{mode}"
        r = subprocess.run(
            [
                exe,
                "-m",
                "twopoint.cli",
                "replay",
                f"bag={bag}",
                f"bundle={bundle}",
                f"mode={mode}",
                f"out={out}",
                "progress=false",
            ],
            capture_output=True,
            text=True,
            timeout=600,
            cwd=tmp_path,
        )
        assert r.returncode == 0, r.stderr
        outs[name, mode] = [
            m.msg.steering for m in read_messages(out / "replay.bag", ["/tpvdcm/chassisCommand"])
        ]
    for mode in MODES:
        assert len(outs["car", mode]) > 100
        np.testing.assert_array_equal(outs["car", mode], outs["full", mode])
    probe = (
        "import sys\n"
        "import twopoint.deploy.vehicle, twopoint.deploy.replay_command\n"
        "import twopoint.deploy.ros.node, twopoint.deploy.ros.messages, twopoint.deploy.ros.commands\n"
        f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))\n"
    )
    r = subprocess.run([py, "-c", probe], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"
