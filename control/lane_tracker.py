"""The lane centre ahead tracked over frames: an iterated Kalman filter on the lane as a curve.

State ``z = [y0, psi0, k_0 .. k_{K-1}]``: where the lane centre crosses base_link's lateral axis
(``y0``, m, left positive), its heading there relative to base_link (``psi0``, rad) and its
curvature ``k_j`` (1/m, left positive) at knots ``s_j = j * knot_spacing_m`` of arc length along
it, linear between knots; base_link is the one at the newest frame's exposure. The lane's points
follow by integrating the heading along the arc (``curve``). Unlike lateral offsets at fixed
forward distances, this describes a lane that runs sideways across the view (a hairpin) as well
as a straight one, and what lies beyond the view is carried as a curvature, not as a straight
extrapolation (docs/runtime.md, "The lane track").

- **Predict** from one exposure to the next with the car's measured motion (dx, dy, dyaw: the
  gyro and wheel speeds, :mod:`twopoint.control.odometry`): the curve is moved rigidly into the new
  base_link and cut where it crosses the new lateral axis; the curvature knots slide back along
  the arc by the distance that cut moved, and a knot slid in from beyond the last one takes the
  last one's value, less certain with every metre (``process_curvature_ext_per_m``). The lane does
  not move on the ground, so the process noise is small and grows with the distance driven
  (odometry error: offset, heading and a smooth curvature random walk).
- **Update** with the frame's path points, each a measurement of its normal distance from the
  curve (iterated: the curve is re-linearised at the updated state, ``iterations``). A point's
  noise comes from its trough in the cost map: ``sigma_px = hypot(sigma_floor_px,
  sigma_width_factor * width_px)`` times ``max(1, contrast_ref / contrast)``, measured along the
  row and taken whole as the error across the lane (docs/runtime.md says why it is not shrunk by
  the lane's heading); ``meas_correlation`` of it is shared between neighbouring points (a net's
  error is smooth along the lane, not white). A point past the curve's far end is no measurement.
- **Gate**: points are tested from the nearest up, against the predicted lane (innovation over
  its standard deviation, ``gate_sigma``); the first one out of the gate and every point beyond it
  (the map's trace continues from there: another stretch of track in view, a blot the net got
  wrong) are refused; with fewer than ``min_points`` left the whole frame is refused. Refused
  points and frames are counted (a frame with fewer than ``min_points`` points to begin with shows
  no lane: counted apart, as empty). After ``reset_after`` refused frames in a row the track itself
  may be wrong (e.g. the car was put down by hand). It restarts then onto a candidate: a second
  track begun from the refused frames, which each refused frame corrects (one it would refuse in
  turn begins a new candidate). Once the candidate has taken ``confirm_frames`` frames in a row,
  the next frame it takes replaces the track with it. A run of frames that disagree with each
  other (a view the net reads badly) restarts nothing: the track rides it out on the car's motion.
  A restart fits the frame from a curve read off its own points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

PX_PER_M = 15.0


@dataclass
class LaneTrackerConfig:
    """Shape, noise, gate and reset of :class:`LaneTracker` (m, px, rad, 1/m)."""

    sigma_floor_px: float = 1.0  # a sharp trough's centre (px of the cost map)
    sigma_width_factor: float = 0.15  # sigma grows with the trough's width (px per px)
    contrast_ref: float = 0.3  # a trough shallower than this (median - min) is trusted less
    meas_correlation: float = 0.5  # share of a frame's point noise common to neighbouring points
    correlation_length_m: float = 1.0  # along-lane correlation of the shared measurement noise
    knot_spacing_m: float = 1.0  # arc length between curvature knots
    length_m: float = 9.0  # arc length tracked (the view reaches 6.6 m ahead and 5.3 m aside)
    project_back_m: float = 0.4  # a point is read on the curve from this far before the last's
    project_ahead_m: float = 2.0  # ... to this far beyond it (the first: from the start)
    step_m: float = 0.2  # arc-length step of the curve's integration and read-out
    process_offset_m: float = 0.01  # lateral random walk per sqrt(m) driven
    process_heading_rad: float = 0.005  # heading random walk per sqrt(m) driven
    process_curvature_per_m: float = 0.005  # curvature random walk (1/m) per sqrt(m) driven
    # ... plus this much per 1/m of the knot's own curvature (a tight curve's curvature changes
    # faster along it than a gentle one's; 0: the same random walk everywhere)
    process_curvature_gain: float = 0.0
    process_curvature_ext_per_m: float = 0.1  # a knot slid in beyond the last: sigma per m
    curvature_correlation_m: float = 1.5  # along-arc correlation of the curvature's noise
    unknown_sigma_m: float = 2.0  # where the lane crosses the lateral axis, before any frame
    unknown_heading_rad: float = 0.6  # its heading, before any frame
    unknown_curvature_per_m: float = 0.3  # curvature no frame has shown (a 3.3 m radius at 1 sigma)
    iterations: int = 1  # linearisations per update (a restart takes two more)
    gate_sigma: float = 5.0  # a point this many sigmas off the predicted lane is refused
    min_points: int = 3  # fewer points accepted than this: the frame is refused
    reset_after: int = 20  # this many frames refused in a row (0.5 s at 40 Hz): a restart ...
    confirm_frames: int = 4  # ... onto a candidate that took this many frames in a row (0: from
    # the next frame itself, the rule of bundles built before 2026-12-25 with reset_after 8)
    max_sigma_m: float = 0.4  # lane points less certain than this (normal to it) are not read out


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


@dataclass(frozen=True)
class Curve:
    """The lane's samples along its arc (``s``, m) and their derivatives by the state.

    ``xy`` (M, 2) base_link points, ``psi`` (M,) heading (rad), ``J`` (M, 2, n) d xy / d z,
    ``Jpsi`` (M, n) d psi / d z.
    """

    s: np.ndarray
    xy: np.ndarray
    psi: np.ndarray
    J: np.ndarray
    Jpsi: np.ndarray


def point_sigma_m(width_px: np.ndarray, contrast: np.ndarray, cfg: LaneTrackerConfig) -> np.ndarray:
    """A trough centre's standard deviation along its row (m) from its width and contrast."""
    px = np.hypot(cfg.sigma_floor_px, cfg.sigma_width_factor * np.asarray(width_px, dtype=float))
    shallow = np.maximum(1.0, cfg.contrast_ref / np.maximum(np.asarray(contrast, float), 1e-3))
    return px * shallow / PX_PER_M


