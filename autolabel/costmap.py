"""Quadratic top-down lane cost maps from a pose and the surveyed centerline.

The map (``ROWS`` x ``COLS`` = 128 x 160 at 15 px/m) lies on the horizontal plane under the car,
in its heading frame: roll and pitch do not tilt it. The bottom edge's centre is base_link, the car
faces up the image, left is left. Pixel (r, c), r = 0 at the top, has its centre at
``x_forward = (127 - r + 0.5) / 15`` m and ``y_left = (79.5 - c) / 15`` m. Its cost is
``min((2 d / w)^2, 1)``, ``d`` the horizontal distance to the centerline and ``w`` the track width
there; PNG labels store ``round(65535 * cost)`` as 16 bits.

Speed: the signed lateral offset from the centerline and the width are sampled once on a world grid
(:class:`CenterlineField`, 5 cm); a frame's map is a bilinear lookup of that grid at its 20,480
pixel centres (``cv2.remap``). The signed offset is smooth near the track, so the lookup error is
far below a millimetre there (docs/autolabel.md); the unsigned distance, continuous everywhere,
guards the places where the signed one jumps (between two far-apart parts of the track).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from twopoint.errors import TwopointError
from twopoint.track import Track

ROWS = 128
COLS = 160
PX_PER_M = 15.0
PNG_SCALE = 65535


def pixel_centres_base() -> tuple[np.ndarray, np.ndarray]:
    """x_forward_m and y_left_m (each ROWS x COLS) of every map pixel centre in the heading frame."""
    r = np.arange(ROWS, dtype=np.float64)[:, None]
    c = np.arange(COLS, dtype=np.float64)[None, :]
    x = np.broadcast_to((ROWS - 1 - r + 0.5) / PX_PER_M, (ROWS, COLS))
    y = np.broadcast_to((COLS / 2 - 0.5 - c) / PX_PER_M, (ROWS, COLS))
    return np.ascontiguousarray(x), np.ascontiguousarray(y)


def quadratic_cost(lateral_m: np.ndarray, width_m: np.ndarray) -> np.ndarray:
    """``min((2 d / w)^2, 1)``: 0 on the centerline, 1 at the track's edge and beyond it."""
    return np.minimum((2.0 * np.abs(lateral_m) / width_m) ** 2, 1.0)


def row_from_bottom(r: int) -> int:
    """Rows counted from the bottom edge (the bottom row is 0) of image row ``r``."""
    return ROWS - 1 - r


def heading_pose(world_T_base: np.ndarray) -> tuple[float, float, float]:
    """(x_m, y_m, yaw_rad) of base_link on the horizontal plane: yaw of the x axis's projection."""
    T = np.asarray(world_T_base, dtype=float)
    return float(T[0, 3]), float(T[1, 3]), float(np.arctan2(T[1, 0], T[0, 0]))


@dataclass(frozen=True)
class FieldGrid:
    """A world raster: pixel (i, j) centre at (x0_m + j * res_m, y0_m + i * res_m)."""

    x0_m: float
    y0_m: float
    res_m: float
    shape: tuple[int, int]  # (rows along y, columns along x)


