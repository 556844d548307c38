"""Pure-pursuit baseline on the (surveyed) centerline, around the shared geometry of
:func:`twopoint.control.pure_pursuit.pure_pursuit_steer_rad`.

The look-ahead point is on the centerline ``lookahead = max(min_lookahead_m, lookahead_s * v)``
metres of arc beyond the rear axle's projection; it is expressed in the rear-axle frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twopoint.control.pure_pursuit import pure_pursuit_steer_rad
from twopoint.sim.track import Track


@dataclass
class PurePursuitConfig:
    lookahead_s: float = 0.5  # seconds of travel
    min_lookahead_m: float = 1.5
    rear_axle_m: float = 0.23  # CoG to rear axle (AutoRally)
    wheelbase_m: float = 0.57


def pursuit_steer_rad(
    track: Track, x_m: float, y_m: float, yaw_rad: float, speed_mps: float, cfg: PurePursuitConfig
) -> float:
    """Front-wheel angle (rad, left positive) for base_link at (x, y, yaw) in the track frame."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    rx, ry = x_m - cfg.rear_axle_m * c, y_m - cfg.rear_axle_m * s
    s0 = float(track.project(np.array([[rx, ry]])).s_m[0])
    ld = max(cfg.min_lookahead_m, cfg.lookahead_s * max(0.0, speed_mps))
    tx, ty = track.position(s0 + ld)
    dx, dy = float(tx) - rx, float(ty) - ry
    return pure_pursuit_steer_rad((c * dx + s * dy, -s * dx + c * dy), cfg.wheelbase_m)
