"""The on-vehicle process: camera frames, IMU and wheel speeds in, chassis commands out.

Built on the car-side stack (:class:`twopoint.control.stack.CarStack`: TPVDCM, the steering map,
the speed PID, the actuation-delay fit) with a vision feature source, :class:`VisionSource`:

- every frame goes through the lane net (onnxruntime) to a top-down cost map; the sub-pixel minima
  of its rows are the lane centre ahead, points in base_link at the frame's EXPOSURE stamp;
- in following mode the detector runs at its own rate (a worker thread on the car; inline,
  rate-limited on frame stamps, for repeatable replays and simulated drives) and its newest box
  gives theta_far while the leading car was seen within ``lead_timeout_s``; otherwise theta_far is
  the cost map's far point;
- at each 40 Hz tick the angles are carried from the exposure to when the command acts: the car's
  motion over that interval (wheel speed, gyro, the controller's yaw model:
  :meth:`CarStack.relative_motion`) moves the lane centre seen into the predicted base_link frame,
  where theta_near / theta_far are the angles to its points ``l_n`` / ``l_f`` ahead (the same
  construction as the centerline mode); the detector's angle is turned by the predicted yaw. In an
  open-loop replay the commands do not act, and the motion is the one the bag records instead
  (``runtime.motion``, :mod:`twopoint.deploy.motion`);
- a watchdog sends zero throttle and full brake when the newest frame is older than
  ``watchdog_s`` (exposure stamp to tick).
- ``features.filter=track`` (the default): the angles come from tracks instead of the newest
  frame alone (:mod:`twopoint.deploy.tracking`): the lane centre filtered over frames with the
  car's dead reckoning, outliers gated, and the leading car filtered in the ground plane and
  carried through missed detections; ``features.filter=none`` is the paper's per-frame angles.
  Both are computed and logged at every tick.

Frames come from the simulator or a bag (``receive(topic, t_ns, msg)``, the ROS messages) or from
plain arrays through the callback API (:meth:`VisionRuntime.on_image`, ``on_imu``,
``on_wheel_speeds``, ``on_chassis_state``, ``step``) that ``deploy/ros/node.py`` wraps. Per-stage wall-clock latency
(decode, lane net, features, detector, control) is kept for every frame.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass, replace
from types import SimpleNamespace
from typing import Any, Protocol

import numpy as np

from twopoint.autorally import (
    TOPIC_IMAGE_COMPRESSED,
    TOPIC_IMU,
    TOPIC_WHEELS,
    ChassisCommand,
)
from twopoint.bags import stamp_ns
from twopoint.camera import CameraModel
from twopoint.control.controllers import Controller
from twopoint.control.features import (
    CostMapFeatureConfig,
    Feature,
    Features,
    costmap_features,
    detection_feature,
)
from twopoint.control.lane_tracker import LaneMeasurement
from twopoint.control.lead_tracker import ground_point_m
from twopoint.control.prediction import PoseReading
from twopoint.control.stack import CarStack, Tick
from twopoint.deploy.config import MODES, VehicleConfig
from twopoint.deploy.motion import MOTION_SOURCES, RecordedMotion
from twopoint.deploy.tracking import FILTERS, FeatureTracks
from twopoint.errors import TwopointError
from twopoint.images import REDUCTIONS, decode_image
from twopoint.rectify import GroundRectifier, same_camera

PX_PER_M = 15.0  # the cost map's scale (autolabel's geometry, docs/autolabel.md)
PATH_ROWS = tuple(range(3, 100, 3))  # rows (from the bottom) whose minima make the lane centre


class LaneNet(Protocol):
    """A camera frame (uint8 RGB, any size) -> the (128, 160) cost map in [0, 1]."""

    def predict(self, rgb: np.ndarray) -> np.ndarray: ...


class Detector(Protocol):
    """What the runtime needs of a detector (``DetectorOnnx``): its best box and score, or None."""

    def best(self, rgb: np.ndarray) -> tuple[tuple[float, float, float, float], float] | None: ...


@dataclass(frozen=True)
class FrameResult:
    """What one frame gave: the lane centre ahead and the paper's two angles, at its exposure."""

    exposure_ns: int
    received_ns: int
    path_m: np.ndarray  # (n, 2) lane-centre points (x forward, y left) in base_link, near first
    near: Feature  # the paper's rows (15, 45) read directly, no latency compensation
    far: Feature


