"""Compare two labellings of the same run (e.g. from estimated and from ground-truth poses, or
two calibrations): cost-map row minima, the lane's shift across itself, and boxes, frame by frame
(matched by stamp)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twopoint.autolabel.costmap import ROWS, decode_png16, lane_shift_px, row_minimum_columns
from twopoint.autolabel.dataset import BOXES, MANIFEST
from twopoint.errors import TwopointError


@dataclass
class CompareConfig:
    """``twopoint autolabel compare a=<run dir> b=<run dir>``."""

    a: str = "???"
    b: str = "???"
    rows_up: int = 60  # compare the rows 0..rows_up counted from the bottom
    tolerance_px: int = 1  # a frame agrees when every compared row minimum is within this
    shift_band_px: float = 3.0  # the lane shift is measured on pixels this near either line
    border_px: float = 2.0  # a box within this of the image edge counts as at the border
    out: str = ""  # optional JSON of the figures


def _load(run: Path) -> tuple[dict[int, dict[str, Any]], dict[int, list[float]]]:
    if not (run / MANIFEST).is_file():
        raise TwopointError(f"{run}: not a finished autolabel run (no {MANIFEST})")
    coco = json.loads((run / BOXES).read_text())
    images = {im["stamp_ns"]: im for im in coco["images"]}
    by_id = {im["id"]: im["stamp_ns"] for im in coco["images"]}
    boxes: dict[int, list[float]] = {}
    for a in coco["annotations"]:
        boxes[by_id[a["image_id"]]] = a["bbox"]
    return images, boxes


def _width_m(run: Path) -> float:
    """The track width (m) the run's cost maps were made with (its manifest)."""
    man = json.loads((run / MANIFEST).read_text())
    w = (man.get("centerline") or {}).get("width_m")
    if not isinstance(w, (int, float)) or w <= 0:
        raise TwopointError(f"{run / MANIFEST}: no centerline.width_m")
    return float(w)


def _at_border(box: list[float], width: int, height: int, margin: float) -> bool:
    x, y, w, h = box
    return x <= margin or y <= margin or x + w >= width - margin or y + h >= height - margin


def compare_runs(cfg: CompareConfig) -> dict[str, Any]:
    """Figures of agreement between run directories ``a`` and ``b``."""
    import torch
    from torchvision.ops import box_iou

    ra, rb = Path(cfg.a), Path(cfg.b)
    for key, run in (("a", ra), ("b", rb)):  # both, before either is loaded
        if not (run / MANIFEST).is_file():
            raise TwopointError(f"{key}={run}: not a finished autolabel run (no {MANIFEST})")
    if cfg.out:
        from twopoint.outputs import check_parent_writable

        check_parent_writable(Path(cfg.out))
        if Path(cfg.out).is_dir():
            raise TwopointError(f"out={cfg.out}: is a directory; name the JSON file")
    ia, ba = _load(ra)
    ib, bb = _load(rb)
    wa, wb = _width_m(ra), _width_m(rb)
    stamps = sorted(set(ia) & set(ib))
    if not stamps:
        raise TwopointError(f"{ra} and {rb} share no labelled frame")
    rows = np.arange(ROWS - 1, ROWS - 2 - cfg.rows_up, -1)  # bottom row first
    agree = 0
    diffs: list[np.ndarray] = []
    shifts: list[float] = []
    presence_mismatch_rows = 0
    for t in stamps:
        ca = decode_png16((ra / "costmaps" / f"{t}.png").read_bytes(), f"{ra}/costmaps/{t}.png")
        cb = decode_png16((rb / "costmaps" / f"{t}.png").read_bytes(), f"{rb}/costmaps/{t}.png")
        ma, mb = row_minimum_columns(ca, rows), row_minimum_columns(cb, rows)
        both = (ma >= 0) & (mb >= 0)
        d = np.abs(ma[both] - mb[both])
        diffs.append(d)
        shifts.append(lane_shift_px(ca[rows], cb[rows], wa, wb, cfg.shift_band_px))
        one = int(np.sum((ma >= 0) != (mb >= 0)))
        presence_mismatch_rows += one
        agree += bool(np.all(d <= cfg.tolerance_px) and one == 0)
    d_all = np.concatenate(diffs) if diffs else np.zeros(0)
    sh = np.asarray(shifts)
    res: dict[str, Any] = {
        "frames_compared": len(stamps),
        "costmap": {
            "rows_up": cfg.rows_up,
            "tolerance_px": cfg.tolerance_px,
            "frames_within_tolerance": agree,
            "fraction_within_tolerance": agree / len(stamps),
            "row_min_col_diff_mean_px": float(d_all.mean()) if d_all.size else 0.0,
            "row_min_col_diff_max_px": int(d_all.max()) if d_all.size else 0,
            "rows_with_minimum_in_one_only": presence_mismatch_rows,
            "lane_shift_band_px": cfg.shift_band_px,
            "lane_shift_fraction_within_tolerance": float(np.mean(sh <= cfg.tolerance_px)),
            "lane_shift_px": {
                "median": float(np.median(sh)),
                "p99": float(np.quantile(sh, 0.99)),
                "max": float(sh.max()),
            },
        },
    }
    both_boxes = [t for t in stamps if t in ba and t in bb]
    only = [t for t in stamps if (t in ba) != (t in bb)]
    only_inside = [
        t
        for t in only
        if not _at_border(ba.get(t) or bb[t], ia[t]["width"], ia[t]["height"], cfg.border_px)
    ]
    if ba or bb:
        if both_boxes:
            xyxy = lambda b: [b[0], b[1], b[0] + b[2], b[1] + b[3]]  # noqa: E731
            A = torch.tensor([xyxy(ba[t]) for t in both_boxes], dtype=torch.float64)
            B = torch.tensor([xyxy(bb[t]) for t in both_boxes], dtype=torch.float64)
            ious = torch.diagonal(box_iou(A, B)).numpy()
        else:
            ious = np.zeros(0)
        res["boxes"] = {
            "frames_with_both": len(both_boxes),
            "mean_iou": float(ious.mean()) if ious.size else None,
            "min_iou": float(ious.min()) if ious.size else None,
            "frames_with_one_only": len(only),
            "frames_with_one_only_away_from_border": len(only_inside),
        }
    return res


def table(res: dict[str, Any]) -> str:
    """The figures as a few aligned lines."""
    c = res["costmap"]
    lines = [
        f"frames compared                      {res['frames_compared']}",
        f"cost map: row minima within {c['tolerance_px']} px on rows 0-{c['rows_up']} "
        f"{100 * c['fraction_within_tolerance']:.2f}% of frames "
        f"(mean {c['row_min_col_diff_mean_px']:.3f} px, max {c['row_min_col_diff_max_px']} px)",
        f"cost map: lane shift across the lane within {c['tolerance_px']} px "
        f"{100 * c['lane_shift_fraction_within_tolerance']:.2f}% of frames "
        f"(median {c['lane_shift_px']['median']:.3f} px, p99 {c['lane_shift_px']['p99']:.3f}, "
        f"max {c['lane_shift_px']['max']:.3f})",
    ]
    if "boxes" in res:
        b = res["boxes"]
        iou = "n/a" if b["mean_iou"] is None else f"{b['mean_iou']:.4f} (min {b['min_iou']:.4f})"
        lines.append(f"boxes: mean IoU {iou} over {b['frames_with_both']} frames")
        lines.append(
            f"boxes in one labelling only: {b['frames_with_one_only']} "
            f"({b['frames_with_one_only_away_from_border']} away from the border)"
        )
    return "\n".join(lines)
