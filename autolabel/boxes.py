"""The leading car's box in the trailing car's image (the paper's Eq. 3).

``r ~ K cam_T_base(trailing) base_T_world(trailing) world_T_base(lead) q`` over the 8 corners ``q``
of the AutoRally body box, then the axis-aligned box around the projected corners, clipped to the
image. A box is dropped, with its reason, when a corner is behind the camera, when it lies outside
the image, or when clipping keeps less than ``min_visible_fraction`` of its area.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from twopoint.camera import CameraModel, car_box_px


class Drop(StrEnum):
    """Why a projected box was not kept as a label."""

    BEHIND = "behind_camera"
    OUTSIDE = "outside_image"
    CLIPPED = "mostly_clipped"
    SMALL = "too_small"
    LEAD_OUTSIDE_POSES = "lead_outside_poses"


@dataclass
class BoxConfig:
    """Which projected boxes are kept."""

    min_visible_fraction: float = 0.5  # clipped area / unclipped area below this: dropped
    min_size_px: float = 0.0  # clipped width or height below this: dropped (0 keeps all)


@dataclass(frozen=True)
class BoxLabel:
    """A kept box (x0, y0, x1, y1 in pixels, clipped to the image), or the reason it was dropped."""

    xyxy: tuple[float, float, float, float] | None
    drop: Drop | None
    unclipped: tuple[float, float, float, float] | None = None

    @property
    def kept(self) -> bool:
        return self.xyxy is not None

    def touches_border(self, camera: CameraModel, margin_px: float = 1.0) -> bool:
        """Whether the unclipped box reaches within ``margin_px`` of the image edge."""
        if self.unclipped is None:
            return False
        x0, y0, x1, y1 = self.unclipped
        return bool(
            x0 < margin_px
            or y0 < margin_px
            or x1 > camera.width - margin_px
            or y1 > camera.height - margin_px
        )


def project_box(
    camera: CameraModel,
    world_T_ego: np.ndarray,
    world_T_lead: np.ndarray,
    cfg: BoxConfig,
) -> BoxLabel:
    """The lead's box in the ego camera's image, or why there is none."""
    full = car_box_px(camera, world_T_ego, world_T_lead)
    if full is None:
        return BoxLabel(None, Drop.BEHIND)
    x0, y0, x1, y1 = full
    cx0, cy0 = max(x0, 0.0), max(y0, 0.0)
    cx1, cy1 = min(x1, float(camera.width)), min(y1, float(camera.height))
    if cx1 <= cx0 or cy1 <= cy0:
        return BoxLabel(None, Drop.OUTSIDE, full)
    area = (x1 - x0) * (y1 - y0)
    if area <= 0 or (cx1 - cx0) * (cy1 - cy0) < cfg.min_visible_fraction * area:
        return BoxLabel(None, Drop.CLIPPED, full)
    if min(cx1 - cx0, cy1 - cy0) < cfg.min_size_px:
        return BoxLabel(None, Drop.SMALL, full)
    return BoxLabel((cx0, cy0, cx1, cy1), None, full)
