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
    d = r["steering_abs_diff"]
    assert r["aligned_commands"] > 150, r  # 8 s at 40 Hz less the 1.5 s braked start
    # the replay's steering varies: the agreement is not two constant streams
    from twopoint.experiments.ros_procs import commands

    ref = commands(tmp_path / "ol" / "replay" / "replay.bag", "/tpvdcm/chassisCommand")
    assert float(ref[1][ref[2] < 1.0].std()) > 0.02
    assert d["median"] <= 0.02, r
    assert d["p99"] <= 0.10, r
