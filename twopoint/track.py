"""A closed track: a centerline with a width, and vectorised geometric queries.

Frames: the track lives in the local ENU plane (x east, y north, metres). Arc length ``s_m`` grows
in the driving direction, which is counter-clockwise: every track is reordered CCW on load, so the
left boundary (positive lateral offset) is the inside of the loop.
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

from twopoint.atomic import atomic_path
from twopoint.errors import TwopointError

DEFAULT_SPACING_M = 0.05


@dataclass(frozen=True)
class TrackProjection:
    """Nearest centerline point of each query point (all arrays of shape (M,))."""

    s_m: np.ndarray  # arc length of the nearest centerline point
    lateral_m: np.ndarray  # signed offset from the centerline, left (inside) positive
    x_m: np.ndarray  # nearest centerline point
    y_m: np.ndarray
    heading_rad: np.ndarray  # centerline tangent direction at s
    width_m: np.ndarray  # surface width at s


class Track:
    """Closed centerline, evenly resampled at ``spacing_m``, with a (possibly varying) width."""

    def __init__(
        self,
        xy_m: np.ndarray,
        width_m: np.ndarray | float,
        name: str = "track",
        spacing_m: float = DEFAULT_SPACING_M,
        source: str | None = None,
    ) -> None:
        where = source or name
        xy = np.asarray(xy_m, dtype=float)
        if xy.ndim != 2 or xy.shape[1] != 2:
            raise TwopointError(f"{where}: centerline must be an (N, 2) array of x_m, y_m")
        width = np.broadcast_to(np.asarray(width_m, dtype=float), (len(xy),)).copy()
        if not (np.all(np.isfinite(xy)) and np.all(np.isfinite(width))):
            raise TwopointError(f"{where}: non-finite coordinate or width")
        if np.any(width <= 0):
            raise TwopointError(f"{where}: width_m must be positive")
        # drop repeated points, including an explicit closing point equal to the first
        keep = np.r_[True, np.any(np.abs(np.diff(xy, axis=0)) > 1e-9, axis=1)]
        xy, width = xy[keep], width[keep]
        if len(xy) > 1 and np.allclose(xy[0], xy[-1], atol=1e-9):
            xy, width = xy[:-1], width[:-1]
        if len(xy) < 4:
            raise TwopointError(f"{where}: degenerate track: needs at least 4 distinct points")
        seg = np.linalg.norm(np.diff(np.vstack([xy, xy[:1]]), axis=0), axis=1)
        gap, typical = seg[-1], float(np.median(seg[:-1]))
        if gap > 5.0 * typical and gap > 1.0:
            raise TwopointError(
                f"{where}: track is open: last point is {gap:.2f} m from the first "
                f"(median spacing {typical:.2f} m); list a closed loop"
            )
        crossing = _first_self_intersection(xy)
        if crossing is not None:
            raise TwopointError(
                f"{where}: track is self-intersecting near x={crossing[0]:.2f} m, y={crossing[1]:.2f} m"
            )
        area = _signed_area(xy)
        if abs(area) < 1.0:
            raise TwopointError(f"{where}: degenerate track: encloses {abs(area):.3f} m^2")
        if area < 0:  # make CCW
            xy, width = xy[::-1].copy(), width[::-1].copy()
        self.name = name
        self.xy_m, self.width_m, self.length_m = _resample_closed(xy, width, spacing_m)
        self.spacing_m = self.length_m / len(self.xy_m)
        self.s_m = np.arange(len(self.xy_m)) * self.spacing_m
        nxt = np.roll(self.xy_m, -1, axis=0)
        d = nxt - self.xy_m
        self._seg_heading = np.arctan2(d[:, 1], d[:, 0])
        self._seg_len = np.linalg.norm(d, axis=1)
        self._tree = cKDTree(self.xy_m)
        # curvature from the periodic spline of the resampled points
        s_closed = np.r_[self.s_m, self.length_m]
        pts = np.vstack([self.xy_m, self.xy_m[:1]])
        self._spline = CubicSpline(s_closed, pts, bc_type="periodic")

    # ----- construction -------------------------------------------------------------------------
    @classmethod
    def from_csv(cls, path: str | os.PathLike[str], spacing_m: float = DEFAULT_SPACING_M) -> Track:
        """Read ``x_m,y_m[,width_m]`` rows after a header line; width defaults to 3 m."""
        p = Path(path)
        if not p.is_file():
            raise TwopointError(f"{p}: track CSV not found")
        rows: list[list[float]] = []
        with p.open(newline="") as fh:
            reader = csv.reader(fh)
            head = next(reader, None)
            if head is None:
                raise TwopointError(f"{p}: empty track CSV (expected header x_m,y_m[,width_m])")
            cols = [h.strip() for h in head]
            if cols[:2] != ["x_m", "y_m"] or (len(cols) > 2 and cols[2] != "width_m"):
                raise TwopointError(f"{p}: header must be x_m,y_m[,width_m], got {','.join(cols)}")
            for lineno, row in enumerate(reader, start=2):
                if not row or all(not c.strip() for c in row):
                    continue
                if len(row) != len(cols):
                    raise TwopointError(
                        f"{p}:{lineno}: expected {len(cols)} fields, got {len(row)}"
                    )
                try:
                    rows.append([float(c) for c in row])
                except ValueError:
                    raise TwopointError(f"{p}:{lineno}: not a number in {row!r}") from None
        if not rows:
            raise TwopointError(f"{p}: no track points")
        a = np.array(rows)
        width = a[:, 2] if a.shape[1] > 2 else 3.0
        return cls(a[:, :2], width, name=p.stem, spacing_m=spacing_m, source=str(p))

    def to_csv(self, path: str | os.PathLike[str], step_m: float = 0.1) -> None:
        """Write ``x_m,y_m,width_m`` rows (atomically: temporary name, then rename)."""
        p = Path(path)
        n = max(8, round(self.length_m / step_m))
        s = np.arange(n) * self.length_m / n
        xy = self.position(s)
        w = self.width_at(s)
        with atomic_path(p) as tmp, tmp.open("w", newline="") as fh:
            fh.write("x_m,y_m,width_m\n")
            for (x, y), wi in zip(xy, w, strict=True):
                fh.write(f"{x:.4f},{y:.4f},{wi:.4f}\n")

    # ----- queries ------------------------------------------------------------------------------
    def wrap_s(self, s_m: np.ndarray | float) -> np.ndarray:
        """Arc length wrapped into [0, length)."""
        return np.mod(np.asarray(s_m, dtype=float), self.length_m)

    def position(self, s_m: np.ndarray | float) -> np.ndarray:
        """Centerline point(s) (…, 2) at arc length ``s_m``."""
        return self._spline(self.wrap_s(s_m))

    def heading(self, s_m: np.ndarray | float) -> np.ndarray:
        """Centerline tangent direction (rad, ENU, CCW from east) at ``s_m``."""
        d = self._spline(self.wrap_s(s_m), 1)
        return np.arctan2(d[..., 1], d[..., 0])

    def curvature(self, s_m: np.ndarray | float) -> np.ndarray:
        """Signed curvature (1/m, left turn positive) at ``s_m``."""
        s = self.wrap_s(s_m)
        d1, d2 = self._spline(s, 1), self._spline(s, 2)
        num = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
        return num / np.maximum(np.linalg.norm(d1, axis=-1) ** 3, 1e-12)

    def width_at(self, s_m: np.ndarray | float) -> np.ndarray:
        """Surface width (m) at ``s_m``."""
        s = self.wrap_s(s_m)
        sp = np.r_[self.s_m, self.length_m]
        return np.interp(s, sp, np.r_[self.width_m, self.width_m[:1]])

    def offset_point(self, s_m: np.ndarray | float, lateral_m: np.ndarray | float) -> np.ndarray:
        """Point(s) at arc length ``s_m`` and signed lateral offset ``lateral_m`` (left positive)."""
        p = self.position(s_m)
        h = self.heading(s_m)
        lat = np.asarray(lateral_m, dtype=float)
        return p + np.stack([-np.sin(h) * lat, np.cos(h) * lat], axis=-1)

    def project(self, points_xy_m: np.ndarray) -> TrackProjection:
        """Nearest centerline point of each (M, 2) query point, with signed lateral offset."""
        q = np.atleast_2d(np.asarray(points_xy_m, dtype=float))
        n = len(self.xy_m)
        _, idx = self._tree.query(q)
        best_d2 = np.full(len(q), np.inf)
        best_s = np.zeros(len(q))
        best_lat = np.zeros(len(q))
        best_p = np.zeros_like(q)
        best_h = np.zeros(len(q))
        for i0 in ((idx - 1) % n, idx):  # the two segments touching the nearest vertex
            a = self.xy_m[i0]
            b = self.xy_m[(i0 + 1) % n]
            ab = b - a
            L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
            t = np.clip(np.einsum("ij,ij->i", q - a, ab) / L2, 0.0, 1.0)
            p = a + ab * t[:, None]
            d = q - p
            d2 = np.einsum("ij,ij->i", d, d)
            cross = ab[:, 0] * d[:, 1] - ab[:, 1] * d[:, 0]
            lat = np.sign(cross) * np.sqrt(d2)
            better = d2 < best_d2
            best_d2 = np.where(better, d2, best_d2)
            best_s = np.where(better, self.s_m[i0] + t * self._seg_len[i0], best_s)
            best_lat = np.where(better, lat, best_lat)
            best_p = np.where(better[:, None], p, best_p)
            best_h = np.where(better, self._seg_heading[i0], best_h)
        s = self.wrap_s(best_s)
        return TrackProjection(s, best_lat, best_p[:, 0], best_p[:, 1], best_h, self.width_at(s))

    def lateral_offset(self, points_xy_m: np.ndarray) -> np.ndarray:
        """Signed lateral offset (m, left positive) of each point from the centerline."""
        return self.project(points_xy_m).lateral_m

    def inside(self, points_xy_m: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """True where a point lies on the driving surface, at least ``margin_m`` inside its edge."""
        pr = self.project(points_xy_m)
        return np.abs(pr.lateral_m) <= pr.width_m / 2.0 - margin_m

    def boundaries(self) -> tuple[np.ndarray, np.ndarray]:
        """Left (inner) and right (outer) boundary polylines, each (N, 2)."""
        return (
            self.offset_point(self.s_m, self.width_m / 2.0),
            self.offset_point(self.s_m, -self.width_m / 2.0),
        )

    def __repr__(self) -> str:
        return f"Track({self.name!r}, length={self.length_m:.2f} m, n={len(self.xy_m)})"


# ----- geometry helpers -----------------------------------------------------------------------------
def _signed_area(xy: np.ndarray) -> float:
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _first_self_intersection(xy: np.ndarray) -> np.ndarray | None:
    """A point where two non-adjacent segments of the closed polyline cross, else None."""
    a = xy
    b = np.roll(xy, -1, axis=0)
    n = len(a)
    for i in range(n):
        j = np.arange(i + 2, n)
        if i == 0:
            j = j[j != n - 1]  # the closing segment touches segment 0
        if len(j) == 0:
            continue
        p, r = a[i], b[i] - a[i]
        q, sv = a[j], b[j] - a[j]
        denom = r[0] * sv[:, 1] - r[1] * sv[:, 0]
        qp = q - p
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (qp[:, 0] * sv[:, 1] - qp[:, 1] * sv[:, 0]) / denom
            u = (qp[:, 0] * r[1] - qp[:, 1] * r[0]) / denom
        hit = (np.abs(denom) > 1e-12) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
        if np.any(hit):
            return p + r * t[np.argmax(hit)]
    return None


def _resample_closed(
    xy: np.ndarray, width: np.ndarray, spacing_m: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """Evenly resample a closed polyline by a periodic spline in chord length, then arc length."""
    pts = np.vstack([xy, xy[:1]])
    chord = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
    spl = CubicSpline(chord, pts, bc_type="periodic")
    fine = np.linspace(0.0, chord[-1], max(2000, 20 * len(xy)))
    fp = spl(fine)
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(fp, axis=0), axis=1))]
    length = float(arc[-1])
    n = max(16, round(length / spacing_m))
    s = np.arange(n) * length / n
    u = np.interp(s, arc, fine)
    w = np.interp(u, chord, np.r_[width, width[:1]])
    return spl(u), w, length
