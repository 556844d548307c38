"""Tyre forces: Pacejka magic formula (lateral) with a friction-ellipse limit for combined slip.

Plain ``math`` on floats: this runs inside the 400 Hz vehicle step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class TyreParams:
    """Magic-formula coefficients of one axle's tyres on dirt.

    ``Fy = mu Fz D sin(C atan(B a - E (B a - atan(B a))))`` with slip angle ``a`` in rad. The
    cornering stiffness per unit load is B*C*D (about 8 /rad for the front, 9 /rad for the rear:
    a slightly understeering car). mu 0.85 is a packed-dirt figure.
    """

    B: float = 6.0
    C: float = 1.4
    D: float = 1.0
    E: float = 0.1
    mu: float = 0.85


def lateral_force_n(alpha_rad: float, fz_n: float, p: TyreParams, mu_scale: float = 1.0) -> float:
    """Lateral force (N, along the wheel's left axis) for slip angle ``alpha_rad`` (positive when
    the wheel's velocity points to the right of its heading, so the force pushes left);
    ``mu_scale`` multiplies mu (the surface under the tyre: dirt patches)."""
    ba = p.B * alpha_rad
    return p.mu * mu_scale * fz_n * p.D * math.sin(p.C * math.atan(ba - p.E * (ba - math.atan(ba))))


def combined_forces_n(
    fx_n: float, alpha_rad: float, fz_n: float, p: TyreParams, mu_scale: float = 1.0
) -> tuple[float, float]:
    """Longitudinal and lateral force of an axle within the friction ellipse ``mu Fz``.

    The longitudinal demand ``fx_n`` (drive or brake) is capped at 0.95 mu Fz; the lateral force
    gets what is left of the friction circle. ``mu_scale`` multiplies mu.
    """
    fmax = p.mu * mu_scale * fz_n
    cap = 0.95 * fmax
    if fx_n > cap:
        fx_n = cap
    elif fx_n < -cap:
        fx_n = -cap
    fy = lateral_force_n(alpha_rad, fz_n, p, mu_scale)
    rest = math.sqrt(max(fmax * fmax - fx_n * fx_n, 0.0))
    if fy > rest:
        fy = rest
    elif fy < -rest:
        fy = -rest
    return fx_n, fy
