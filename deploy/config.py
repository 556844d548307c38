"""What the vehicle is told: the controller, the car-side stack and the vision runtime's settings.

One :class:`VehicleConfig` is written into a bundle as ``vehicle.yaml`` (``twopoint bundle build``)
and read back by the on-vehicle runtime (:mod:`twopoint.deploy.runtime`). Every figure here is the
car's own (Table I, the steering map, the rows, the look-ahead distances), never the simulator's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from twopoint.control.controllers import TpvdcmControllerConfig
from twopoint.control.features import CostMapFeatureConfig, DetectionFeatureConfig
from twopoint.control.stack import CarConfig
from twopoint.deploy.tracking import FeatureFilterConfig
from twopoint.errors import TwopointError

MODES = ("lanecost", "follow")


@dataclass
class RuntimeConfig:
    """The vision runtime: per-frame lane net, asynchronous detector, watchdog (s, Hz)."""

    mode: str = "lanecost"  # lanecost | follow (the detector gives theta_far)
    speed_mps: float = 4.0  # target speed of the speed PID
    watchdog_s: float = 0.2  # newest frame older than this (exposure stamp): zero throttle, brake
    lead_timeout_s: float = 0.5  # leading car unseen longer than this: theta_far from the cost map
    detector_rate_hz: float = 20.0  # the detector's own rate (a worker thread); <= 0: every frame
    detector_async: bool = True  # false: the detector runs inline (replays that must be repeatable)
    threads: int = 1  # onnxruntime intra-op threads per session
    # no rectification: the lane net's JPEG is decoded at the smallest of 1/2, 1/4 of its size
    # that is still at least its input (libjpeg's scaled inverse DCT, docs/runtime.md), then
    # resized as in training (following mode's detector decodes it whole); false: always whole
    reduced_decode: bool = True
    # the angles are rotated by the yaw the car turns from the frame's exposure to when the command
    # acts (the gyro and the controller's lag model), so late frames steer as if they were fresh
    compensate_latency: bool = True
    # the motion that compensation predicts with: ``commands`` (the runtime's own, on the car),
    # ``recorded`` (the wheel speeds, gyro and /chassisState steering of a replayed bag, where the
    # commands do not act: deploy/motion.py) or ``auto`` (recorded while /chassisState names
    # another steering commander than this controller, commands otherwise)
    motion: str = "auto"
    costmap: CostMapFeatureConfig = field(default_factory=CostMapFeatureConfig)
    # which angles steer: the lane and lead tracks (track) or each frame's own (none, the paper)
    features: FeatureFilterConfig = field(default_factory=FeatureFilterConfig)
    detection: DetectionFeatureConfig = field(default_factory=DetectionFeatureConfig)
    nms_iou: float = 0.3  # the detector's NMS IoU (one car per frame)
    # following: the speed target is speed_mps + gap_kp (range - gap_m), in [0, gap_max_factor *
    # speed_mps], while the leading car is seen; the range is where the box's bottom edge meets the
    # ground (m from base_link to the leading car's rear)
    gap_m: float = 3.0
    gap_kp: float = 0.8  # m/s of speed per m of range error
    gap_max_factor: float = 1.3


@dataclass
class VehicleConfig:
    """Everything in a bundle's ``vehicle.yaml``."""

    controller: TpvdcmControllerConfig = field(default_factory=TpvdcmControllerConfig)
    car: CarConfig = field(default_factory=CarConfig)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)


