"""Pure-pursuit baseline on the (surveyed) centerline, around the shared geometry of
:func:`twopoint.pursuit.pure_pursuit_steer_rad`.

The look-ahead point is on the centerline ``lookahead = max(min_lookahead_m, lookahead_s * v)``
metres of arc beyond the rear axle's projection; it is expressed in the rear-axle frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twopoint.pursuit import pure_pursuit_steer_rad
from twopoint.track import Track


@dataclass
class PurePursuitConfig:
    lookahead_s: float = 0.5  # seconds of travel
    min_lookahead_m: float = 1.5


def pursuit_steer_rad(
    track: Track,
    x_m: float,
    y_m: float,
    yaw_rad: float,
    speed_mps: float,
    cfg: PurePursuitConfig,
    lr_m: float,
    wheelbase_m: float,
) -> float:
    """Front-wheel angle (rad, left positive) for base_link at (x, y, yaw) in the track frame;
    ``lr_m`` is base_link (CoG) to the rear axle."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    rx, ry = x_m - lr_m * c, y_m - lr_m * s
    s0 = float(track.project(np.array([[rx, ry]])).s_m[0])
    ld = max(cfg.min_lookahead_m, cfg.lookahead_s * max(0.0, speed_mps))
    tx, ty = track.position(s0 + ld)
    dx, dy = float(tx) - rx, float(ty) - ry
    return pure_pursuit_steer_rad((c * dx + s * dy, -s * dx + c * dy), wheelbase_m)
