"""Near and far points of a lane cost map, batched, for the training metrics.

Geometry (docs/lanecost.md): a cost map is 128 rows x 160 columns, 15 px = 1 m, row ``r = 0`` at
the top, the bottom edge's centre at base_link on the ground plane, heading frame. Pixel
``(r, c)`` has its centre at

    x_forward = (127 - r + 0.5) / 15 m,     y_left = (79.5 - c) / 15 m.

The near point is the minimum of the row ``rows_up = 15`` rows above the bottom row, the far point
of ``rows_up = 45`` (the rows of ``twopoint.control.features.CostMapFeatureConfig``): image row
``r = 127 - rows_up`` (112 and 82), whose centres lie at x_forward = (rows_up + 0.5)/15 m
(1.03 m and 3.03 m). The column of the minimum is sub-pixel: the vertex of the parabola through
the argmin and its two neighbours (the argmin itself at the edge or where the parabola does not
open upwards). The angle is ``theta = atan2(y_left, x_forward)`` at that column, left positive.

Unlike the controller's ``costmap_row_minimum`` (one row, refuses an unclear minimum), these
functions always return a column, so a bad prediction counts as a large error rather than being
skipped; they take a batch of maps, as torch tensors or numpy arrays.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from twopoint.control.features import CostMapFeatureConfig

PX_PER_M = 15.0
_ROWS = CostMapFeatureConfig()
NEAR_ROWS_UP: int = _ROWS.near_row  # 15
FAR_ROWS_UP: int = _ROWS.far_row  # 45


def image_row(rows_up: int, height: int = 128) -> int:
    """Image row index (0 at the top) of the row ``rows_up`` above the bottom row."""
    return height - 1 - rows_up


def pixel_forward_m(r: float, height: int = 128) -> float:
    """x_forward (m) of the centre of image row ``r``."""
    return (height - 1 - r + 0.5) / PX_PER_M


def pixel_left_m(c: torch.Tensor | float, width: int = 160) -> torch.Tensor | float:
    """y_left (m) of the (sub-pixel) column ``c``."""
    return ((width - 1) / 2.0 - c) / PX_PER_M


def _row(cost: torch.Tensor | np.ndarray, rows_up: int) -> tuple[torch.Tensor, bool]:
    """Row ``rows_up`` (from the bottom) of each map as (B, W) float, and whether one (H, W) map
    was given; ``cost`` is (B, H, W), (B, 1, H, W) or (H, W)."""
    t = torch.as_tensor(cost).detach().float()
    single = t.ndim == 2
    if t.ndim == 4:
        t = t[:, 0]
    if single:
        t = t[None]
    return t[:, image_row(rows_up, t.shape[-2])], single


def row_minimum(cost: torch.Tensor | np.ndarray, rows_up: int) -> torch.Tensor:
    """Sub-pixel column of the minimum of row ``rows_up`` (from the bottom) of each map.

    ``cost``: (B, H, W), (B, 1, H, W) or (H, W). Returns (B,) float columns (a 0-d tensor for one
    map), 0 = the leftmost pixel centre.
    """
    row, single = _row(cost, rows_up)
    w = row.shape[-1]
    j = row.argmin(dim=1)
    jc = j.clamp(1, w - 2)
    a = row.gather(1, (jc - 1)[:, None])[:, 0]
    b = row.gather(1, jc[:, None])[:, 0]
    c = row.gather(1, (jc + 1)[:, None])[:, 0]
    curv = a - 2.0 * b + c
    ok = (j == jc) & (curv > 0)
    offset = torch.where(ok, 0.5 * (a - c) / torch.where(ok, curv, torch.ones_like(curv)), 0.0)
    col = j.float() + offset.clamp(-0.5, 0.5)
    return col[0] if single else col


def row_trough_centre(
    cost: torch.Tensor | np.ndarray, rows_up: int, band: float = 0.1
) -> torch.Tensor:
    """Column of the centre of the trough of row ``rows_up``: the mean column weighted by
    ``max(min(row) + band - cost, 0)`` (the pixels within ``band`` cost units of the minimum).

    A diagnostic beside :func:`row_minimum`: the same column for a clean quadratic bowl (which is
    symmetric), but stable where a prediction's trough is flat (the argmin of a plateau lands on
    either end). Shapes as :func:`row_minimum`.
    """
    row, single = _row(cost, rows_up)
    w = row.shape[-1]
    weight = (row.min(dim=1, keepdim=True).values + band - row).clamp(min=0.0)
    cols = torch.arange(w, dtype=row.dtype, device=row.device)
    col = (weight * cols).sum(dim=1) / weight.sum(dim=1)
    return col[0] if single else col


def theta_rad(col: torch.Tensor, rows_up: int, height: int = 128, width: int = 160) -> torch.Tensor:
    """Angle (rad, left positive) from base_link's heading to column ``col`` of row ``rows_up``."""
    x = pixel_forward_m(image_row(rows_up, height), height)
    return torch.atan2(torch.as_tensor(pixel_left_m(col, width)), torch.tensor(x))


def points(cost: torch.Tensor | np.ndarray) -> dict[str, torch.Tensor]:
    """Near and far columns (px) and angles (rad) of a batch of maps: keys ``near_col``,
    ``far_col``, ``theta_near``, ``theta_far``, each (B,)."""
    t = torch.as_tensor(cost)
    h, w = t.shape[-2:]
    near = row_minimum(t, NEAR_ROWS_UP)
    far = row_minimum(t, FAR_ROWS_UP)
    return {
        "near_col": near,
        "far_col": far,
        "theta_near": theta_rad(near, NEAR_ROWS_UP, h, w),
        "theta_far": theta_rad(far, FAR_ROWS_UP, h, w),
    }


def point_errors(pred: torch.Tensor, label: torch.Tensor) -> dict[str, torch.Tensor]:
    """Per-map absolute errors of the prediction's points against the label's: ``near_col_px``,
    ``far_col_px`` (pixels) and ``theta_near_deg``, ``theta_far_deg`` (degrees), each (B,), from the
    row minima; ``theta_near_trough_deg``, ``theta_far_trough_deg`` from the trough centres
    (:func:`row_trough_centre`, a diagnostic)."""
    p, q = points(pred), points(label)
    h, w = torch.as_tensor(pred).shape[-2:]
    deg = 180.0 / math.pi
    out = {
        "near_col_px": (p["near_col"] - q["near_col"]).abs(),
        "far_col_px": (p["far_col"] - q["far_col"]).abs(),
        "theta_near_deg": (p["theta_near"] - q["theta_near"]).abs() * deg,
        "theta_far_deg": (p["theta_far"] - q["theta_far"]).abs() * deg,
    }
    for name, rows_up in (("near", NEAR_ROWS_UP), ("far", FAR_ROWS_UP)):
        tp = theta_rad(row_trough_centre(pred, rows_up), rows_up, h, w)
        tq = theta_rad(row_trough_centre(label, rows_up), rows_up, h, w)
        out[f"theta_{name}_trough_deg"] = (tp - tq).abs() * deg
    return out