# ----- the schema's ranges -------------------------------------------------------------------------
# (key, lower bound, inclusive?, upper bound or None, inclusive?): what the runtime can run. Types and
# unknown keys are the structured config's; these are the values a typed field still must not take.
_RANGES: tuple[tuple[str, float, bool, float | None, bool], ...] = (
    ("runtime.speed_mps", 0.0, False, None, False),
    ("car.rate_hz", 0.0, False, None, False),
    ("car.rest_s", 0.0, True, None, False),
    ("car.localizer_lag_s", 0.0, True, None, False),
    ("car.vehicle.lf_m", 0.0, False, None, False),
    ("car.vehicle.lr_m", 0.0, False, None, False),
    ("car.vehicle.mass_kg", 0.0, False, None, False),
    ("car.vehicle.yaw_inertia_kgm2", 0.0, False, None, False),
    ("car.vehicle.cornering_stiffness_front_per_load", 0.0, False, None, False),
    ("car.vehicle.cornering_stiffness_rear_per_load", 0.0, False, None, False),
    ("car.vehicle.max_steer_deg", 0.0, False, 90.0, False),
    ("car.vehicle.servo_tau_s", 0.0, False, None, False),
    ("car.vehicle.servo_rate_rps", 0.0, False, None, False),
    ("car.vehicle.actuation_delay_s", 0.0, True, None, False),
    ("car.speed_pid.target_mps", 0.0, False, None, False),
    ("car.speed_pid.i_limit", 0.0, True, None, False),
    ("car.speed_pid.d_filter_s", 0.0, True, None, False),
    ("car.speed_pid.max_throttle", -1.0, True, 1.0, True),
    ("car.speed_pid.min_throttle", -1.0, True, 1.0, True),
    ("car.features.near_m", 0.0, False, None, False),
    ("car.features.far_m", 0.0, False, None, False),
    ("car.features.max_offset_m", 0.0, False, None, False),
    ("car.delay_estimation.window_s", 0.0, False, None, False),
    ("car.delay_estimation.update_s", 0.0, False, None, False),
    ("car.delay_estimation.max_delay_s", 0.0, True, None, False),
    ("car.delay_estimation.step_s", 0.0, False, None, False),
    ("car.delay_estimation.keep", 1.0, True, None, False),
    ("car.delay_estimation.fit_ticks", 1.0, True, None, False),
    ("controller.model.T_N", 0.0, True, None, False),
    ("controller.model.T_P", 0.0, True, None, False),
    ("controller.model.T_L", 0.0, True, None, False),
    ("controller.model.T_I", 0.0, True, None, False),
    ("controller.steering.gain_radius_m", 0.0, True, None, False),
    ("controller.steering.gain_rad_per_torque", 0.0, True, None, False),
    ("controller.steering.gain_scale", 0.0, False, None, False),
    ("runtime.watchdog_s", 0.0, False, None, False),
    ("runtime.lead_timeout_s", 0.0, False, None, False),
    ("runtime.threads", 1.0, True, None, False),
    ("runtime.costmap.near_row", 0.0, True, 128.0, False),
    ("runtime.costmap.far_row", 0.0, True, 128.0, False),
    ("runtime.costmap.min_contrast", 0.0, True, None, False),
    ("runtime.costmap.edge_margin_px", 0.0, True, 80.0, False),
    ("runtime.costmap.ambiguity_ratio", 0.0, True, 1.0, True),
    ("runtime.detection.min_confidence", 0.0, True, 1.0, False),
    ("runtime.nms_iou", 0.0, False, 1.0, True),
    ("runtime.gap_m", 0.0, False, None, False),
    ("runtime.gap_kp", 0.0, True, None, False),
    ("runtime.gap_max_factor", 0.0, False, None, False),
)
_CHOICES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("runtime.mode", MODES),
    ("runtime.costmap.angle", ("paper", "pixel_centres")),
    ("runtime.detection.form", ("pinhole", "paper_linear")),
)


def _get(cfg: Any, key: str) -> Any:
    for part in key.split("."):
        cfg = getattr(cfg, part, None)
    return cfg


def _bounds(lo: float, lo_in: bool, hi: float | None, hi_in: bool) -> str:
    low = f"{'>=' if lo_in else '>'} {lo:g}"
    return low if hi is None else f"{low} and {'<=' if hi_in else '<'} {hi:g}"


def validate_vehicle(vehicle: VehicleConfig, prefix: str = "") -> None:
    """TwopointError naming ``<prefix><key>=<value>`` for the first value the runtime cannot run
    (a non-finite or out-of-range number, an unknown choice, near look-ahead beyond far)."""
    for key, lo, lo_in, hi, hi_in in _RANGES:
        v = _get(vehicle, key)
        if not isinstance(v, int | float) or isinstance(v, bool):
            continue  # a controller without this field (pure pursuit, Stanley)
        ok = math.isfinite(v) and (v >= lo if lo_in else v > lo)
        ok = ok and (hi is None or (v <= hi if hi_in else v < hi))
        if not ok:
            raise TwopointError(f"{prefix}{key}={v}: must be {_bounds(lo, lo_in, hi, hi_in)}")
    for key, choices in _CHOICES:
        v = _get(vehicle, key)
        if v not in choices:
            raise TwopointError(f"{prefix}{key}={v}: choose one of {', '.join(choices)}")
    c = vehicle.car.speed_pid
    if c.min_throttle > c.max_throttle:
        raise TwopointError(
            f"{prefix}car.speed_pid.min_throttle={c.min_throttle}: above max_throttle={c.max_throttle}"
        )
    f = vehicle.car.features
    if f.near_m >= f.far_m:
        raise TwopointError(f"{prefix}car.features.near_m={f.near_m}: must be < far_m={f.far_m}")
    r = vehicle.runtime.costmap
    if r.near_row >= r.far_row:
        raise TwopointError(
            f"{prefix}runtime.costmap.near_row={r.near_row}: must be < far_row={r.far_row}"
        )
