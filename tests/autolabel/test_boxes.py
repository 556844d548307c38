"""Projected boxes against hand-derived pinhole figures, and the drop reasons."""

from __future__ import annotations

import numpy as np
import pytest

from twopoint.autolabel.boxes import BoxConfig, Drop, project_box
from twopoint.camera import CameraModel, mount_matrix

FX, FY, CX, CY = 400.0, 410.0, 320.0, 256.0
MOUNT = (0.127, 0.0, 0.216)


def level_camera() -> CameraModel:
    """A pitch-0 camera at the AutoRally mount."""
    K = np.array([[FX, 0, CX], [0, FY, CY], [0, 0, 1.0]])
    return CameraModel(K=K, width=640, height=512, base_T_cam=mount_matrix(MOUNT, (0, 0, 0)))


def at(x: float, y: float, yaw: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]
    T[:3, 3] = [x, y, 0.095]
    return T


def test_box_of_a_car_straight_ahead() -> None:
    """Lead 4 m ahead, same heading: its rear face (0.445 m behind its base_link) is the nearest;
    depth = 4 - 0.445 - 0.127 m; the box spans +-0.3 m, from 0.305 m above to 0.095 m below base_link
    height (base_link is at the camera's height minus 0.216 m)."""
    box = project_box(level_camera(), at(0, 0), at(4.0, 0), BoxConfig())
    assert box.kept
    depth = 4.0 - 0.445 - 0.127
    x0, y0, x1, y1 = box.xyxy
    assert x0 == pytest.approx(CX - FX * 0.3 / depth, abs=1e-6)
    assert x1 == pytest.approx(CX + FX * 0.3 / depth, abs=1e-6)
    assert y0 == pytest.approx(CY - FY * (0.305 - 0.216) / depth, abs=1e-6)
    assert y1 == pytest.approx(CY + FY * (0.095 + 0.216) / depth, abs=1e-6)


def test_box_of_a_car_to_the_left_is_left_of_centre() -> None:
    box = project_box(level_camera(), at(0, 0), at(5.0, 1.0), BoxConfig())
    assert box.kept and box.xyxy[2] < CX


@pytest.mark.parametrize(
    ("lead", "reason"),
    [
        (at(-3.0, 0.0), Drop.BEHIND),  # behind the trailing car
        (at(0.3, 0.0), Drop.BEHIND),  # overlapping the camera: corners behind its plane
        (at(3.0, 8.0), Drop.OUTSIDE),  # far to the left: projects left of the image
    ],
)
def test_drop_reasons(lead: np.ndarray, reason: Drop) -> None:
    box = project_box(level_camera(), at(0, 0), lead, BoxConfig())
    assert not box.kept and box.drop == reason


def test_mostly_clipped_box_is_dropped_and_a_threshold_of_zero_keeps_it() -> None:
    # at 3 m ahead and 2.2 m left only a sliver of the box is inside the image's left edge
    cam, ego, lead = level_camera(), at(0, 0), at(3.0, 2.35)
    full = project_box(cam, ego, lead, BoxConfig(min_visible_fraction=0.0))
    assert full.kept and full.xyxy[0] == 0.0
    x0u, y0u, x1u, y1u = full.unclipped
    visible = (full.xyxy[2] - full.xyxy[0]) / (x1u - x0u)
    assert 0.0 < visible < 0.5
    assert project_box(cam, ego, lead, BoxConfig(min_visible_fraction=0.5)).drop == Drop.CLIPPED
