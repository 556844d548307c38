"""Open loop over ROS: ``rosbag play --clock`` of a recorded run into ``twopoint ros car``, its
commands taken with ``rosbag record``, against ``twopoint replay`` of the same bag.

The lane net is a real onnxruntime session of a hand-set net (:class:`TroughNet`) whose cost
trough moves with the frame's left/right colour balance, so the steering varies with the frames
(a seeded random net shows no trough and both sides would hold zero): the test is about the node
giving replay's commands at replay's times, not about the net's accuracy.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from cli_helpers import twopoint
from ros_helpers import needs_ros

from twopoint.camera import CameraModel
from twopoint.deploy.bundle import build_bundle
from twopoint.deploy.config import VehicleConfig
from twopoint.experiments.ros_procs import open_loop
from twopoint.models.common.onnx_export import export_onnx
from twopoint.models.lanecost.model import LaneCostConfig, LaneCostNet

pytestmark = needs_ros


class TroughNet(LaneCostNet):
    """Cost ((col - c0) / 25)^2 clipped to 1 on every row, c0 = 79.5 + 400 x (mean green of the
    right half - of the left half): a lane whose centre follows the frame's balance."""

    def __init__(self) -> None:
        super().__init__(LaneCostConfig(channels=4, depth=3))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        g = x[:, 1]
        c0 = 79.5 + 400.0 * (g[:, :, 80:].mean(dim=(1, 2)) - g[:, :, :80].mean(dim=(1, 2)))
        cols = torch.arange(160, dtype=x.dtype)
        cost = ((cols[None, :] - c0[:, None]) / 25.0).pow(2).clamp(0.0, 1.0)
        return cost[:, None, None, :].expand(x.shape[0], 1, 128, 160).contiguous()


@pytest.fixture(scope="module")
def trough_bundle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("trough")
    export_onnx(TroughNet().eval(), d / "lanecost.onnx")
    return build_bundle(
        d / "car", d / "lanecost.onnx", None, VehicleConfig(), CameraModel.autorally()
    )


def test_node_over_a_played_bag_gives_replays_commands(
    roscore: object, trough_bundle: Path, tmp_path: Path
) -> None:
    res = twopoint(
        tmp_path,
        "simulate",
        "world=field",
        "scenario=solo",
        "duration_s=8",
        "seed=3",
        f"out={tmp_path / 'sim'}",
        "progress=false",
        timeout=600,
    )
    assert res.returncode == 0, res.stderr
    r = open_loop(
        str(trough_bundle),
        str(tmp_path / "sim" / "solo.bag"),
        "lanecost",
        tmp_path / "ol",
        rate=0.25,
    )
    import numpy as np

    from twopoint.experiments.ros_procs import commands

    ol = tmp_path / "ol"
    frames = len((ol / "replay" / "replay.csv").read_text().splitlines()) - 1
    used = len((ol / "car.csv").read_text().splitlines()) - 1
    if used < 0.9 * frames:
        pytest.skip(
            f"the node ran the net on {used} of {frames} frames (the rest replaced by newer ones "
            "while it was busy): this machine is too loaded to compare it with replay frame by frame"
        )
    ref = commands(ol / "replay" / "replay.bag", "/tpvdcm/chassisCommand")
    steer = ref[1][ref[2] < 1.0]
    assert float(steer.std()) > 0.02  # the replay's steering varies: not two constant streams
    # the node ticks on its own timer: a frame can reach it one tick earlier or later than in the
    # replay, which changes the command by at most the replay's own change over one tick
    one_tick = np.abs(np.diff(steer))
    d = r["steering_abs_diff"]
    assert r["aligned_commands"] > 150, r  # 8 s at 40 Hz less the 1.5 s braked start
    assert d["median"] <= max(0.02, float(np.median(one_tick))), r
    assert d["p99"] <= max(0.10, float(np.percentile(one_tick, 99))), r
