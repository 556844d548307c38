"""What the vehicle is told: the controller, the car-side stack and the vision runtime's settings.

One :class:`VehicleConfig` is written into a bundle as ``vehicle.yaml`` (``twopoint bundle build``)
and read back by the on-vehicle runtime (:mod:`twopoint.deploy.runtime`). Every figure here is the
car's own (Table I, the steering map, the rows, the look-ahead distances), never the simulator's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from twopoint.control.controllers import TpvdcmControllerConfig
from twopoint.control.features import CostMapFeatureConfig, DetectionFeatureConfig
from twopoint.control.stack import CarConfig
from twopoint.deploy.tracking import FeatureFilterConfig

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
    # the angles are rotated by the yaw the car turns from the frame's exposure to when the command
    # acts (the gyro and the controller's lag model), so late frames steer as if they were fresh
    compensate_latency: bool = True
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
