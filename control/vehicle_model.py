"""The car-side stack's own model of the vehicle: nominal AutoRally figures, never the simulator's.

The controller, the servo pre-compensation and the pose prediction use these numbers. They are the
published AutoRally dimensions (twopoint.autorally) and estimates of what is not published; on a
real car they are what you measured, in the simulator they may differ from the simulated chassis
on purpose (model mismatch). Nothing in here refers to a simulator object.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path

import yaml

from twopoint import autorally as ar
from twopoint.errors import TwopointError


@dataclass
class VehicleModelConfig:
    """Nominal chassis, steering and actuation figures the car-side stack assumes (SI units)."""

    lf_m: float = ar.LF_M  # CoG to front axle
    lr_m: float = ar.LR_M  # CoG to rear axle
    mass_kg: float = ar.MASS_KG
    yaw_inertia_kgm2: float = 1.2  # estimate: ~half a uniform 22 kg slab of 1.0 x 0.6 m
    # lateral tyre stiffness per unit axle load (1/rad), the magic formula's mu*D*C*B on packed dirt
    cornering_stiffness_front_per_load: float = 6.783
    cornering_stiffness_rear_per_load: float = 7.616
    max_steer_deg: float = ar.MAX_STEER_DEG  # wheel angle at steering command +-1
    servo_tau_s: float = ar.SERVO_TAU_S  # steering servo first-order lag
    servo_rate_rps: float = ar.SERVO_RATE_RPS  # steering servo rate limit (wheel angle)
    # tick -> command at the chassis (compute, serial link, the chassis's loop): a prior, mid-range
    # of what hobby-servo cars show; the online fit (control/delay_estimation.py) replaces it
    actuation_delay_s: float = 0.04
    # the steering linkage as calibrated (twopoint calibrate vehicle): front-wheel angle (rad, left
    # positive) = steering_gain * (-command * max_steer) + steering_offset_rad
    steering_gain: float = 1.0
    steering_offset_rad: float = 0.0

    @property
    def wheelbase_m(self) -> float:
        return self.lf_m + self.lr_m


def load_vehicle_overrides(
    path: str | Path, base: VehicleModelConfig | None = None
) -> VehicleModelConfig:
    """``base`` (default: the nominal car) with the overrides of the YAML file ``path``.

    Every key must be a ``VehicleModelConfig`` field and every value a finite number in its range;
    otherwise TwopointError naming the file and the key.
    """
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text())
    except OSError as exc:
        raise TwopointError(f"{p}: cannot read the vehicle overrides: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise TwopointError(f"{p}: not YAML: {' '.join(str(exc).split())}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise TwopointError(f"{p}: expected a mapping of VehicleModelConfig fields")
    known = {f.name for f in fields(VehicleModelConfig)}
    out = base or VehicleModelConfig()
    changes: dict[str, float] = {}
    for key, value in data.items():
        if key not in known:
            raise TwopointError(f"{p}: {key}: unknown key; known: {', '.join(sorted(known))}")
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
        ):
            raise TwopointError(f"{p}: {key}: {value!r} is not a finite number")
        lo, lo_open, hi = _RANGES.get(key, (0.0, True, math.inf))
        if not ((value > lo if lo_open else value >= lo) and value <= hi):
            rng = f"{'(' if lo_open else '['}{lo}, {hi}]"
            raise TwopointError(f"{p}: {key}: {value} is out of range {rng}")
        changes[key] = float(value)
    return replace(out, **changes)


# key -> (low, low open, high) of the loader's check
_RANGES: dict[str, tuple[float, bool, float]] = {
    "steering_offset_rad": (-0.2, False, 0.2),
    "steering_gain": (0.5, False, 2.0),
    "actuation_delay_s": (0.0, False, 1.0),
    "servo_tau_s": (0.0, True, 1.0),
    "max_steer_deg": (0.0, True, 90.0),
}
