"""The lane net's shapes, range and size, and the near/far points against hand-computed geometry."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
import torch

from twopoint.control.features import CostMapFeatureConfig, costmap_row_minimum
from twopoint.models.lanecost import features
from twopoint.models.lanecost.model import LaneCostConfig, LaneCostNet, flops, parameter_count

pytestmark = pytest.mark.usefixtures("one_torch_thread")

Cost = Callable[[float, float, float], np.ndarray]


@pytest.mark.parametrize("cfg", [LaneCostConfig(), LaneCostConfig(channels=4, depth=3, convs=2)])
def test_forward_shape_and_range(cfg: LaneCostConfig) -> None:
    net = LaneCostNet(cfg)
    x = torch.rand(2, 3, 128, 160)
    y = net(x)
    yd = y.detach()
    assert y.shape == (2, 1, 128, 160)
    assert float(yd.min()) >= 0.0 and float(yd.max()) <= 1.0
    y.mean().backward()  # trainable end to end
    assert all(p.grad is not None for p in net.parameters())


def test_no_fully_connected_layer_and_size() -> None:
    net = LaneCostNet()
    assert not any(isinstance(m, torch.nn.Linear) for m in net.modules())
    assert any(isinstance(m, torch.nn.ConvTranspose2d) for m in net.modules())
    assert any(isinstance(m, torch.nn.AvgPool2d) for m in net.modules())
    # leaky decoder units: with ReLUs they die inside the lane and the trough comes out flat
    assert not any(isinstance(m, torch.nn.ReLU) for m in net.decoder)
    assert 50_000 < parameter_count(net) < 500_000
    f = flops(net)
    assert 1e7 < f < 1e9  # per 3x128x160 frame
    assert flops(net, batch=2) == 2 * f


def test_bad_depth_is_refused() -> None:
    with pytest.raises(ValueError, match="divisible"):
        LaneCostNet(LaneCostConfig(depth=6))


def test_the_rows_read_lie_at_the_cars_look_ahead_distances() -> None:
    """The map rows the lane-net features read must be the car's own look-ahead points l_n and
    l_f (the centerline stack's CenterlineFeatureConfig) to within one pixel (1/15 m); and a cost
    minimum drawn at a known pixel is found at that distance."""
    from twopoint.control.features import CenterlineFeatureConfig

    look = CenterlineFeatureConfig()
    for rows_up, want_m in (
        (features.NEAR_ROWS_UP, look.near_m),
        (features.FAR_ROWS_UP, look.far_m),
    ):
        got = features.pixel_forward_m(features.image_row(rows_up))
        assert abs(got - want_m) <= 1.0 / 15.0, (rows_up, got, want_m)
    cost = np.ones((1, 128, 160), np.float32)
    cost[0, :, 100] = 0.0  # a straight trough 20.5 px (1.367 m) right of the centre column 79.5
    p = features.points(torch.from_numpy(cost))
    assert float(p["near_col"][0]) == pytest.approx(100.0, abs=0.5)
    assert features.pixel_left_m(100.0) == pytest.approx(-20.5 / 15.0)


@pytest.mark.parametrize("a,b", [(0.0, 0.0), (0.3, 0.0), (-0.2, 0.1), (0.5, -0.12)])
def test_points_of_a_straight_centerline(a: float, b: float, lane_cost: Cost) -> None:
    """y_left = a + b x: at row x_r the minimum is at column 79.5 - 15 (a + b x_r), exactly (the
    cost is quadratic across the row), and theta = atan2(a + b x_r, x_r)."""
    cost = lane_cost(a, b, 0.0)
    p = features.points(torch.from_numpy(cost)[None])
    for name, rows_up in (("near", 15), ("far", 45)):
        x = (rows_up + 0.5) / 15.0
        y = a + b * x
        assert float(p[f"{name}_col"][0]) == pytest.approx(79.5 - 15.0 * y, abs=1e-4)
        assert float(p[f"theta_{name}"][0]) == pytest.approx(math.atan2(y, x), abs=1e-5)


def test_subpixel_minimum_matches_the_controllers(lane_cost: Cost) -> None:
    cost = lane_cost(0.23, 0.05, 0.01)
    cfg = CostMapFeatureConfig()
    for rows_up in (15, 45):
        ours = float(features.row_minimum(cost, rows_up))
        theirs = costmap_row_minimum(cost[127 - rows_up], cfg)
        assert ours == pytest.approx(theirs, abs=1e-4)  # float32 here, float64 there


def test_errors_of_a_shifted_prediction(lane_cost: Cost) -> None:
    label = torch.from_numpy(lane_cost(0.0, 0.0, 0.0))[None, None]
    pred = torch.from_numpy(lane_cost(2.0 / 15.0, 0.0, 0.0))[None, None]  # 2 px to the left
    e = features.point_errors(pred, label)
    assert float(e["near_col_px"][0]) == pytest.approx(2.0, abs=1e-4)
    assert float(e["far_col_px"][0]) == pytest.approx(2.0, abs=1e-4)
    assert float(e["theta_near_deg"][0]) == pytest.approx(
        math.degrees(math.atan2(2, 15.5)), abs=1e-3
    )
    assert float(e["theta_far_deg"][0]) == pytest.approx(
        math.degrees(math.atan2(2, 45.5)), abs=1e-3
    )
    # numpy and (H, W) input
    assert float(features.row_minimum(np.asarray(label[0, 0]), 15)) == pytest.approx(79.5)


def test_trough_centre_of_a_bowl_and_of_a_plateau(lane_cost: Cost) -> None:
    cost = torch.from_numpy(lane_cost(0.2, 0.05, 0.0))[None]
    for rows_up in (15, 45):
        exact = float(features.row_minimum(cost, rows_up)[0])
        assert float(features.row_trough_centre(cost, rows_up)[0]) == pytest.approx(exact, abs=0.05)
    plateau = torch.ones(1, 128, 160)
    plateau[:, :, 60:91] = 0.3  # a flat trough centred on column 75
    plateau[:, :, 60] = 0.299  # whose argmin is at its left end
    assert float(features.row_minimum(plateau, 15)[0]) == pytest.approx(60.0, abs=0.5)
    assert float(features.row_trough_centre(plateau, 15)[0]) == pytest.approx(75.0, abs=0.01)