def _hat_basis(s: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """(len(s), K): linear interpolation of knot values at ``s`` (held beyond the ends)."""
    K = len(knots)
    sc = np.clip(s, knots[0], knots[-1])
    hi = np.clip(np.searchsorted(knots, sc, side="right"), 1, K - 1)
    lo = hi - 1
    w = (sc - knots[lo]) / (knots[hi] - knots[lo])
    B = np.zeros((len(s), K))
    B[np.arange(len(s)), lo] = 1.0 - w
    B[np.arange(len(s)), hi] += w
    return B


def _between_samples(
    cv: Curve, j: np.ndarray, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Point, heading and their state derivatives a share ``t`` of the way from sample ``j`` to
    sample ``j + 1`` (linear; ``t`` outside [0, 1] extends the segment)."""
    w = t[:, None]
    return (
        cv.xy[j] + w * (cv.xy[j + 1] - cv.xy[j]),
        cv.psi[j] + t * (cv.psi[j + 1] - cv.psi[j]),
        cv.J[j] + w[:, :, None] * (cv.J[j + 1] - cv.J[j]),
        cv.Jpsi[j] + w * (cv.Jpsi[j + 1] - cv.Jpsi[j]),
    )


class LaneTracker:
    """See the module docstring."""

    def __init__(self, cfg: LaneTrackerConfig | None = None, candidate: bool = False) -> None:
        self.cfg = c = cfg or LaneTrackerConfig()
        # restart candidates are kept by the track itself (not by a candidate, nor under the old
        # rule, confirm_frames=0, which restarts from the frame itself)
        self._keeps_candidate = not candidate and c.confirm_frames > 0
        self._candidate: LaneTracker | None = None
        self._candidate_run = 0  # frames the candidate took in a row
        if not (0 < c.step_m <= c.knot_spacing_m < c.length_m):
            raise ValueError("lane tracker: need 0 < step_m <= knot_spacing_m < length_m")
        self.knots = np.arange(0.0, c.length_m + 1e-9, c.knot_spacing_m)
        K = len(self.knots)
        self.n = K + 2
        self.s = np.arange(0.0, self.knots[-1] + 1e-9, c.step_m)
        M = len(self.s)
        # cumulative trapezoid along the samples: (C v)[m] = integral of v from 0 to s_m
        C = np.zeros((M, M))
        for m in range(1, M):
            C[m, :m] += 0.5 * c.step_m
            C[m, 1 : m + 1] += 0.5 * c.step_m
        self._C = C
        # heading change along the arc per knot curvature (the knots interpolated at the samples)
        self._Apsi = C @ _hat_basis(self.s, self.knots)
        d = self.knots[:, None] - self.knots[None, :]
        self._Kk = np.exp(-0.5 * (d / c.curvature_correlation_m) ** 2)
        self.z = np.zeros(self.n)
        self.P = self._prior()
        self.initialised = False
        self.refused_in_row = 0
        self.frames = self.gated_frames = self.refused_points = self.resets = 0
        self.empty_frames = 0  # frames with fewer than min_points points (no lane seen)
        self._path: np.ndarray | None = None  # path()'s result until the state changes

    def _prior(self) -> np.ndarray:
        c = self.cfg
        P = np.zeros((self.n, self.n))
        P[0, 0] = c.unknown_sigma_m**2
        P[1, 1] = c.unknown_heading_rad**2
        P[2:, 2:] = c.unknown_curvature_per_m**2 * (self._Kk + 1e-6 * np.eye(self.n - 2))
        return P

    # ----- the curve -----------------------------------------------------------------------------
    def curve(self, z: np.ndarray | None = None) -> Curve:
        """The lane of state ``z`` (the track's own by default) sampled along its arc."""
        z = self.z if z is None else z
        M, n = len(self.s), self.n
        psi = z[1] + self._Apsi @ z[2:]
        cs, sn = np.cos(psi), np.sin(psi)
        xy = np.c_[self._C @ cs, z[0] + self._C @ sn]
        Jpsi = np.zeros((M, n))
        Jpsi[:, 1] = 1.0
        Jpsi[:, 2:] = self._Apsi
        J = np.zeros((M, 2, n))
        J[:, 0, :] = self._C @ (-sn[:, None] * Jpsi)
        J[:, 1, :] = self._C @ (cs[:, None] * Jpsi)
        J[:, 1, 0] = 1.0
        return Curve(self.s, xy, psi, J, Jpsi)

    @staticmethod
    def _at(cv: Curve, s: float) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
        """Point, heading and their state derivatives at arc length ``s`` (straight beyond the
        sampled ends)."""
        M = len(cv.s)
        step = cv.s[1] - cv.s[0]
        i = int(np.clip(math.floor(s / step), 0, M - 2))
        w = s / step - i
        if 0.0 <= w <= 1.0:
            j, t = np.array([i]), np.array([w])
            q, psi, Jq, Jpsi = _between_samples(cv, j, t)
            return q[0], float(psi[0]), Jq[0], Jpsi[0]
        j = 0 if s < 0 else M - 1  # off an end: along the end's tangent
        ds = s - cv.s[j]
        t = np.array([math.cos(cv.psi[j]), math.sin(cv.psi[j])])
        nrm = np.array([-t[1], t[0]])
        J = cv.J[j] + ds * nrm[:, None] * cv.Jpsi[j][None, :]
        return cv.xy[j] + ds * t, float(cv.psi[j]), J, cv.Jpsi[j]

    def _project(
        self, cv: Curve, pts: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Each point's nearest place on the curve: arc length, the lane's heading there, the
        signed normal distance (left of the lane positive) and its derivative by the state. A
        point before the curve's start is read on its first segment extended; one past its far
        end gets s = nan."""
        M = len(cv.s)
        step = cv.s[1] - cv.s[0]
        d2 = ((pts[:, None, :] - cv.xy[None, :, :]) ** 2).sum(axis=2)
        # the points come in order along the lane (the trace runs from the car out): each is read
        # on the curve from a little before the last one's place to some way beyond it, so that a
        # curve turning back on itself is not read at its far end
        back = max(int(round(self.cfg.project_back_m / step)), 1)
        ahead = max(int(round(self.cfg.project_ahead_m / step)), 1)
        m = np.empty(len(pts), dtype=int)
        lo_i, hi_i = 0, ahead
        for k in range(len(pts)):
            row = d2[k, lo_i : min(hi_i, M - 1) + 1]
            m[k] = lo_i + int(np.argmin(row))
            lo_i, hi_i = max(m[k] - back, 0), m[k] + ahead
        # the segment about the nearest sample on the point's side of it, along the lane
        tang = np.c_[np.cos(cv.psi[m]), np.sin(cv.psi[m])]
        fwd = ((pts - cv.xy[m]) * tang).sum(axis=1) >= 0.0
        j = np.clip(np.where(fwd, m, m - 1), 0, M - 2)
        a, seg = cv.xy[j], cv.xy[j + 1] - cv.xy[j]
        t = ((pts - a) * seg).sum(axis=1) / np.maximum((seg * seg).sum(axis=1), 1e-12)
        t = np.where(j > 0, np.maximum(t, 0.0), t)  # before the start: the first one extended
        t = np.where(j < M - 2, np.minimum(t, 1.0), t)
        q, psi, Jq, _ = _between_samples(cv, j, t)
        nrm = np.c_[-np.sin(psi), np.cos(psi)]
        dist = (nrm * (pts - q)).sum(axis=1)
        H = (nrm[:, :, None] * Jq).sum(axis=1)  # d (n . q) / dz: the curve's normal place moves
        s_pts = np.where(t > 1.0, np.nan, cv.s[j] + t * step)
        return s_pts, psi, dist, H

    # ----- predict -------------------------------------------------------------------------------
    def predict(self, motion: tuple[float, float, float]) -> None:
        """Carry the lane from base_link's old frame into its frame after ``motion`` = (dx_m,
        dy_m, dyaw_rad), given in the old frame."""
        if self._candidate is not None:
            self._candidate.predict(motion)
        if not self.initialised:
            return
        dx, dy, dyaw = motion
        if dx == 0.0 and dy == 0.0 and dyaw == 0.0:
            return
        self._path = None
        cfg = self.cfg
        cv = self.curve()
        c, s = math.cos(dyaw), math.sin(dyaw)
        rel = cv.xy - np.array([dx, dy])
        xn = c * rel[:, 0] + s * rel[:, 1]  # new forward coordinate of each sample
        # the arc length where the curve crosses the new lateral axis
        if xn[0] >= 0.0:
            s_cut = -xn[0] / max(math.cos(cv.psi[0] - dyaw), 0.1)
        else:
            up = np.flatnonzero((xn[:-1] < 0.0) & (xn[1:] >= 0.0))
            if up.size == 0:  # the car has driven off the end of what is tracked: start over
                self.initialised = False
                self.resets += 1
                return
            i = int(up[0])
            s_cut = float(cv.s[i] + (0.0 - xn[i]) / (xn[i + 1] - xn[i]) * (cv.s[i + 1] - cv.s[i]))
        q, psi, Jq, Jpsi = self._at(cv, s_cut)
        psi_new = psi - dyaw
        cpn = max(math.cos(psi_new), 0.1)
        # d(new x, new y of the cut point) / dz, and the cut sliding along the curve to x = 0
        Jx_new = c * Jq[0] + s * Jq[1]
        Jy_new = -s * Jq[0] + c * Jq[1]
        ds_dz = -Jx_new / cpn
        kappa_cut = float(_hat_basis(np.array([s_cut]), self.knots)[0] @ self.z[2:])
        F = np.zeros((self.n, self.n))
        F[0] = Jy_new + math.sin(psi_new) * ds_dz
        F[1] = Jpsi + kappa_cut * ds_dz
        W = _hat_basis(self.knots + s_cut, self.knots)
        F[2:, 2:] = W
        y_new = -s * (q[0] - dx) + c * (q[1] - dy)
        self.z = np.r_[y_new, psi_new, W @ self.z[2:]]
        travelled = abs(s_cut)
        Q = np.zeros((self.n, self.n))
        Q[0, 0] = cfg.process_offset_m**2 * travelled
        Q[1, 1] = cfg.process_heading_rad**2 * travelled
        if cfg.process_curvature_gain == 0.0:
            Q[2:, 2:] = cfg.process_curvature_per_m**2 * travelled * self._Kk
        else:  # each knot's sigma from its (slid) curvature, the correlation kept
            sig_k = cfg.process_curvature_per_m + cfg.process_curvature_gain * np.abs(self.z[2:])
            Q[2:, 2:] = travelled * (sig_k[:, None] * self._Kk * sig_k[None, :])
        beyond = np.maximum(self.knots + s_cut - self.knots[-1], 0.0)
        ext = np.minimum(
            (cfg.process_curvature_ext_per_m * beyond) ** 2, cfg.unknown_curvature_per_m**2
        )
        Q[2:, 2:] += np.diag(ext)
        P = F @ self.P @ F.T + Q
        self.P = 0.5 * (P + P.T)

    # ----- update --------------------------------------------------------------------------------
    def _noise(self, s_pts: np.ndarray, sigma: np.ndarray) -> np.ndarray:
        rho = self.cfg.meas_correlation
        d = s_pts[:, None] - s_pts[None, :]
        k = np.exp(-0.5 * (d / self.cfg.correlation_length_m) ** 2)
        return np.outer(sigma, sigma) * ((1.0 - rho) * np.eye(len(s_pts)) + rho * k)

    def _initial_guess(self, pts: np.ndarray) -> np.ndarray:
        """A state read off a frame's own points: offset and heading of the first, curvature from
        the heading's change along the polyline (a linearisation point for a restart)."""
        seg = np.diff(pts, axis=0)
        ds = np.hypot(seg[:, 0], seg[:, 1])
        ang = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
        if len(ang) >= 5:  # a 5-segment running mean: the trough centres are noisy by pixels
            ang = np.convolve(np.pad(ang, 2, mode="edge"), np.ones(5) / 5, mode="valid")
        s_mid = np.cumsum(ds) - 0.5 * ds
        z = np.zeros(self.n)
        z[1] = ang[0]
        z[0] = pts[0, 1] - pts[0, 0] * math.tan(float(np.clip(ang[0], -1.2, 1.2)))
        if len(ang) >= 3:
            kap = np.gradient(ang, s_mid)
            k = np.interp(self.knots, s_mid, kap)
            z[2:] = np.clip(k, -1.0, 1.0)
        return z

    def update(self, meas: LaneMeasurement) -> LaneUpdate:
        """Correct the track with one frame's path (see the module docstring)."""
        cfg = self.cfg
        self.frames += 1
        pts = np.asarray(meas.path_m, dtype=float).reshape(-1, 2)
        sig_all = point_sigma_m(meas.width_px, meas.contrast, cfg)
        keep = np.isfinite(pts).all(axis=1) & np.isfinite(sig_all)
        order = np.argsort(pts[keep, 0], kind="stable")
        pts, sig = pts[keep][order], sig_all[keep][order]
        if len(pts) < cfg.min_points:  # no lane in view: nothing to correct, nothing refused
            self.empty_frames += 1
            return LaneUpdate(0, 0, False, False)
        # a state that is no longer a number or a covariance rounded indefinite gates nothing
        # and steers by nothing: the track starts over from this frame
        healthy = bool(
            np.all(np.isfinite(self.z))
            and np.all(np.isfinite(self.P))
            and np.all(np.diag(self.P) > 0.0)
        )
        restart = not self.initialised or not healthy
        if cfg.confirm_frames == 0 and self.refused_in_row >= cfg.reset_after:
            restart = True  # the rule before 2026-12-25: the next frame restarts it, itself
        fed = False  # the candidate has had this frame
        if not restart and self.refused_in_row >= cfg.reset_after and self._keeps_candidate:
            up = self._feed_candidate(meas)
            fed = True
            if self._candidate_run > cfg.confirm_frames:
                return self._adopt_candidate(up)
        if restart:
            z0, P0 = np.zeros(self.n), self._prior()
            zi = self._initial_guess(pts)
            n_ok = len(pts)
            iterations = cfg.iterations + 2
            first = None
        else:
            z0, P0, zi = self.z, self.P, self.z
            first = self._project(self.curve(), pts)
            # points past the tracked length's end are not measurements of it (not refused)
            within = np.isfinite(first[0])
            if within.sum() < cfg.min_points:
                self.empty_frames += 1
                return LaneUpdate(0, 0, False, False)
            pts, sig = pts[within], sig[within]
            first = tuple(v[within] for v in first)
            _, _, nu, H = first
            s_ii = np.sum((H @ P0) * H, axis=1) + sig**2
            with np.errstate(invalid="ignore"):
                bad = np.abs(nu) > cfg.gate_sigma * np.sqrt(s_ii)
            out = np.flatnonzero(bad)
            n_ok = int(out[0]) if out.size else len(pts)
            if n_ok < cfg.min_points:
                if not fed and self._keeps_candidate:
                    self._feed_candidate(meas)
                return self._refuse(len(pts))
            iterations = cfg.iterations
        pts_ok, sig_ok = pts[:n_ok], sig[:n_ok]
        if first is not None:
            first = tuple(v[:n_ok] for v in first)
        z, P = self._iterate(z0, P0, zi, pts_ok, sig_ok, iterations, first)
        if z is None or P is None:
            if restart:  # the prior itself cannot take these points: refuse the frame
                return self._refuse(len(pts))
            return self._start_over(meas)  # a state the frames drove into a corner
        self.z, self.P = z, P
        self._path = None
        if restart:
            self.resets += int(self.initialised)
        self.initialised = True
        self.refused_in_row = 0
        self._candidate, self._candidate_run = None, 0
        refused = len(pts) - n_ok
        self.refused_points += refused
        return LaneUpdate(n_ok, refused, False, restart)

    def _iterate(
        self,
        z0: np.ndarray,
        P0: np.ndarray,
        zi: np.ndarray,
        pts: np.ndarray,
        sig: np.ndarray,
        iterations: int,
        first: tuple[np.ndarray, ...] | None = None,
    ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Iterated EKF: the update of (z0, P0) by the points, linearised at ``zi`` (whose
        projection ``first`` may be given) and then at each new estimate; (None, None) when a
        gain cannot be solved or P leaves positive."""
        z = zi
        H = R = G = None
        for it in range(max(iterations, 1)):
            if it == 0 and first is not None:
                s_pts, _, nu, H = first
            else:
                s_pts, _, nu, H = self._project(self.curve(z), pts)
            ok = np.isfinite(s_pts)
            if ok.sum() < self.cfg.min_points:
                return None, None
            s_pts, nu, H = s_pts[ok], nu[ok], H[ok]
            R = self._noise(s_pts, sig[ok])
            HP = H @ P0
            S = HP @ H.T + R
            try:
                G = np.linalg.solve(S, HP).T
            except np.linalg.LinAlgError:
                return None, None
            z = z0 + G @ (nu + H @ (z - z0))
            if not np.all(np.isfinite(z)):
                return None, None
        assert H is not None and R is not None and G is not None
        I_GH = np.eye(self.n) - G @ H
        P = I_GH @ P0 @ I_GH.T + G @ R @ G.T  # Joseph form
        if not np.all(np.diag(P) > 0.0):
            return None, None
        return z, 0.5 * (P + P.T)

    def _start_over(self, meas: LaneMeasurement) -> LaneUpdate:
        """Restart the track from ``meas`` (counted), dropping the state it could not update."""
        self.initialised = False
        self.resets += 1
        self.frames -= 1  # counted again by the restart
        return self.update(meas)

    def _feed_candidate(self, meas: LaneMeasurement) -> LaneUpdate:
        """Give a refused frame to the restart candidate (begun from it when there is none, or
        when the candidate refuses it too); counts the frames it took in a row."""
        c = self._candidate
        up = c.update(meas) if c is not None else None
        if c is None or up is None or up.gated or not c.initialised:
            c = self._candidate = LaneTracker(self.cfg, candidate=True)
            up = c.update(meas)
            self._candidate_run = 0
        if c.initialised and not up.gated:
            self._candidate_run += 1
        return up

    def _adopt_candidate(self, up: LaneUpdate) -> LaneUpdate:
        """Replace the track with its confirmed restart candidate (counted as a reset)."""
        c = self._candidate
        assert c is not None
        self.z, self.P = c.z.copy(), c.P.copy()
        self._path = None
        self.resets += 1
        self.refused_in_row = 0
        self._candidate, self._candidate_run = None, 0
        return LaneUpdate(up.accepted, 0, False, True)

    def _refuse(self, n_points: int) -> LaneUpdate:
        self.gated_frames += 1
        self.refused_points += n_points
        self.refused_in_row += 1
        return LaneUpdate(0, n_points, True, False)

    # ----- read-out ------------------------------------------------------------------------------
    def path(self) -> np.ndarray:
        """The tracked lane centre (n, 2) along its arc, as far as it is certain enough to steer
        by (its normal standard deviation within ``max_sigma_m``), near first."""
        if not self.initialised:
            return np.zeros((0, 2))
        if self._path is not None:
            return self._path
        cv = self.curve()
        nrm = np.c_[-np.sin(cv.psi), np.cos(cv.psi)]
        Jn = np.einsum("mi,min->mn", nrm, cv.J)
        var = np.einsum("mn,nk,mk->m", Jn, self.P, Jn)
        ok = np.sqrt(np.maximum(var, 0.0)) <= self.cfg.max_sigma_m
        n = int(np.argmin(ok)) if not ok.all() else len(ok)  # the lane is one piece
        self._path = cv.xy[:n]
        return self._path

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
