"""The vision runtime's tracks: the lane and the leading car filtered over frames (``features.filter``).

:class:`FeatureTracks` owns the car's dead reckoning (gyro and wheel speeds,
:mod:`twopoint.control.odometry`), the lane tracker (:mod:`twopoint.control.lane_tracker`) and the
lead-car tracker (:mod:`twopoint.control.lead_tracker`). The runtime hands it every IMU and wheel
message, each frame's cost-map path and each detection; at a tick it gives the tracked lane centre
carried to when the command acts, and the leading car's bearing and range then.

It runs in every mode, also with ``features.filter=none`` (the paper's per-frame angles steer;
the tracks are only logged beside them, so that a run shows both).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twopoint.autorally import TOPIC_IMU, TOPIC_WHEELS
from twopoint.camera import CameraModel
from twopoint.control.lane_tracker import LaneMeasurement, LaneTracker, LaneTrackerConfig
from twopoint.control.lead_tracker import LeadTracker, LeadTrackerConfig
from twopoint.control.odometry import Odometry, compose, relative_pose

FILTERS = ("track", "none")
Motion = Callable[[int, int], tuple[float, float, float]]


@dataclass
class FeatureFilterConfig:
    """``runtime.features``: which angles steer, and the trackers' settings."""

    # track: the angles from the lane and lead tracks; none: each frame's own (the paper)
    filter: str = "track"
    lane: LaneTrackerConfig = field(default_factory=LaneTrackerConfig)
    lead: LeadTrackerConfig = field(default_factory=LeadTrackerConfig)


class FeatureTracks:
    """See the module docstring."""

    def __init__(
        self, cfg: FeatureFilterConfig, camera: CameraModel, lead_timeout_s: float
    ) -> None:
        self.cfg = cfg
        self.camera = camera
        self.odom = Odometry()
        self.lane = LaneTracker(cfg.lane)
        self.lead = LeadTracker(camera, cfg.lead, lead_timeout_s)
        self.lane_t_ns: int | None = None  # the lane track's time (the newest frame's exposure)
        self.last_gated = False  # whether the newest frame was refused
        self._lock = threading.Lock()

    def receive(self, topic: str, t_ns: int, msg: Any) -> None:
        """IMU and wheel-speed messages drive the dead reckoning; others are ignored."""
        if topic == TOPIC_IMU:
            with self._lock:
                self.odom.on_gyro(t_ns, float(msg.angular_velocity.z))
        elif topic == TOPIC_WHEELS:
            v = 0.25 * (msg.lfSpeed + msg.rfSpeed + msg.lbSpeed + msg.rbSpeed)
            with self._lock:
                self.odom.on_wheels(float(v))

    def on_lane(self, exposure_ns: int, meas: LaneMeasurement) -> bool:
        """One frame's path: predict the lane to its exposure, correct it; True when gated."""
        with self._lock:
            if self.lane_t_ns is not None and exposure_ns > self.lane_t_ns:
                self.lane.predict(self.odom.motion(self.lane_t_ns, exposure_ns))
            if self.lane_t_ns is None or exposure_ns > self.lane_t_ns:
                self.lane_t_ns = exposure_ns
            self.last_gated = self.lane.update(meas).gated
            return self.last_gated

    def on_detection(
        self, exposure_ns: int, box_xyxy_px: tuple[float, float, float, float]
    ) -> None:
        """A detection box of the frame exposed at ``exposure_ns``."""
        with self._lock:
            self.lead.update(exposure_ns, box_xyxy_px, self.odom.pose_at(exposure_ns))

    def _to_action(self, t_ns: int, from_ns: int, motion: Motion) -> tuple[float, float, float]:
        """base_link when the command of tick ``t_ns`` acts, in its frame at ``from_ns``: the
        dead reckoning up to the tick, the stack's prediction (``motion``) past it."""
        past = relative_pose(self.odom.pose_at(from_ns), self.odom.pose_at(t_ns))
        return compose(past, motion(t_ns, t_ns))

    def lane_path(self, t_ns: int, motion: Motion) -> np.ndarray:
        """The tracked lane centre (n, 2) in base_link's predicted frame when the command acts."""
        with self._lock:
            if self.lane_t_ns is None:
                return np.zeros((0, 2))
            path = self.lane.path()
            dx, dy, dyaw = self._to_action(t_ns, self.lane_t_ns, motion)
        c, s = math.cos(dyaw), math.sin(dyaw)
        rel = path - np.array([dx, dy])
        return np.c_[c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]]

    def lead_point(self, t_ns: int, horizon_s: float, motion: Motion) -> np.ndarray | None:
        """The leading car's ground point (x forward, y left, m) when the command of tick ``t_ns``
        acts (``horizon_s`` later), in base_link's predicted frame then; None without a track."""
        with self._lock:
            if not self.lead.alive(t_ns):
                return None
            base = compose(self.odom.pose_at(t_ns), motion(t_ns, t_ns))
            return self.lead.position_in(t_ns + round(horizon_s * 1e9), base)

    def lead_range_m(self, t_ns: int) -> float:
        """Forward distance (m) to the leading car's rear at ``t_ns``; nan without a track."""
        with self._lock:
            if not self.lead.alive(t_ns):
                return math.nan
            return float(self.lead.position_in(t_ns, self.odom.pose_at(t_ns))[0])

    def summary(self) -> dict[str, Any]:
        return {"features_filter": self.cfg.filter, **self.lane.summary(), **self.lead.summary()}
