"""A surveyed lap -> track centerline (``twopoint survey bag=<survey.bag> out=<centerline.csv>``).

The bag is localised in batch mode; the base_link (or antenna) track while moving is cut into laps
where the path closes on itself; the first lap is resampled evenly in arc length, smoothed with a
periodic Gaussian over ``smooth_window_m`` and handed to :class:`twopoint.track.Track`. With more
than one lap (``laps=0``: all complete laps in the bag; ``laps=n``: the first n) the centerline is
the first lap moved, point by point along its normal, by the mean lateral offset of all the laps
from it: a person's wander around the line averages out as 1/sqrt(laps) (docs/field_world.md).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d

from twopoint.errors import TwopointError
from twopoint.localization.config import SurveyConfig
from twopoint.localization.pipeline import localize_samples, read_samples
from twopoint.track import Track

MIN_SPEED_MPS = 0.3


def one_lap(xy_m: np.ndarray, min_lap_m: float = 10.0, close_m: float = 1.0) -> np.ndarray:
    """The points of the first lap: from the start to where the path comes back closest to it."""
    seg = np.linalg.norm(np.diff(xy_m, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    d = np.linalg.norm(xy_m - xy_m[0], axis=1)
    far = np.nonzero(s > min_lap_m)[0]
    if len(far) == 0:
        raise TwopointError(f"survey path is only {s[-1]:.1f} m long; drive one closed lap")
    cand = far[d[far] < close_m]
    if len(cand) == 0:
        raise TwopointError(
            f"survey path never comes back within {close_m} m of its start "
            f"(closest {d[far].min():.2f} m); drive one closed lap"
        )
    # the first pass near the start: the closest point of the first run of candidates
    run_end = cand[0]
    while run_end + 1 < len(d) and d[run_end + 1] < close_m:
        run_end += 1
    j = cand[0] + int(np.argmin(d[cand[0] : run_end + 1]))
    return xy_m[:j]


def split_laps(xy_m: np.ndarray, min_lap_m: float = 10.0, close_m: float = 1.0) -> list[np.ndarray]:
    """The complete laps of a path, each from where the previous one closed (:func:`one_lap`)."""
    laps, rest = [], xy_m
    while True:
        try:
            lap = one_lap(rest, min_lap_m, close_m)
        except TwopointError:
            if not laps:
                raise
            return laps
        laps.append(lap)
        rest = rest[len(lap) :]
        if len(rest) < 10:
            return laps


def average_laps(first: Track, laps: list[np.ndarray], smooth_m: float) -> Track:
    """``first`` moved along its normal by the mean lateral offset of ``laps`` from it."""
    s_grid = first.s_m
    L = first.length_m
    offsets = []
    for lap in laps:
        pr = first.project(lap)
        order = np.argsort(pr.s_m)
        s_sorted, lat = pr.s_m[order], pr.lateral_m[order]
        # periodic interpolation onto the first lap's arc lengths
        s_ext = np.r_[s_sorted - L, s_sorted, s_sorted + L]
        offsets.append(np.interp(s_grid, s_ext, np.tile(lat, 3)))
    mean = np.mean(offsets, axis=0)
    sigma = max(smooth_m / first.spacing_m / 2.0, 0.0)
    if sigma > 0:
        mean = gaussian_filter1d(mean, sigma, mode="wrap")
    h = first.heading(s_grid)
    normal = np.c_[-np.sin(h), np.cos(h)]  # left of the heading
    xy = first.xy_m + mean[:, None] * normal
    return Track(xy, first.width_m, name="survey", spacing_m=first.spacing_m)


def centerline_from_path(
    xy_m: np.ndarray, width_m: float, spacing_m: float, smooth_m: float
) -> Track:
    """Closed, evenly resampled, smoothed centerline from one lap of positions."""
    seg = np.linalg.norm(np.diff(np.vstack([xy_m, xy_m[:1]]), axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    length = float(s[-1])
    n = max(16, round(length / spacing_m))
    si = np.arange(n) * length / n
    pts = np.vstack([xy_m, xy_m[:1]])
    res = np.c_[np.interp(si, s, pts[:, 0]), np.interp(si, s, pts[:, 1])]
    sigma = max(smooth_m / (length / n) / 2.0, 0.0)
    if sigma > 0:
        res = gaussian_filter1d(res, sigma, axis=0, mode="wrap")
    return Track(res, width_m, name="survey", spacing_m=spacing_m)


def survey_centerline(bag: str | Path, cfg: SurveyConfig | None = None) -> Track:
    """Localise a survey lap and return its centerline as a Track."""
    cfg = cfg or SurveyConfig()
    samples, parser = read_samples(bag, cfg.sensors, cfg.estimator.progress)
    res = localize_samples(samples, parser, cfg.sensors, cfg.estimator, "batch")
    tr = res.trajectory
    if cfg.track_from == "antenna":
        lever = np.asarray(cfg.sensors.gps.base_p_antenna_m, dtype=float)
        xy = (tr.world_T_base[:, :3, 3] + tr.world_T_base[:, :3, :3] @ lever)[:, :2]
    elif cfg.track_from == "base_link":
        xy = tr.world_T_base[:, :2, 3]
    else:
        raise TwopointError(f"track_from={cfg.track_from}: expected base_link or antenna")
    moving = np.linalg.norm(tr.velocity_world[:, :2], axis=1) > MIN_SPEED_MPS
    if moving.sum() < 10:
        raise TwopointError(f"{bag}: the car hardly moves; nothing to survey")
    first = int(np.argmax(moving))
    last = len(moving) - int(np.argmax(moving[::-1]))
    laps = split_laps(xy[first:last])
    if cfg.laps > 0:
        if len(laps) < cfg.laps:
            raise TwopointError(
                f"{bag}: laps={cfg.laps} but the bag has {len(laps)} complete lap(s)"
            )
        laps = laps[: cfg.laps]
    centerline = centerline_from_path(laps[0], cfg.width_m, cfg.spacing_m, cfg.smooth_window_m)
    if len(laps) == 1:
        return centerline
    return average_laps(centerline, laps, cfg.smooth_window_m)
