"""Vertical co-registration of two cars' localizations by the ground they share.

Each car's RTK height carries its own slowly varying error (centimetres over tens of seconds),
and a box's rows move with the cars' relative height: 2 cm at 4 m is 2-3 px on a 60 px box. The
leading car drove over the ground under the trailing car a moment earlier, at the same axle
height above it, so ``z_lead(tau) - z_trail(t)`` at the time ``tau`` when the lead was nearest the
trailing car's position is the two localizations' relative height error plus the ground's
roughness between their lines. Its running median over a window (longer than the roughness, shorter
than the RTK error's correlation time) is subtracted from the lead's height. This uses the two
localizations only (docs/autolabel.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import convolve1d, median_filter

from twopoint.poses import Trajectory


@dataclass
class HeightAlignConfig:
    """Settings of the lead-height alignment (following runs only)."""

    enabled: bool = True
    window_s: float = 8.0  # running median of the height offset
    max_distance_m: float = 0.8  # lead's path farther than this from the trailing car: no sample
    min_lag_s: float = 0.2  # the lead passed at least this long before (not beside the car) ...
    max_lag_s: float = 5.0  # ... and at most this long before (not on another lap)
    sample_hz: float = 20.0


def lead_height_offset(
    trail: Trajectory, lead: Trajectory, cfg: HeightAlignConfig
) -> tuple[np.ndarray, np.ndarray, int]:
    """(t_ns, offset_m, n_samples): the smoothed ``z_lead - z_trail`` on shared ground, on a
    ``sample_hz`` grid over the trailing car's span (nan where no sample lies within a window)."""
    t0, t1 = trail.span_ns
    step = int(1e9 / cfg.sample_hz)
    t = np.arange(t0, t1 + 1, step, dtype=np.int64)
    p_trail = trail.at_many(t)[:, :3, 3]
    # the lead's recent path, [t - max_lag, t - min_lag], on the same grid (not a pass of another lap)
    lo, hi = int(cfg.min_lag_s * cfg.sample_hz), int(cfg.max_lag_s * cfg.sample_hz)
    t_lead = np.clip(t, *lead.span_ns)
    p_lead = lead.at_many(t_lead)[:, :3, 3]
    inside = np.asarray(lead.covers(t))
    best_d = np.full(len(t), np.inf)
    raw = np.full(len(t), np.nan)
    for lag in range(max(lo, 1), hi + 1):
        j = np.arange(len(t)) - lag
        valid = (j >= 0) & inside[np.clip(j, 0, None)]
        jj = np.clip(j, 0, None)
        d = np.hypot(*(p_lead[jj, :2] - p_trail[:, :2]).T)
        better = valid & (d < best_d)
        best_d = np.where(better, d, best_d)
        raw = np.where(better, p_lead[jj, 2] - p_trail[:, 2], raw)
    ok = best_d <= cfg.max_distance_m
    raw = np.where(ok, raw, np.nan)
    n = max(1, int(round(cfg.window_s * cfg.sample_hz)))
    # running median ignoring gaps: fill gaps by the nearest sample first, then mask windows
    # that hold no sample at all
    if not np.any(ok):
        return t, np.full(len(t), np.nan), 0
    idx = np.where(ok)[0]
    nearest = idx[np.clip(np.searchsorted(idx, np.arange(len(t))), 0, len(idx) - 1)]
    filled = raw[nearest]
    smooth = median_filter(filled, size=n, mode="nearest")
    counts = convolve1d(ok.astype(float), np.ones(n), mode="constant")
    smooth[counts == 0] = np.nan
    return t, smooth, int(ok.sum())


def aligned_lead(
    trail: Trajectory, lead: Trajectory, cfg: HeightAlignConfig
) -> tuple[Trajectory, dict[str, float]]:
    """The lead's trajectory with the shared-ground height offset removed, and a summary."""
    t, off, n = lead_height_offset(trail, lead, cfg)
    good = np.isfinite(off)
    if n == 0 or not np.any(good):
        return lead, {"samples": 0, "offset_mean_m": 0.0, "offset_std_m": 0.0}
    corr = np.interp(lead.t_ns.astype(float), t[good].astype(float), off[good])
    T = lead.world_T_base.copy()
    T[:, 2, 3] -= corr
    summary = {
        "samples": n,
        "offset_mean_m": round(float(np.mean(off[good])), 4),
        "offset_std_m": round(float(np.std(off[good])), 4),
    }
    return Trajectory(lead.t_ns, T, lead.velocity_world), summary
