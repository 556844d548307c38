"""Feature extractors: the angles theta_near and theta_far the driver model steers by.

Every extractor returns :class:`Feature` values: ``theta_rad`` is the angle from the vehicle's
heading (base_link x axis) to the point, LEFT positive, and ``valid`` says whether the input gave a
usable point (an invalid feature carries ``theta_rad = nan``; the caller holds the last valid one).

- centerline (experiment 1 of the paper): the point ``l`` ahead of base_link on its heading axis,
  its nearest neighbour on the centerline, the angle to that neighbour (l_n = 1 m, l_f = 3 m);
- cost map (experiment 2): the sub-pixel minimum of one row of a top-down lane cost map
  (15 px = 1 m, ego at the bottom centre), ``theta = atan(((W - 1)/2 - col)/(row + 0.5))`` to the
  pixel centre, ``row`` counted from the bottom (15 for near, 45 for far), or the paper's
  ``atan((W/2 - col)/row)`` as an option;
- detection box (experiment 3): the pinhole angle ``atan((cx - u)/fx)`` of the box centre ``u``, or
  the paper's linear form ``(u - W/2)/(FOV/2)`` (not an angle, opposite sign) as an option.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twopoint.camera import undistort_normalized
from twopoint.errors import TwopointError
from twopoint.track import Track

INVALID = float("nan")


@dataclass(frozen=True)
class Feature:
    """One extracted angle (rad, left positive) and whether it is usable."""

    theta_rad: float
    valid: bool

    @staticmethod
    def invalid() -> Feature:
        return Feature(INVALID, False)


@dataclass(frozen=True)
class Features:
    """What a feature source hands the controller at one tick.

    ``near``/``far``: the two angles (invalid when the source had none). ``pose``/``path``: the
    predicted base_link pose (x_m, y_m, yaw_rad) in the path's frame and the path itself, for the
    geometric baselines; sources that see only images leave them ``None``.
    """

    near: Feature
    far: Feature
    pose: tuple[float, float, float] | None = None
    path: Track | None = None


def wrap_pi(a: float) -> float:
    """Angle wrapped into [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


# ----- centerline -----------------------------------------------------------------------------------
@dataclass
class CenterlineFeatureConfig:
    """Look-ahead distances along the heading axis and the validity gate (m)."""

    near_m: float = 1.0
    far_m: float = 3.0
    max_offset_m: float = 4.0  # look-ahead point farther than this from the centerline: invalid


def centerline_features(
    track: Track, x_m: float, y_m: float, yaw_rad: float, cfg: CenterlineFeatureConfig
) -> tuple[Feature, Feature]:
    """(near, far) angles for base_link at (x_m, y_m, yaw_rad) in the track's ENU frame."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    ahead = np.array(
        [[x_m + cfg.near_m * c, y_m + cfg.near_m * s], [x_m + cfg.far_m * c, y_m + cfg.far_m * s]]
    )
    pr = track.project(ahead)
    out = []
    for i in range(2):
        if not abs(pr.lateral_m[i]) <= cfg.max_offset_m:
            out.append(Feature.invalid())
            continue
        ang = math.atan2(pr.y_m[i] - y_m, pr.x_m[i] - x_m)
        out.append(Feature(wrap_pi(ang - yaw_rad), True))
    return out[0], out[1]


# ----- cost map -------------------------------------------------------------------------------------
@dataclass
class CostMapFeatureConfig:
    """Rows (counted from the bottom, pixels) and the 'clear minimum' test."""

    near_row: int = 15
    far_row: int = 45
    min_contrast: float = 0.05  # median(row) - min(row) must reach this (cost units)
    edge_margin_px: int = 1  # a minimum within this many columns of the image edge is not clear
    # another trough >= 5 px away, at least this share of the best one's depth below the row
    # median and parted from it by a ridge at least this share of that depth high: unclear
    ambiguity_ratio: float = 0.5
    # "pixel_centres": the angle to the pixel centre, atan(((W - 1)/2 - col) / (row + 0.5)), the
    # geometry autolabel draws the maps in (docs/autolabel.md); "paper": atan((W/2 - col) / row),
    # which reads half a pixel left (1.9 deg at the near row) on those maps
    angle: str = "pixel_centres"


def costmap_row_minimum(row: np.ndarray, cfg: CostMapFeatureConfig) -> float:
    """Sub-pixel column of the clear minimum of one cost-map row, or nan when there is none.

    Sub-pixel: the vertex of the parabola through the minimum and its two neighbours. Not clear:
    non-finite values, a flat row (contrast below ``min_contrast``), the minimum at the image edge,
    a parabola that does not open upwards, or a second trough: a local minimum >= 5 px away whose
    depth below the row median is at least ``ambiguity_ratio`` of the best one's, with a ridge
    between the two that rises above it by at least as much. A bump on the floor of one trough (a
    net's flat-bottomed valley has several local minima) is not a second trough.
    """
    r = np.asarray(row, dtype=float)
    n = len(r)
    if n < 3 or not np.all(np.isfinite(r)):
        return INVALID
    j = int(np.argmin(r))
    med = float(np.median(r))
    depth = med - float(r[j])
    if depth < cfg.min_contrast:
        return INVALID
    if j < max(1, cfg.edge_margin_px) or j > n - 1 - max(1, cfg.edge_margin_px):
        return INVALID
    a, b, c = float(r[j - 1]), float(r[j]), float(r[j + 1])
    curv = a - 2.0 * b + c
    if curv <= 0.0:
        return INVALID
    # competing local minima (strict on the left, so a plateau counts once)
    inner = r[1:-1]
    is_min = (inner < r[:-2]) & (inner <= r[2:])
    cand = np.flatnonzero(is_min) + 1
    bar = cfg.ambiguity_ratio * depth
    for k in cand[(np.abs(cand - j) >= 5) & (med - r[cand] >= bar)]:
        lo, hi = (k, j) if k < j else (j, k)
        if float(r[lo : hi + 1].max()) - float(r[k]) >= bar:
            return INVALID
    return j + 0.5 * (a - c) / curv


def costmap_features(cost: np.ndarray, cfg: CostMapFeatureConfig) -> tuple[Feature, Feature]:
    """(near, far) angles from a top-down cost map (H, W), row 0 at the top, ego bottom centre."""
    img = np.asarray(cost)
    if img.ndim == 3:  # (H, W, 1) or a colour map: use the first channel
        img = img[..., 0]
    h, w = img.shape
    out = []
    for rows_up in (cfg.near_row, cfg.far_row):
        if not 0 < rows_up < h:
            out.append(Feature.invalid())
            continue
        col = costmap_row_minimum(img[h - 1 - rows_up], cfg)
        if not math.isfinite(col):
            out.append(Feature.invalid())
            continue
        if cfg.angle == "paper":
            out.append(Feature(math.atan((w / 2.0 - col) / rows_up), True))
        elif cfg.angle == "pixel_centres":
            out.append(Feature(math.atan(((w - 1) / 2.0 - col) / (rows_up + 0.5)), True))
        else:
            raise TwopointError(f"angle={cfg.angle}: expected pixel_centres or paper")
    return out[0], out[1]


# ----- detection box --------------------------------------------------------------------------------
@dataclass
class DetectionFeatureConfig:
    """How a box becomes theta_far: 'pinhole' (an angle, left positive) or 'paper_linear'."""

    form: str = "pinhole"
    min_confidence: float = 0.15


def detection_feature(
    box_xyxy_px: tuple[float, float, float, float] | None,
    K: np.ndarray,
    image_width_px: int,
    cfg: DetectionFeatureConfig,
    confidence: float = 1.0,
    D: np.ndarray | None = None,
) -> Feature:
    """theta_far from a detection box (x1, y1, x2, y2) in pixels of an image with intrinsics K.

    ``pinhole``: ``atan((cx - u)/fx)``, u the box centre column; with distortion ``D`` (plumb
    bob) the box centre is undistorted first (``atan(-x)`` of its normalized ray). ``paper_linear``: the paper's
    ``(u - W/2)/(FOV/2)`` with FOV = 2 atan(W / (2 fx)) in radians; kept only to reproduce it.
    No box, a low confidence, or a centre outside the image: invalid.
    """
    if box_xyxy_px is None or confidence < cfg.min_confidence:
        return Feature.invalid()
    x1, y1, x2, y2 = (float(v) for v in box_xyxy_px)
    u = 0.5 * (x1 + x2)
    if not (math.isfinite(u) and 0.0 <= u <= image_width_px):
        return Feature.invalid()
    fx, cx = float(K[0][0]), float(K[0][2])
    if cfg.form == "pinhole":
        if D is not None and np.any(D):
            x = float(undistort_normalized(K, D, np.array([[u, 0.5 * (y1 + y2)]]))[0, 0])
            return Feature(math.atan(-x), True)
        return Feature(math.atan((cx - u) / fx), True)
    if cfg.form == "paper_linear":
        fov = 2.0 * math.atan(image_width_px / (2.0 * fx))
        return Feature((u - image_width_px / 2.0) / (fov / 2.0), True)
    raise TwopointError(f"detection.form={cfg.form}: expected pinhole or paper_linear")
