"""Scoring a closed-loop run against the TRUE track (never the surveyed one the controller used).

- lateral error: signed offset of base_link (the CoG) from the true centerline, Track.project,
  left positive; reported as the mean and std of its absolute value (the paper's figures), its max,
  and the signed mean and RMS;
- boundary contact: the body footprint (a rectangle ``body_length_m`` x ``body_width_m`` centred on
  base_link, 1.0 x 0.6 m on AutoRally) has a corner off the driving surface, i.e. a corner whose
  lateral offset exceeds half the local width. ``contacts`` counts the separate episodes;
  ``min_clearance_m`` is the smallest distance of any corner inside the edge (negative = off);
- laps: progress is the unwrapped arc length of base_link's projection; lap k ends when the
  progress from the start of the run first reaches k track lengths; lap times are the differences.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from twopoint.autorally import BODY_LENGTH_M, BODY_WIDTH_M
from twopoint.track import Track


@dataclass
class RunMetrics:
    """Scores of one run (SI units)."""

    samples: int
    duration_s: float
    mean_abs_lateral_error_m: float
    std_abs_lateral_error_m: float
    max_abs_lateral_error_m: float
    mean_lateral_error_m: float
    rms_lateral_error_m: float
    boundary_contacts: int
    min_clearance_m: float
    laps_completed: int
    lap_times_s: list[float] = field(default_factory=list)
    mean_speed_mps: float = float("nan")

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


def body_corners(
    x_m: np.ndarray, y_m: np.ndarray, yaw_rad: np.ndarray, length_m: float, width_m: float
) -> np.ndarray:
    """Footprint corners (N, 4, 2) of a body centred on base_link."""
    hl, hw = length_m / 2.0, width_m / 2.0
    local = np.array([[hl, hw], [hl, -hw], [-hl, -hw], [-hl, hw]])
    c, s = np.cos(yaw_rad)[:, None], np.sin(yaw_rad)[:, None]
    cx = x_m[:, None] + c * local[None, :, 0] - s * local[None, :, 1]
    cy = y_m[:, None] + s * local[None, :, 0] + c * local[None, :, 1]
    return np.stack([cx, cy], axis=-1)


def unwrap_progress(track: Track, s_m: np.ndarray) -> np.ndarray:
    """Arc length made continuous across the start line (samples must be < half a lap apart)."""
    step = np.diff(s_m)
    L = track.length_m
    step = (step + L / 2.0) % L - L / 2.0
    return np.r_[0.0, np.cumsum(step)] + s_m[0]


def lap_times(t_s: np.ndarray, progress_m: np.ndarray, length_m: float) -> list[float]:
    """Times of each completed lap from the start of the run (linear interpolation at crossings)."""
    d = progress_m - progress_m[0]
    n = int(np.floor(d.max() / length_m)) if len(d) else 0
    ends = [float(t_s[0])]
    for k in range(1, n + 1):
        i = int(np.argmax(d >= k * length_m))
        if i == 0:
            break
        f = (k * length_m - d[i - 1]) / max(d[i] - d[i - 1], 1e-12)
        ends.append(float(t_s[i - 1] + f * (t_s[i] - t_s[i - 1])))
    return list(np.diff(ends))


def score_run(
    track: Track,
    t_s: np.ndarray,
    x_m: np.ndarray,
    y_m: np.ndarray,
    yaw_rad: np.ndarray,
    speed_mps: np.ndarray | None = None,
    body_length_m: float = BODY_LENGTH_M,
    body_width_m: float = BODY_WIDTH_M,
) -> RunMetrics:
    """Metrics of a ground-truth trajectory sampled at ``t_s`` against the true ``track``."""
    t, x, y, yaw = (np.asarray(a, dtype=float) for a in (t_s, x_m, y_m, yaw_rad))
    pr = track.project(np.c_[x, y])
    lat = pr.lateral_m
    corners = body_corners(x, y, yaw, body_length_m, body_width_m).reshape(-1, 2)
    cpr = track.project(corners)
    clear = (cpr.width_m / 2.0 - np.abs(cpr.lateral_m)).reshape(len(x), 4).min(axis=1)
    off = clear < 0.0
    contacts = int(np.sum(off[1:] & ~off[:-1]) + (1 if len(off) and off[0] else 0))
    prog = unwrap_progress(track, pr.s_m)
    laps = lap_times(t, prog, track.length_m)
    absl = np.abs(lat)
    return RunMetrics(
        samples=len(t),
        duration_s=float(t[-1] - t[0]) if len(t) else 0.0,
        mean_abs_lateral_error_m=float(absl.mean()),
        std_abs_lateral_error_m=float(absl.std()),
        max_abs_lateral_error_m=float(absl.max()),
        mean_lateral_error_m=float(lat.mean()),
        rms_lateral_error_m=float(np.sqrt(np.mean(lat**2))),
        boundary_contacts=contacts,
        min_clearance_m=float(clear.min()),
        laps_completed=len(laps),
        lap_times_s=[round(v, 4) for v in laps],
        mean_speed_mps=float(np.mean(speed_mps)) if speed_mps is not None else float("nan"),
    )


def distance_to_recent_path(
    t_s: np.ndarray, xy: np.ndarray, path_t_s: np.ndarray, path_xy: np.ndarray, window_s: float
) -> np.ndarray:
    """Distance (m) of each point ``xy[i]`` at ``t_s[i]`` from the path another car drove in the
    ``window_s`` before (the polyline of ``path_xy`` sampled at ``path_t_s``); nan where that
    stretch is empty or the point lies off its ends (a follower that has not yet reached
    where the other car started). A follower's error "from the leading car's path"."""
    out = np.full(len(t_s), np.nan)
    for i, (t, p) in enumerate(zip(t_s, xy, strict=True)):
        lo, hi = np.searchsorted(path_t_s, [t - window_s, t])
        seg = path_xy[lo : hi + 1]
        if len(seg) < 2:
            continue
        a, d = seg[:-1], np.diff(seg, axis=0)
        w = np.clip(np.einsum("ij,ij->i", p - a, d) / np.maximum((d * d).sum(1), 1e-12), 0, 1)
        dist = np.hypot(*(a + w[:, None] * d - p).T)
        k = int(np.argmin(dist))
        if (k == 0 and w[0] <= 0.0) or (k == len(w) - 1 and w[-1] >= 1.0):
            continue  # nearest to an end: not (yet) on the stretch the other car drove
        out[i] = float(dist[k])
    return out