@dataclass(frozen=True)
class DetectionResult:
    """The detector's best box of one frame (None: no car found) and its angle at exposure."""

    exposure_ns: int
    box_xyxy_px: tuple[float, float, float, float] | None
    score: float
    theta_rad: float  # nan without a box
    detector_ms: float


@dataclass
class FrameLog:
    """One row of a run's per-frame log (``replay.csv``); steering and latency filled at the tick."""

    stamp_ns: int
    theta_near_rad: float = math.nan
    theta_far_rad: float = math.nan
    far_source: str = ""
    box: tuple[float, float, float, float] | None = None
    steering: float = math.nan
    latency_ms: float = math.nan
    decode_ms: float = math.nan
    rectify_ms: float = math.nan  # the warp into the nets' camera (nan: none, the same camera)
    lane_ms: float = math.nan
    features_ms: float = math.nan
    detector_ms: float = math.nan
    control_ms: float = math.nan
    watchdog: bool = False
    # the angles the frame itself gives (cost-map rows, or the inline detector's box for
    # theta_far), before any latency compensation: a replay scores the networks with them
    theta_near_frame_rad: float = math.nan
    theta_far_frame_rad: float = math.nan
    # the angles of both feature sources at that tick (features.filter picks which steered):
    # each frame's own (raw) and the tracks' (track); whether the lane tracker refused the frame
    theta_near_raw_rad: float = math.nan
    theta_far_raw_rad: float = math.nan
    theta_near_track_rad: float = math.nan
    theta_far_track_rad: float = math.nan
    lane_gated: bool = False
    published_ns: int = -1  # the tick (ROS time) of the first command that used it; -1: none


TRACE_WINDOW_PX = 8  # a row's trough is searched within this many columns of the row below's
START_WINDOW_PX = 40  # the lowest row's within this many of the centre (the car is on its lane)
TROUGH_DELTA = 0.05  # a trough: the columns within this much cost of the row's minimum
MAX_TROUGH_PX = 30  # wider than this (2 m): no clear lane in the row
# a trough whose bottom is higher than this (cost units; 0.15 is 0.58 m off the centre of a 3 m
# track) is not the lane crossing the row but the nearest part of a lane that does not reach it:
# the rows beyond a hairpin's apex
MAX_TROUGH_FLOOR = 0.15


def lane_path(cost: np.ndarray, cfg: CostMapFeatureConfig) -> np.ndarray:
    """Lane-centre points (x forward, y left, m) in base_link; :func:`lane_points`' path."""
    return lane_points(cost, cfg).path_m


def lane_points(cost: np.ndarray, cfg: CostMapFeatureConfig) -> LaneMeasurement:
    """Lane-centre points (x forward, y left, m) in base_link from a cost map's row troughs.

    Traced from the bottom up: the lowest row with a clear trough within ``START_WINDOW_PX`` of
    the centre column starts the lane; each row above is searched within ``TRACE_WINDOW_PX``
    columns of the last point found, so another stretch of track in view (a hairpin, the far side
    of a peanut's waist) is not taken for this one. A row's point is the centre of its trough (the
    columns within ``TROUGH_DELTA`` of the minimum, weighted by how far below that level they lie):
    a net trained with L1 predicts flat-bottomed troughs whose argmin (and a three-point parabola
    around it) wanders or fails, while their centre stays on the lane (docs/runtime.md).
    """
    h, w = cost.shape
    rows = [r for r in PATH_ROWS if r < h]
    block = np.asarray(cost)[[h - 1 - r for r in rows]]  # one fancy index, then per-row work
    medians = np.median(block, axis=1)
    finite = np.isfinite(block).all(axis=1)
    pts: list[tuple[float, float]] = []
    shape: list[tuple[float, float]] = []  # each point's trough: width (px), contrast
    prev: float | None = None
    for k, r in enumerate(rows):
        if not finite[k]:
            continue
        if prev is None:
            col, width, contrast = _trough(
                block[k], medians[k], (w - 1) / 2.0, START_WINDOW_PX, cfg
            )
        else:
            col, width, contrast = _trough(block[k], medians[k], prev, TRACE_WINDOW_PX, cfg)
        if math.isfinite(col):
            pts.append(((r + 0.5) / PX_PER_M, ((w - 1) / 2.0 - col) / PX_PER_M))
            shape.append((width, contrast))
            prev = col
    sh = np.array(shape, dtype=float).reshape(-1, 2)
    return LaneMeasurement(np.array(pts, dtype=float).reshape(-1, 2), sh[:, 0], sh[:, 1])


