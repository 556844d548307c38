"""The car-sized install: a fresh virtual environment with the project (``--no-deps``) and only the
car's packages runs ``twopoint replay`` (the same commands as the full install) and imports the ROS
node's modules, with no torch, torchvision, lightning, gtsam or onnx among its modules.

The car set is numpy, opencv-python-headless, onnxruntime, pyyaml and hydra-core, plus what the
runtime still imports beyond it (:data:`STILL_NEEDED`: scipy for the track spline and the TPVDCM
discretisation, rosbags for reading bags, tqdm for replay's progress).
"""

from __future__ import annotations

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

CAR_SET = ("numpy", "opencv-python-headless", "onnxruntime", "pyyaml", "hydra-core")
STILL_NEEDED = ("scipy", "rosbags", "tqdm")
REPO = Path(__file__).resolve().parents[2]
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
        "scenario=solo",
        "duration_s=3",
        "seed=0",
        f"out={tmp_path / 'sim'}",
        "progress=false",
        timeout=600,
    )
    assert res.returncode == 0, res.stderr
    bag = tmp_path / "sim" / "solo.bag"
    torch.manual_seed(0)
    export_onnx(LaneCostModule(net={"channels": 4, "depth": 3}).eval(), tmp_path / "lane.onnx")
    bundle = build_bundle(
        tmp_path / "bundle", tmp_path / "lane.onnx", None, VehicleConfig(), CameraModel.autorally()
    )
    outs = {}
    for name, exe in (("car", py), ("full", sys.executable)):
        out = tmp_path / f"replay_{name}"
        r = subprocess.run(
            [
                exe,
                "-m",
                "twopoint.cli",
                "replay",
                f"bag={bag}",
                f"bundle={bundle}",
                "mode=lanecost",
                f"out={out}",
                "progress=false",
            ],
            capture_output=True,
            text=True,
            timeout=600,
            cwd=tmp_path,
        )
        assert r.returncode == 0, r.stderr
        outs[name] = [
            m.msg.steering for m in read_messages(out / "replay.bag", ["/tpvdcm/chassisCommand"])
        ]
    assert len(outs["car"]) > 100
    np.testing.assert_array_equal(outs["car"], outs["full"])
    probe = (
        "import sys\n"
        "import twopoint.deploy.vehicle, twopoint.deploy.replay_command\n"
        "import twopoint.deploy.ros.node, twopoint.deploy.ros.messages, twopoint.deploy.ros.commands\n"
        f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))\n"
    )
    r = subprocess.run([py, "-c", probe], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"
