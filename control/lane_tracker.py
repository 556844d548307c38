"""The lane centre ahead tracked over frames: a Kalman filter on its lateral offsets at fixed stations.

State: the lane centre's lateral offset ``y_k`` (m, left positive) at fixed forward stations
``x_k`` (m) of base_link at the newest frame's exposure - the cost map's path rows, so a frame's
points are measurements of the stations themselves - with a full covariance ``P``.

- **Predict** from one exposure to the next with the car's measured motion (dx, dy, dyaw: the
  gyro and wheel speeds, :mod:`twopoint.control.odometry`): the stations' points are moved into the
  new frame and the lane is read back at the stations by linear interpolation (a linear map ``F``
  of ``y``); the lane does not move on the ground, so the process noise is small and grows with
  the distance driven (odometry error: an offset part and a heading part growing with ``x``, both
  smooth along the lane, correlation length ``correlation_length_m``). Stations that the move
  brings in beyond the last one are extrapolated along the last two, with variance growing with
  the extrapolated length.
- **Update** with the frame's path points. Each point's noise comes from its trough in the cost
  map: ``sigma_px = hypot(sigma_floor_px, sigma_width_factor * width_px)`` times
  ``max(1, contrast_ref / contrast)`` - a wide, flat trough or a shallow one is less certain than a
  narrow, deep one; ``meas_correlation`` of it is shared between neighbouring rows (a net's error
  is smooth along the lane, not white).
- **Gate**: points are tested from the nearest up, against the predicted lane (innovation over
  its standard deviation, ``gate_sigma``); the first one out of the gate and every point beyond it
  (the map's trace continues from there: another stretch of track in view, a blot the net got
  wrong) are refused; with fewer than ``min_points`` left the whole frame is refused. Refused
  points and frames are counted (a frame with fewer than ``min_points`` points to begin with shows
  no lane: counted apart, as empty). After ``reset_after`` refused frames in a row (the track itself
  is wrong, e.g. the car was put down by hand), the next frame restarts it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

PX_PER_M = 15.0


@dataclass
class LaneTrackerConfig:
    """Noise, gate and reset of :class:`LaneTracker` (m, px, rad)."""

    sigma_floor_px: float = 1.0  # a sharp trough's centre (px of the cost map)
    sigma_width_factor: float = 0.15  # sigma grows with the trough's width (px per px)
    contrast_ref: float = 0.3  # a trough shallower than this (median - min) is trusted less
    meas_correlation: float = 0.5  # share of a frame's point noise common to neighbouring rows
    correlation_length_m: float = 1.0  # along-lane correlation of the process and shared noise
    process_offset_m: float = 0.02  # lateral random walk per sqrt(m) driven
    process_heading_rad: float = 0.01  # heading random walk per sqrt(m) driven (times x ahead)
    extrapolation_rad: float = 0.3  # sigma per m of lane extrapolated beyond the last station
    gate_sigma: float = 5.0  # a point this many sigmas off the predicted lane is refused
    min_points: int = 3  # fewer points accepted than this: the frame is refused
    reset_after: int = 8  # this many frames refused in a row: the next frame restarts the track
    max_sigma_m: float = 0.4  # stations less certain than this are left out of the angles
    unknown_sigma_m: float = 2.0  # a station no frame has measured yet


@dataclass(frozen=True)
class LaneMeasurement:
    """One frame's lane-centre points (x forward, y left, m, in base_link at its exposure) and
    their troughs: width (px, columns within the trough level) and contrast (median - minimum)."""

    path_m: np.ndarray  # (n, 2)
    width_px: np.ndarray  # (n,)
    contrast: np.ndarray  # (n,)


@dataclass(frozen=True)
class LaneUpdate:
    """What one frame did to the track."""

    accepted: int  # points used
    refused: int  # points refused by the gate
    gated: bool  # the whole frame was refused
    reset: bool  # the frame (re)started the track


def point_sigma_m(width_px: np.ndarray, contrast: np.ndarray, cfg: LaneTrackerConfig) -> np.ndarray:
    """A trough centre's standard deviation (m) from its width and contrast (see the docstring)."""
    px = np.hypot(cfg.sigma_floor_px, cfg.sigma_width_factor * np.asarray(width_px, dtype=float))
    shallow = np.maximum(1.0, cfg.contrast_ref / np.maximum(np.asarray(contrast, float), 1e-3))
    return px * shallow / PX_PER_M