def trough_centre(
    row: np.ndarray, near_col: float, window_px: int, cfg: CostMapFeatureConfig
) -> float:
    """Sub-pixel centre of the trough of ``row`` whose minimum lies within ``window_px`` of
    ``near_col``; nan without one (a contrast below ``min_contrast``, a trough at the image edge
    or wider than MAX_TROUGH_PX)."""
    return trough(row, near_col, window_px, cfg)[0]


def trough(
    row: np.ndarray, near_col: float, window_px: int, cfg: CostMapFeatureConfig
) -> tuple[float, float, float]:
    """:func:`trough_centre` with the trough's width (px) and contrast (median - minimum), the
    shape the lane tracker's measurement noise comes from; (nan, nan, nan) without one."""
    if not np.all(np.isfinite(row)):
        return (math.nan, math.nan, math.nan)
    return _trough(row, float(np.median(row)), near_col, window_px, cfg)


def _trough(
    row: np.ndarray, median: float, near_col: float, window_px: int, cfg: CostMapFeatureConfig
) -> tuple[float, float, float]:
    """:func:`trough` of a finite ``row`` whose median is given (the runtime's hot path: the
    medians of all rows come from one call, the trough's ends from two searches, no Python loop
    over columns)."""
    none = (math.nan, math.nan, math.nan)
    n = len(row)
    lo = max(int(math.floor(near_col)) - window_px, 0)
    hi = min(int(math.ceil(near_col)) + window_px + 1, n)
    if hi - lo < 3:
        return none
    j = lo + int(np.argmin(row[lo:hi]))
    low = float(row[j])
    contrast = float(median) - low
    if contrast < cfg.min_contrast or low > MAX_TROUGH_FLOOR:
        return none
    level = low + TROUGH_DELTA
    above = row > level  # the trough: the columns about j at or below the level
    left = np.flatnonzero(above[:j])
    a = int(left[-1]) + 1 if left.size else 0
    right = np.flatnonzero(above[j + 1 :])
    b = j + int(right[0]) if right.size else n - 1
    margin = max(1, cfg.edge_margin_px)
    if a < margin or b > n - 1 - margin or b - a + 1 > MAX_TROUGH_PX:
        return none
    weights = level - row[a : b + 1]
    return float(np.dot(np.arange(a, b + 1), weights) / weights.sum()), float(b - a + 1), contrast


def lookahead_angle(path_m: np.ndarray, ahead_m: float, max_offset_m: float = 4.0) -> Feature:
    """Angle (rad, left positive) to the path point nearest to (``ahead_m``, 0); invalid when the
    path is empty, the nearest point is an end of the path, or it is farther than ``max_offset_m``.
    """
    if len(path_m) < 2:
        return Feature.invalid()
    a, b = path_m[:-1], path_m[1:]
    d = b - a
    q = np.array([ahead_m, 0.0])
    t = np.clip(
        np.einsum("ij,ij->i", q - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-12), 0, 1
    )
    proj = a + t[:, None] * d
    dist = np.hypot(*(proj - q).T)
    i = int(np.argmin(dist))
    if (i == 0 and t[0] <= 0.0) or (i == len(t) - 1 and t[-1] >= 1.0) or dist[i] > max_offset_m:
        return Feature.invalid()  # the look-ahead point is beyond the lane the map shows
    p = proj[i]
    return Feature(math.atan2(float(p[1]), float(p[0])), True)


def ground_range_m(box_xyxy_px: tuple[float, float, float, float], camera: CameraModel) -> float:
    """Forward distance (m, base_link x) to where the box's bottom-centre pixel meets flat ground
    (z = -AXLE_HEIGHT_M in base_link); nan when that ray does not reach the ground ahead."""
    x0, _, x1, y1 = box_xyxy_px
    p = ground_point_m(0.5 * (x0 + x1), y1, camera)
    return math.nan if p is None else p[0]