class CenterlineField:
    """Signed lateral offset, unsigned distance and width of a centerline, sampled on a world grid.

    ``margin_m`` beyond the widest half-width around the centerline's bounding box: a point outside
    the grid is farther than half the width from the centerline, so its cost is 1.
    """

    def __init__(self, track: Track, res_m: float = 0.05, margin_m: float = 1.0) -> None:
        if res_m <= 0:
            raise TwopointError(f"costmap.field_res_m must be positive, got {res_m}")
        half_w = float(np.max(track.width_m)) / 2.0
        lo = track.xy_m.min(axis=0) - half_w - margin_m
        hi = track.xy_m.max(axis=0) + half_w + margin_m
        nx = int(np.ceil((hi[0] - lo[0]) / res_m)) + 1
        ny = int(np.ceil((hi[1] - lo[1]) / res_m)) + 1
        if nx > 32000 or ny > 32000:
            raise TwopointError(
                f"centerline spans {hi[0] - lo[0]:.0f} x {hi[1] - lo[1]:.0f} m: too large for a "
                f"{res_m} m field grid (raise costmap.field_res_m)"
            )
        self.track = track
        self.grid = FieldGrid(float(lo[0]), float(lo[1]), float(res_m), (ny, nx))
        gx = lo[0] + res_m * np.arange(nx)
        gy = lo[1] + res_m * np.arange(ny)
        X, Y = np.meshgrid(gx, gy)
        pr = track.project(np.column_stack([X.ravel(), Y.ravel()]))
        self.signed_m = pr.lateral_m.reshape(ny, nx).astype(np.float32)
        self.width_m = pr.width_m.reshape(ny, nx).astype(np.float32)
        self.unsigned_m = np.abs(self.signed_m)
        self._far = float(2.0 * half_w + margin_m + 1.0)  # beyond the grid: surely off the track
        self._x_base, self._y_base = pixel_centres_base()

    def world_points(self, world_T_base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World x_m, y_m (ROWS x COLS) of every map pixel centre for the car at ``world_T_base``."""
        x0, y0, yaw = heading_pose(world_T_base)
        c, s = np.cos(yaw), np.sin(yaw)
        wx = x0 + c * self._x_base - s * self._y_base
        wy = y0 + s * self._x_base + c * self._y_base
        return wx, wy

    def _lookup(
        self, field: np.ndarray, mx: np.ndarray, my: np.ndarray, border: float
    ) -> np.ndarray:
        return cv2.remap(
            field,
            mx,
            my,
            interpolation=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=border,
        )

    def cost(self, world_T_base: np.ndarray) -> np.ndarray:
        """Cost map (ROWS x COLS, float32 in [0, 1]) for base_link at ``world_T_base``."""
        wx, wy = self.world_points(world_T_base)
        g = self.grid
        mx = ((wx - g.x0_m) / g.res_m).astype(np.float32)
        my = ((wy - g.y0_m) / g.res_m).astype(np.float32)
        signed = self._lookup(self.signed_m, mx, my, self._far)
        unsigned = self._lookup(self.unsigned_m, mx, my, self._far)
        width = self._lookup(self.width_m, mx, my, 1.0)
        cost = quadratic_cost(signed, width)
        # where the signed offset jumps (the medial axis between far-apart parts of the track) its
        # interpolation is meaningless; the unsigned distance there is large and continuous
        cost[unsigned > width] = 1.0
        return cost.astype(np.float32)


def to_png16(cost: np.ndarray) -> np.ndarray:
    """uint16 label image: round(65535 * cost)."""
    return np.rint(np.clip(cost, 0.0, 1.0) * PNG_SCALE).astype(np.uint16)


def from_png16(label: np.ndarray) -> np.ndarray:
    """Cost in [0, 1] (float32) of a uint16 label image."""
    if label.dtype != np.uint16 or label.shape != (ROWS, COLS):
        raise TwopointError(
            f"cost map label: expected uint16 {ROWS}x{COLS}, got {label.dtype} {label.shape}"
        )
    return label.astype(np.float32) / PNG_SCALE


def encode_png16(cost: np.ndarray) -> bytes:
    """16-bit grey PNG bytes of a cost map."""
    ok, buf = cv2.imencode(".png", to_png16(cost), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise TwopointError("PNG encoding of a cost map failed")
    return buf.tobytes()


def decode_png16(data: bytes, where: str = "cost map") -> np.ndarray:
    """Cost in [0, 1] of 16-bit PNG bytes."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise TwopointError(f"{where}: not a PNG image")
    try:
        return from_png16(img)
    except TwopointError as exc:
        raise TwopointError(f"{where}: {exc}") from None


def row_minimum_columns(cost: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
    """Column of each row's minimum (integer; -1 where the row has no cost below 1, i.e. no
    centerline in view on it). ``rows`` picks image rows (default all)."""
    c = np.asarray(cost)[rows] if rows is not None else np.asarray(cost)
    cols = np.argmin(c, axis=1)
    has = np.min(c, axis=1) < 1.0
    return np.where(has, cols, -1)


def lane_shift_px(
    cost_a: np.ndarray,
    cost_b: np.ndarray,
    width_a_m: float,
    width_b_m: float,
    band_px: float = 3.0,
    floor_px: float = 0.5,
) -> float:
    """How far (px) the centerline of map ``a`` lies from that of map ``b``, across the lane.

    ``sqrt(cost) * w / 2`` is each map's distance to its own centerline, and the two distance
    fields differ by at most the lines' displacement, by exactly its across-lane part on the
    side away from both lines: the maximum of ``|d_a - d_b|`` over the pixels between
    ``floor_px`` and ``band_px`` from the nearer line (both costs under 1; nearer than
    ``floor_px`` a 16-bit label rounds the distance by up to 0.06 px). Unlike a row's minimum,
    it is defined where the lane runs along the rows. A slide along the lane does not count
    (the label is the same). 0 where neither map has a line in view. ``w`` is the track width,
    one per map.
    """
    a, b = np.asarray(cost_a, dtype=np.float64), np.asarray(cost_b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"cost maps of shapes {a.shape} and {b.shape}")
    d_a = np.sqrt(a) * (0.5 * width_a_m * PX_PER_M)
    d_b = np.sqrt(b) * (0.5 * width_b_m * PX_PER_M)
    d_near = np.minimum(d_a, d_b)
    near = (d_near >= floor_px) & (d_near <= band_px) & (a < 1.0) & (b < 1.0)
    return float(np.max(np.abs(d_a - d_b)[near])) if near.any() else 0.0