class LaneTracker:
    """See the module docstring. ``stations_m``: the forward distances tracked (increasing)."""

    def __init__(self, stations_m: np.ndarray, cfg: LaneTrackerConfig | None = None) -> None:
        self.cfg = cfg or LaneTrackerConfig()
        self.x = np.asarray(stations_m, dtype=float)
        if self.x.ndim != 1 or len(self.x) < 3 or np.any(np.diff(self.x) <= 0):
            raise ValueError("stations_m: at least 3 increasing distances")
        n = len(self.x)
        d = self.x[:, None] - self.x[None, :]
        self._K = np.exp(-0.5 * (d / self.cfg.correlation_length_m) ** 2)
        self._Q1 = self.cfg.process_offset_m**2 * self._K + (
            self.cfg.process_heading_rad**2 * np.outer(self.x, self.x) * self._K
        )
        self.y = np.zeros(n)
        self.P = self._prior()
        self.initialised = False
        self.refused_in_row = 0
        self.frames = self.gated_frames = self.refused_points = self.resets = 0
        self.empty_frames = 0  # frames with fewer than min_points points (no lane seen)

    def _prior(self) -> np.ndarray:
        n = len(self.x)
        return self.cfg.unknown_sigma_m**2 * (self._K + 1e-6 * np.eye(n))

    # ----- predict -------------------------------------------------------------------------------
    def predict(self, motion: tuple[float, float, float]) -> None:
        """Carry the lane from base_link's old frame into its frame after ``motion`` = (dx_m,
        dy_m, dyaw_rad), given in the old frame."""
        if not self.initialised:
            return
        dx, dy, dyaw = motion
        if dx == 0.0 and dy == 0.0 and dyaw == 0.0:
            return
        c, s = math.cos(dyaw), math.sin(dyaw)
        X, Y = self.x, self.y
        xr = c * (X - dx) + s * (Y - dy)
        yr = -s * (X - dx) + c * (Y - dy)
        xr = np.maximum.accumulate(xr)  # keep the moved points in order along the lane
        n = len(X)
        hi = np.clip(np.searchsorted(xr, X), 1, n - 1)
        lo = hi - 1
        span = np.maximum(xr[hi] - xr[lo], 1e-6)
        w = (X - xr[lo]) / span  # < 0 below the first moved point, > 1 beyond the last
        F = np.zeros((n, n))
        rows = np.arange(n)
        F[rows, lo] = (1.0 - w) * c
        F[rows, hi] += w * c
        self.y = (1.0 - w) * yr[lo] + w * yr[hi]
        travelled = math.hypot(dx, dy)
        Q = self._Q1 * travelled
        beyond = np.maximum(X - xr[-1], 0.0)
        Q[rows, rows] += (self.cfg.extrapolation_rad * beyond) ** 2
        P = F @ self.P @ F.T + Q
        self.P = 0.5 * (P + P.T)

    # ----- update --------------------------------------------------------------------------------
    def _design(self, xs: np.ndarray) -> np.ndarray:
        """Rows reading the lane at forward distances ``xs`` (linear between stations)."""
        n = len(self.x)
        hi = np.clip(np.searchsorted(self.x, xs), 1, n - 1)
        lo = hi - 1
        w = np.clip((xs - self.x[lo]) / (self.x[hi] - self.x[lo]), 0.0, 1.0)
        H = np.zeros((len(xs), n))
        H[np.arange(len(xs)), lo] = 1.0 - w
        H[np.arange(len(xs)), hi] += w
        return H

    def _noise(self, xs: np.ndarray, sigma: np.ndarray) -> np.ndarray:
        rho = self.cfg.meas_correlation
        d = xs[:, None] - xs[None, :]
        k = np.exp(-0.5 * (d / self.cfg.correlation_length_m) ** 2)
        return np.outer(sigma, sigma) * ((1.0 - rho) * np.eye(len(xs)) + rho * k)

    def update(self, meas: LaneMeasurement) -> LaneUpdate:
        """Correct the track with one frame's path (see the module docstring)."""
        cfg = self.cfg
        self.frames += 1
        pts = np.asarray(meas.path_m, dtype=float).reshape(-1, 2)
        keep = (pts[:, 0] >= self.x[0] - 1e-9) & (pts[:, 0] <= self.x[-1] + 1e-9)
        sig_all = point_sigma_m(meas.width_px, meas.contrast, cfg)
        keep &= np.isfinite(pts).all(axis=1) & np.isfinite(sig_all)
        order = np.argsort(pts[keep, 0])
        xs, ys = pts[keep, 0][order], pts[keep, 1][order]
        sig = sig_all[keep][order]
        if len(xs) < cfg.min_points:  # no lane in view: nothing to correct, nothing refused
            self.empty_frames += 1
            return LaneUpdate(0, 0, False, False)
        # a covariance rounding has driven indefinite (a station's variance <= 0: seen on tight
        # curves, where extrapolated stations' variances span six decades) gates nothing and
        # steers by nothing: the track starts over from this frame, as when it went non-finite
        healthy = bool(
            np.all(np.isfinite(self.y))
            and np.all(np.isfinite(self.P))
            and np.all(np.diag(self.P) > 0.0)
        )
        restart = not self.initialised or self.refused_in_row >= cfg.reset_after or not healthy
        H = self._design(xs)
        R = self._noise(xs, sig)
        if restart:  # a smooth prior: a station between or just past measured ones is filled in
            self.y = np.zeros(len(self.x))
            self.P = self._prior()
            n_ok = len(xs)
        else:
            nu = ys - H @ self.y
            s_ii = np.sum((H @ self.P) * H, axis=1) + sig**2
            out = np.flatnonzero(np.abs(nu) > cfg.gate_sigma * np.sqrt(s_ii))
            n_ok = int(out[0]) if out.size else len(xs)
            if n_ok < cfg.min_points:
                return self._refuse(len(xs))
            H, R, xs, ys = H[:n_ok], R[:n_ok, :n_ok], xs[:n_ok], ys[:n_ok]
        HP = H @ self.P
        S = HP @ H.T + R
        try:
            G = np.linalg.solve(S, HP).T  # gain P H^T S^-1 (S, P symmetric)
        except np.linalg.LinAlgError:
            if restart:  # the prior itself cannot take these points: refuse the frame
                return self._refuse(len(xs))
            # a state the frames drove into a corner (a hairpin): start over from this frame
            return self._start_over(meas)
        I_GH = np.eye(len(self.x)) - G @ H
        P = I_GH @ self.P @ I_GH.T + G @ R @ G.T  # Joseph form
        if not np.all(np.diag(P) > 0.0):  # rounding of an ill-conditioned gain: see above
            if restart:
                return self._refuse(len(xs))
            return self._start_over(meas)
        self.y = self.y + G @ (ys - H @ self.y)
        self.P = 0.5 * (P + P.T)
        if restart:
            self.resets += int(self.initialised)
        self.initialised = True
        self.refused_in_row = 0
        refused = len(pts[keep]) - n_ok
        self.refused_points += refused
        return LaneUpdate(n_ok, refused, False, restart)

    def _start_over(self, meas: LaneMeasurement) -> LaneUpdate:
        """Restart the track from ``meas`` (counted), dropping the state it could not update."""
        self.initialised = False
        self.resets += 1
        self.frames -= 1  # counted again by the restart
        return self.update(meas)

    def _refuse(self, n_points: int) -> LaneUpdate:
        self.gated_frames += 1
        self.refused_points += n_points
        self.refused_in_row += 1
        return LaneUpdate(0, n_points, True, False)

    # ----- read-out ------------------------------------------------------------------------------
    def path(self) -> np.ndarray:
        """The tracked lane centre (n, 2) at the stations certain enough to steer by, near first."""
        if not self.initialised:
            return np.zeros((0, 2))
        ok = np.sqrt(np.diag(self.P)) <= self.cfg.max_sigma_m
        # only the stations up to the first uncertain one: the lane is one piece
        n = int(np.argmin(ok)) if not ok.all() else len(ok)
        return np.c_[self.x[:n], self.y[:n]]

    def summary(self) -> dict[str, float]:
        n = max(self.frames, 1)
        return {
            "lane_track_frames": self.frames,
            "lane_gated_frames": self.gated_frames,
            "lane_gated_fraction": self.gated_frames / n,
            "lane_empty_frames": self.empty_frames,
            "lane_refused_points": self.refused_points,
            "lane_track_resets": self.resets,
        }