def to_frame(path_m: np.ndarray, motion: tuple[float, float, float]) -> np.ndarray:
    """Points of base_link's frame at exposure in its frame after ``motion`` = (dx, dy, dyaw)."""
    dx, dy, dyaw = motion
    c, s = math.cos(dyaw), math.sin(dyaw)
    rel = path_m - np.array([dx, dy])
    return np.c_[c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]]


class _AsyncDetector:
    """The detector on a worker thread: the newest frame waiting replaces an older one."""

    def __init__(self, run: Any) -> None:
        self._run = run
        self._cv = threading.Condition()
        self._pending: tuple[int, np.ndarray] | None = None
        self._stop = False
        self._thread = threading.Thread(target=self._loop, name="detector", daemon=True)
        self._thread.start()

    def submit(self, exposure_ns: int, frame: Any) -> None:
        with self._cv:
            self._pending = (exposure_ns, frame)
            self._cv.notify()

    def _loop(self) -> None:
        while True:
            with self._cv:
                while self._pending is None and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                job, self._pending = self._pending, None
            assert job is not None
            self._run(*job)

    def close(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(timeout=5.0)


class VisionSource:
    """The vision feature source of :class:`CarStack` (see the module docstring)."""

    def __init__(
        self,
        vehicle: VehicleConfig,
        lane_net: LaneNet,
        camera: CameraModel,
        detector: Detector | None = None,
        net_camera: CameraModel | None = None,
    ) -> None:
        """``camera``: the car's calibrated camera; ``net_camera``: the one the nets were trained
        on, if another (each frame is then warped into it, :class:`twopoint.rectify.GroundRectifier`,
        and the boxes and cost maps are read as its)."""
        rt = vehicle.runtime
        if rt.mode not in MODES:
            raise TwopointError(f"runtime.mode={rt.mode}: expected lanecost or follow")
        if rt.mode == "follow" and detector is None:
            raise TwopointError("runtime.mode=follow needs a detector (the bundle's detector.onnx)")
        if rt.features.filter not in FILTERS:
            raise TwopointError(
                f"runtime.features.filter={rt.features.filter}: expected track or none"
            )
        self.cfg = rt
        self.ahead = vehicle.car.features  # l_n, l_f and the validity gate (m)
        self.lane_net, self.detector = lane_net, detector
        self.car_camera = camera
        # the camera whose pixels the nets see: boxes, bearings and ground ranges are read in it
        self.camera: CameraModel = camera
        self.rectifier: GroundRectifier | None = None
        if net_camera is not None and not same_camera(camera, net_camera):
            self.rectifier = GroundRectifier(camera, net_camera)
            self.camera = net_camera
        self.motion: Any = None  # CarStack.relative_motion, set by VisionRuntime
        self.horizon: Any = lambda: 0.0  # CarStack.horizon_s (s past the tick the command acts)
        self.tracks = FeatureTracks(rt.features, self.camera, rt.lead_timeout_s)
        self.decode_reduce = self._decode_reduce()
        self.angles = (math.nan,) * 4  # the last tick's raw near/far, track near/far (rad)
        self.far_source = ""  # where the last features' theta_far came from
        self.frame: FrameResult | None = None  # the newest processed frame
        self._lock = threading.Lock()
        self.seen: DetectionResult | None = None  # the newest result WITH a box
        self._last_detect_ns: int | None = None
        self.logs: deque[FrameLog] = deque()  # frames processed, awaiting their tick
        self.done: list[FrameLog] = []  # frames whose command has been sent
        self._worker = (
            _AsyncDetector(self._detect)
            if detector is not None and rt.mode == "follow" and rt.detector_async
            else None
        )

    def _decode_reduce(self) -> int:
        """The JPEG scale (1/n) the lane net's frames are decoded at: the largest whose frame still
        covers the lane net's input, without rectification (the warp reads full-size pixels); 1
        otherwise. In following mode the detector decodes the same JPEG whole, apart
        (:meth:`receive`): on its own thread, off the lane's path."""
        hw = getattr(self.lane_net, "input_hw", None)
        if hw is None or not self.cfg.reduced_decode or self.rectifier is not None:
            return 1
        h, w = self.car_camera.height, self.car_camera.width
        fits = [r for r in REDUCTIONS if -(-h // r) >= hw[0] and -(-w // r) >= hw[1]]
        return max(fits, default=1)

    # ----- frames ----------------------------------------------------------------------------------
    def decode(self, msg: Any, reduce: int | None = None) -> np.ndarray:
        """uint8 RGB of a camera message, at the scale the nets need (:meth:`_decode_reduce`), or
        at 1/``reduce``."""
        bgr = decode_image(msg, self.decode_reduce if reduce is None else reduce)
        return np.ascontiguousarray(bgr[..., ::-1])

    def full_frame(self, msg: Any) -> Any:
        """What the detector reads of a camera message whose lane frame :meth:`decode` gave: None
        when that frame is whole (the detector takes it), else a call that decodes the message
        whole (run only when the detector runs, on its thread)."""
        if self.decode_reduce == 1 or not hasattr(msg, "format"):  # raw Image: decoded whole
            return None
        return lambda: self.decode(msg, 1)

    def receive(self, topic: str, t_ns: int, msg: Any) -> None:
        if topic != TOPIC_IMAGE_COMPRESSED:
            self.tracks.receive(topic, t_ns, msg)
            return
        t0 = time.perf_counter()
        try:
            rgb = self.decode(msg)
        except TwopointError as exc:
            raise TwopointError(f"{topic}: the frame at {t_ns} ns: {exc}") from None
        decode_ms = (time.perf_counter() - t0) * 1e3
        self.on_frame(stamp_ns(msg.header), t_ns, rgb, decode_ms, self.full_frame(msg))

    def on_frame(
        self,
        exposure_ns: int,
        received_ns: int,
        rgb: np.ndarray,
        decode_ms: float = 0.0,
        full: Any = None,
    ) -> None:
        """One decoded frame (uint8 RGB of the car's camera) exposed at ``exposure_ns``, arrived
        at ``received_ns``. ``full``: when ``rgb`` is a reduced decode, the call that gives the
        detector the whole frame (:meth:`full_frame`)."""
        rectify_ms = math.nan
        if self.rectifier is not None:
            t0 = time.perf_counter()
            rgb = self.rectifier.apply(rgb)
            rectify_ms = (time.perf_counter() - t0) * 1e3
        t0 = time.perf_counter()
        cost = np.asarray(self.lane_net.predict(rgb), dtype=np.float32)
        t1 = time.perf_counter()
        near, far = costmap_features(cost, self.cfg.costmap)
        meas = lane_points(cost, self.cfg.costmap)
        path = meas.path_m
        gated = self.tracks.on_lane(exposure_ns, meas)
        t2 = time.perf_counter()
        log = FrameLog(
            exposure_ns, decode_ms=decode_ms, rectify_ms=rectify_ms, lane_ms=(t1 - t0) * 1e3
        )
        log.lane_gated = gated
        log.features_ms = (t2 - t1) * 1e3
        log.theta_near_frame_rad = near.theta_rad if near.valid else math.nan
        log.theta_far_frame_rad = far.theta_rad if far.valid else math.nan
        res = FrameResult(exposure_ns, received_ns, path, near, far)
        if (
            self.detector is not None
            and self.cfg.mode == "follow"
            and self._detect_due(exposure_ns)
        ):
            frame = rgb if full is None else full
            if self._worker is not None:
                self._worker.submit(exposure_ns, frame)
            else:
                det = self._detect(exposure_ns, frame)
                log.detector_ms = det.detector_ms
                if det.box_xyxy_px is not None:
                    log.theta_far_frame_rad = det.theta_rad
        with self._lock:
            self.frame = res
            self.logs.append(log)

    def _detect_due(self, exposure_ns: int) -> bool:
        rate = self.cfg.detector_rate_hz
        if rate <= 0 or self._last_detect_ns is None:
            self._last_detect_ns = exposure_ns
            return True
        # within half a frame of the period: 20 Hz on a 40 Hz camera is every other frame
        if (exposure_ns - self._last_detect_ns) * 1e-9 >= 1.0 / rate - 0.0125:
            self._last_detect_ns = exposure_ns
            return True
        return False

    def _detect(self, exposure_ns: int, frame: Any) -> DetectionResult:
        """The detector on a frame (uint8 RGB, or :meth:`full_frame`'s call that decodes it)."""
        assert self.detector is not None
        t0 = time.perf_counter()
        try:
            rgb = frame() if callable(frame) else frame
        except TwopointError:  # the reduced decode read it, the whole one did not: no box
            return DetectionResult(exposure_ns, None, 0.0, math.nan, 0.0)
        best = self.detector.best(rgb)
        ms = (time.perf_counter() - t0) * 1e3
        box, score, theta = None, 0.0, math.nan
        if best is not None:
            box, score = best
            f = detection_feature(
                box, self.camera.K, self.camera.width, self.cfg.detection, score, self.camera.D
            )
            if f.valid:
                theta = f.theta_rad
            else:
                box = None
        res = DetectionResult(exposure_ns, box, score, theta, ms)
        if box is not None:
            self.tracks.on_detection(exposure_ns, box)
            with self._lock:
                self.seen = res
        return res

    # ----- features at a tick ----------------------------------------------------------------------
    def features(self, t_ns: int, pose: PoseReading | None) -> Features:
        with self._lock:
            frame, seen = self.frame, self.seen
        if frame is None:
            return Features(Feature.invalid(), Feature.invalid())
        if self.cfg.compensate_latency and self.motion is not None:
            motion = self.motion(frame.exposure_ns, t_ns)
            path = to_frame(frame.path_m, motion)
            a = self.ahead
            near = lookahead_angle(path, a.near_m, a.max_offset_m)
            far = lookahead_angle(path, a.far_m, a.max_offset_m)
        else:
            motion = (0.0, 0.0, 0.0)
            near, far = frame.near, frame.far
        self.far_source = "lanecost"
        if (
            self.cfg.mode == "follow"
            and seen is not None
            and (t_ns - seen.exposure_ns) * 1e-9 <= self.cfg.lead_timeout_s
        ):
            dyaw = self.motion(seen.exposure_ns, t_ns)[2] if self.cfg.compensate_latency else 0.0
            far = Feature(seen.theta_rad - dyaw, True)
            self.far_source = "detector"
        t_near, t_far, t_source = self._tracked(t_ns)
        self.angles = (near.theta_rad, far.theta_rad, t_near.theta_rad, t_far.theta_rad)
        if self.cfg.features.filter == "track":
            self.far_source = t_source
            return Features(t_near, t_far)
        return Features(near, far)

    def _tracked(self, t_ns: int) -> tuple[Feature, Feature, str]:
        """theta_near / theta_far from the tracks (runtime/tracking.py) and the far point's source."""
        motion = self.motion if self.motion is not None else (lambda a, b: (0.0, 0.0, 0.0))
        a = self.ahead
        path = self.tracks.lane_path(t_ns, motion)
        near = lookahead_angle(path, a.near_m, a.max_offset_m)
        far = lookahead_angle(path, a.far_m, a.max_offset_m)
        if self.cfg.mode == "follow":
            p = self.tracks.lead_point(t_ns, self.horizon(), motion)
            if p is not None and p[0] > 0:
                return near, Feature(math.atan2(float(p[1]), float(p[0])), True), "lead_track"
        return near, far, "lane_track"

    def pop_pending(self) -> list[FrameLog]:
        """The frames processed since the last call (their first command is being sent)."""
        with self._lock:
            pending = list(self.logs)
            self.logs.clear()
        return pending

    def close(self) -> None:
        if self._worker is not None:
            self._worker.close()


@dataclass(frozen=True)
class RuntimeTick:
    """One control step of the runtime: the stack's tick, and whether the watchdog overrode it."""

    tick: Tick
    command: ChassisCommand
    watchdog: bool
    frame_age_s: float  # tick - newest frame's exposure (nan before the first frame)
    far_source: str


LEAD_SOURCES = ("detector", "lead_track")  # far_source values that mean the leading car
LATENCY_STAGES = (
    "decode_ms",
    "rectify_ms",
    "lane_ms",
    "features_ms",
    "detector_ms",
    "control_ms",
    "latency_ms",
)


def latency_summary(rows: list[FrameLog]) -> dict[str, float]:
    """p50, p99 and max of each stage's wall-clock latency over ``rows`` (ms)."""
    out: dict[str, float] = {}
    for name in LATENCY_STAGES:
        v = np.array([getattr(r, name) for r in rows], dtype=float)
        v = v[np.isfinite(v)]
        if v.size:
            out[f"{name}_p50"] = float(np.percentile(v, 50))
            out[f"{name}_p99"] = float(np.percentile(v, 99))
            out[f"{name}_max"] = float(v.max())
    return out


def frame_summary(rows: list[FrameLog]) -> dict[str, Any]:
    """What the runtime did over a run's frames: their sources, the watchdog, the latency."""
    n = max(len(rows), 1)
    return {
        "frames": len(rows),
        "far_from_detector_fraction": sum(r.far_source in LEAD_SOURCES for r in rows) / n,
        "lane_gated_frames": int(sum(r.lane_gated for r in rows)),
        "watchdog_frames": int(sum(r.watchdog for r in rows)),
        "near_valid_fraction": sum(math.isfinite(r.theta_near_rad) for r in rows) / n,
        "latency": latency_summary(rows),
    }


class VisionRuntime:
    """The car-side stack driven by the camera; see the module docstring.

    ``receive(topic, t_ns, msg)`` takes the ROS messages (camera, IMU, wheel speeds), ``tick(t_ns)``
    runs one control step. The callback API (``on_image``, ``on_imu``, ``on_wheel_speeds``,
    ``step``) does the same from plain values, for a ROS node or another middleware.
    """

    def __init__(
        self,
        vehicle: VehicleConfig,
        controller: Controller,
        lane_net: LaneNet,
        camera: CameraModel,
        detector: Detector | None = None,
        net_camera: CameraModel | None = None,
    ) -> None:
        if not vehicle.runtime.watchdog_s > 0:
            raise TwopointError(f"runtime.watchdog_s={vehicle.runtime.watchdog_s}: must be > 0")
        if vehicle.runtime.motion not in MOTION_SOURCES:
            raise TwopointError(
                f"runtime.motion={vehicle.runtime.motion}: expected one of {', '.join(MOTION_SOURCES)}"
            )
        self.cfg = vehicle.runtime
        self.source = VisionSource(vehicle, lane_net, camera, detector, net_camera)
        self.stack = CarStack(vehicle.car, controller, self.source, None)
        self.recorded = RecordedMotion(vehicle.car.vehicle)
        self.source.motion = self.relative_motion
        self.source.horizon = lambda: self.stack.horizon_s
        self.last: RuntimeTick | None = None

    # ----- the motion latency compensation predicts with -------------------------------------------
    @property
    def motion_source(self) -> str:
        """``commands`` or ``recorded`` (what ``runtime.motion`` resolves to now)."""
        m = self.cfg.motion
        if m == "auto":
            other = self.recorded.steering_commander not in ("", self.controller.name)
            return "recorded" if other else "commands"
        return m

    def relative_motion(self, from_ns: int, t_ns: int) -> tuple[float, float, float]:
        """The car's motion from ``from_ns`` to when a command issued at ``t_ns`` acts."""
        if self.motion_source == "recorded":
            return self.recorded.relative_motion(from_ns, t_ns, self.stack.horizon_s)
        return self.stack.relative_motion(from_ns, t_ns)

    # ----- ROS messages ------------------------------------------------------------------------------
    def receive(self, topic: str, t_ns: int, msg: Any) -> None:
        """One message as the car's node receives it (record time ``t_ns``)."""
        self.recorded.receive(topic, t_ns, msg)
        self.stack.receive(topic, t_ns, msg)

    # ----- the callback API --------------------------------------------------------------------------
    def on_image(self, exposure_ns: int, rgb: np.ndarray, received_ns: int) -> None:
        """A camera frame: uint8 RGB (H, W, 3) of the calibrated camera, exposed at ``exposure_ns``."""
        self.source.on_frame(exposure_ns, received_ns, rgb)

    def on_imu(self, t_ns: int, gyro_z_rps: float) -> None:
        """The IMU's yaw rate (rad/s, z up)."""
        msg = SimpleNamespace(angular_velocity=SimpleNamespace(z=gyro_z_rps))
        self.receive(TOPIC_IMU, t_ns, msg)

    def on_wheel_speeds(self, t_ns: int, lf: float, rf: float, lb: float, rb: float) -> None:
        """The four wheel speeds (m/s)."""
        msg = SimpleNamespace(lfSpeed=lf, rfSpeed=rf, lbSpeed=lb, rbSpeed=rb)
        self.receive(TOPIC_WHEELS, t_ns, msg)

    def on_chassis_state(self, t_ns: int, steering: float, steering_commander: str) -> None:
        """The chassis' report (/chassisState): the steering it applies and who commands it."""
        self.recorded.on_chassis_state(steering, steering_commander)

    def step(self, t_ns: int) -> ChassisCommand:
        """One control step at ``t_ns``: the command to publish."""
        return self.tick(t_ns).command

    # ----- what the harness and the stack's users read -----------------------------------------------
    @property
    def dt_s(self) -> float:
        return self.stack.dt_s

    @property
    def controller(self) -> Controller:
        return self.stack.controller

    @property
    def rest_s(self) -> float:
        return self.stack.rest_s

    # ----- the control step --------------------------------------------------------------------------
    def tick(self, t_ns: int) -> Tick:
        """One control step at ``t_ns`` (the stack's tick with the watchdog's command; the
        runtime's own view of it in ``self.last``)."""
        t0 = time.perf_counter()
        src = self.source
        frame = src.frame
        age = (t_ns - frame.exposure_ns) * 1e-9 if frame is not None else math.nan
        src.far_source = ""
        self.stack.controller.speed_mps = self.speed_target(t_ns)
        tick = self.stack.tick(t_ns)
        cmd = tick.command
        # no frame yet, or the newest one is too old: stop
        watchdog = not age <= self.cfg.watchdog_s
        if watchdog:
            cmd = ChassisCommand(
                steering=cmd.steering, throttle=0.0, front_brake=1.0, sender=cmd.sender
            )
        control_ms = (time.perf_counter() - t0) * 1e3
        for log in src.pop_pending():  # the frames this command is the first to use
            log.steering, log.control_ms, log.watchdog = cmd.steering, control_ms, watchdog
            log.published_ns = t_ns
            f = tick.features
            if f is not None:
                log.theta_near_rad, log.theta_far_rad = f.near.theta_rad, f.far.theta_rad
            log.far_source = src.far_source
            (
                log.theta_near_raw_rad,
                log.theta_far_raw_rad,
                log.theta_near_track_rad,
                log.theta_far_track_rad,
            ) = src.angles
            seen = src.seen
            if src.far_source in LEAD_SOURCES and seen is not None:
                log.box = seen.box_xyxy_px
            log.latency_ms = (
                log.decode_ms
                + log.lane_ms
                + log.features_ms
                + (log.detector_ms if math.isfinite(log.detector_ms) else 0.0)
                + control_ms
            )
            src.done.append(log)
        self.last = RuntimeTick(tick, cmd, watchdog, age, src.far_source)
        return replace(tick, command=cmd)

    def speed_target(self, t_ns: int) -> float:
        """The speed PID's target (m/s): the set speed, or in following mode the gap keeper's."""
        rt, seen = self.cfg, self.source.seen
        if rt.mode != "follow" or seen is None or seen.box_xyxy_px is None:
            return rt.speed_mps
        if (t_ns - seen.exposure_ns) * 1e-9 > rt.lead_timeout_s:
            return rt.speed_mps
        if rt.features.filter == "track":
            rng = self.source.tracks.lead_range_m(t_ns)
        else:
            rng = ground_range_m(seen.box_xyxy_px, self.source.camera)
        if not math.isfinite(rng):
            return rt.speed_mps
        v = rt.speed_mps + rt.gap_kp * (rng - rt.gap_m)
        return min(max(v, 0.0), rt.gap_max_factor * rt.speed_mps)

    def info(self) -> dict[str, Any]:
        return {
            **self.stack.info(),
            "runtime_mode": self.cfg.mode,
            "motion_source": self.motion_source,
            **self.source.tracks.summary(),
            **latency_summary(self.source.done),
        }

    def close(self) -> None:
        self.source.close()
