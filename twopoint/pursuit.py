"""Pure-pursuit steering geometry, shared by the simulated drivers and the car-side baseline."""

from __future__ import annotations

import math


def pure_pursuit_steer_rad(target_body_xy_m: tuple[float, float], wheelbase_m: float) -> float:
    """Front-wheel angle (rad, left positive) whose arc from the rear axle passes the target.

    ``target_body_xy_m`` is the look-ahead point in the rear-axle frame (x forward, y left, m).
    Curvature ``k = 2 y / d^2`` (d = distance to the target), angle ``atan(L k)``. A target behind
    the axle steers at full curvature towards its side.
    """
    x, y = float(target_body_xy_m[0]), float(target_body_xy_m[1])
    d2 = x * x + y * y
    if d2 < 1e-12:
        return 0.0
    if x <= 0.0:  # behind: turn as hard as the geometry of a point at the side allows
        d2 = y * y
    return math.atan(wheelbase_m * 2.0 * y / d2)
