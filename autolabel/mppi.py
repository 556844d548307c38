"""The surveyed track as an AutoRally MPPI costmap (``.npz``), so one survey also serves MPPI.

AutoRally's ``loadTrackData`` reads float32 arrays ``xBounds`` [x_min, x_max], ``yBounds``
[y_min, y_max] (m), ``pixelsPerMeter`` [ppm], and ``channel0..3`` of ``width * height`` values,
``width = int((x_max - x_min) * ppm)``, ``height = int((y_max - y_min) * ppm)``, row-major with
rows along y (index ``row * width + col``, texel centre at ``x_min + (col + 0.5) / ppm``).
channel0 is the track cost: 0 on the centerline, growing quadratically to 1 at the boundary and
on beyond it, ``(2 d / w)^2``, so that, as in AutoRally's own maps, values above 1.0 mark the region
outside the boundaries (the lane cost maps hold 1 there instead); channels 1-3 are zero (unused by
the standard cost).
Bounds are whole metres so that ``(x_max - x_min) * ppm`` is exact in float32.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from twopoint.atomic import write_bytes
from twopoint.autolabel.config import ExportMppiConfig
from twopoint.errors import TwopointError
from twopoint.track import Track


def outside_cost(lateral_m: np.ndarray, width_m: np.ndarray) -> np.ndarray:
    """``(2 d / w)^2``: 0 on the centerline, 1 at the track's edge, above 1 outside it."""
    return (2.0 * np.abs(lateral_m) / width_m) ** 2


def mppi_costmap(track: Track, pixels_per_meter: float, margin_m: float) -> dict[str, np.ndarray]:
    """The arrays of an AutoRally MPPI costmap of ``track``."""
    if pixels_per_meter <= 0 or pixels_per_meter != round(pixels_per_meter):
        raise TwopointError(f"pixels_per_meter={pixels_per_meter}: must be a positive integer")
    if not (margin_m >= 0 and math.isfinite(margin_m)):
        raise TwopointError(
            f"margin_m={margin_m}: must be >= 0 (a negative margin crops the track)"
        )
    half_w = float(np.max(track.width_m)) / 2.0
    lo = track.xy_m.min(axis=0) - half_w - margin_m
    hi = track.xy_m.max(axis=0) + half_w + margin_m
    x_min, y_min = math.floor(lo[0]), math.floor(lo[1])
    x_max, y_max = math.ceil(hi[0]), math.ceil(hi[1])
    ppm = int(pixels_per_meter)
    width, height = (x_max - x_min) * ppm, (y_max - y_min) * ppm
    if width * height > 50_000_000:
        raise TwopointError(
            f"MPPI costmap of {width}x{height} px is too large; lower pixels_per_meter"
        )
    xs = x_min + (np.arange(width) + 0.5) / ppm
    ys = y_min + (np.arange(height) + 0.5) / ppm
    X, Y = np.meshgrid(xs, ys)
    pr = track.project(np.column_stack([X.ravel(), Y.ravel()]))
    cost = outside_cost(pr.lateral_m, pr.width_m).astype(np.float32)
    zeros = np.zeros_like(cost)
    return {
        "xBounds": np.array([x_min, x_max], dtype=np.float32),
        "yBounds": np.array([y_min, y_max], dtype=np.float32),
        "pixelsPerMeter": np.array([ppm], dtype=np.float32),
        "channel0": cost,
        "channel1": zeros,
        "channel2": zeros.copy(),
        "channel3": zeros.copy(),
    }


def export_mppi(cfg: ExportMppiConfig) -> Path:
    """Write the MPPI costmap of the centerline CSV to ``cfg.out`` (atomically); its path."""
    out = Path(cfg.out)
    if out.suffix != ".npz":
        raise TwopointError(f"out={out}: an MPPI costmap is an .npz file")
    arrays = mppi_costmap(Track.from_csv(cfg.centerline), cfg.pixels_per_meter, cfg.margin_m)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    write_bytes(out, buf.getvalue())
    return out
