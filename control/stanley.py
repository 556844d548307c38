"""Stanley steering (Thrun et al. 2006), a baseline for the driver model on the same loop.

``delta = psi_e + atan(k e / (k_soft + v))``: ``psi_e`` the path heading minus the vehicle heading,
``e`` the cross-track distance of the FRONT axle to the path, positive when the path lies to the
car's left; both from the (surveyed) centerline. Left positive, radians; the steering map clips the
angle and converts it to a command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twopoint.control.features import wrap_pi
from twopoint.track import Track


@dataclass
class StanleyConfig:
    gain: float = 1.5  # k, 1/s
    soft_mps: float = 1.0  # k_soft, keeps the term finite at low speed


def stanley_steer_rad(
    track: Track,
    x_m: float,
    y_m: float,
    yaw_rad: float,
    speed_mps: float,
    cfg: StanleyConfig,
    lf_m: float,
) -> float:
    """Front-wheel angle (rad, left positive) for base_link at (x, y, yaw) in the track frame;
    ``lf_m`` is base_link (CoG) to the front axle."""
    fx = x_m + lf_m * math.cos(yaw_rad)
    fy = y_m + lf_m * math.sin(yaw_rad)
    pr = track.project(np.array([[fx, fy]]))
    psi_e = wrap_pi(float(track.heading(pr.s_m[0])) - yaw_rad)
    e_path_left = -float(pr.lateral_m[0])  # car left of the path -> path is to the right
    return psi_e + math.atan2(cfg.gain * e_path_left, cfg.soft_mps + max(0.0, speed_mps))
