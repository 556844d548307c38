"""``twopoint autolabel preview``: frames beside their cost maps, with the box and the near and far
points drawn, as one PNG (or JPEG): what a researcher looks at before training on a run."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from twopoint.atomic import write_bytes
from twopoint.autolabel.config import PreviewConfig
from twopoint.autolabel.costmap import COLS, ROWS, decode_png16
from twopoint.autolabel.dataset import BOXES, MANIFEST
from twopoint.control.features import CostMapFeatureConfig
from twopoint.errors import TwopointError

_ROWS = CostMapFeatureConfig()  # the rows the car-side controller reads (15 and 45 from the bottom)
NEAR_ROWS_UP, FAR_ROWS_UP = _ROWS.near_row, _ROWS.far_row
SCALE = 2  # cost maps drawn at 2x (320 x 256)
_FORMATS = {".png": ".png", ".jpg": ".jpg", ".jpeg": ".jpg"}  # out's suffix -> the encoder's


def _pick(images: list[dict[str, Any]], boxed: set[int], n: int) -> list[dict[str, Any]]:
    """``n`` images evenly spaced over the run; in a following run half of them with a box."""

    def spaced(items: list[dict[str, Any]], k: int) -> list[dict[str, Any]]:
        if k <= 0 or not items:
            return []
        idx = np.linspace(0, len(items) - 1, min(k, len(items))).round().astype(int)
        return [items[i] for i in sorted(set(idx.tolist()))]

    with_box = [im for im in images if im["id"] in boxed]
    without = [im for im in images if im["id"] not in boxed]
    chosen = spaced(with_box, n // 2 if without else n) + spaced(without, n - n // 2)
    if len(chosen) < n:  # one kind ran short: fill with the others, still spread out
        ids = {im["id"] for im in chosen}
        chosen += spaced([im for im in images if im["id"] not in ids], n - len(chosen))
    return sorted(chosen, key=lambda im: im["stamp_ns"])


def _cost_panel(cost: np.ndarray) -> np.ndarray:
    """The cost map in colour at SCALE, near and far rows marked with their minima."""
    grey = np.rint(255 * (1.0 - cost)).astype(np.uint8)
    img = cv2.applyColorMap(grey, cv2.COLORMAP_VIRIDIS)
    img = cv2.resize(img, (COLS * SCALE, ROWS * SCALE), interpolation=cv2.INTER_NEAREST)
    for rows_up, colour in ((NEAR_ROWS_UP, (0, 0, 255)), (FAR_ROWS_UP, (255, 0, 255))):
        r = ROWS - 1 - rows_up
        y = int((r + 0.5) * SCALE)
        cv2.line(img, (0, y), (COLS * SCALE - 1, y), colour, 1)
        if cost[r].min() < 1.0:
            c = int(np.argmin(cost[r]))
            cv2.circle(img, (int((c + 0.5) * SCALE), y), 5, colour, 2)
    cv2.drawMarker(
        img, (COLS * SCALE // 2, ROWS * SCALE - 2), (255, 255, 255), cv2.MARKER_TRIANGLE_UP, 10, 2
    )
    return img


def _frame_panel(path: Path, boxes: list[list[float]], height: int) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise TwopointError(f"{path}: cannot read the frame")
    s = height / img.shape[0]
    img = cv2.resize(img, (round(img.shape[1] * s), height), interpolation=cv2.INTER_AREA)
    for x, y, w, h in boxes:
        p0 = (round(x * s), round(y * s))
        p1 = (round((x + w) * s), round((y + h) * s))
        cv2.rectangle(img, p0, p1, (0, 255, 255), 2)
    return img


def contact_sheet(cfg: PreviewConfig) -> Path:
    """Write the contact sheet of the run directory ``cfg.dir`` (PNG, or JPEG for a ``.jpg`` /
    ``.jpeg`` out); its path."""
    run = Path(cfg.dir)
    out = Path(cfg.out)
    if out.suffix.lower() not in _FORMATS:
        raise TwopointError(f"out={out}: a contact sheet is a .png, .jpg or .jpeg file")
    if not (run / MANIFEST).is_file():
        raise TwopointError(f"{run}: not a finished autolabel run (no {MANIFEST})")
    if cfg.frames < 1 or cfg.columns < 1:
        raise TwopointError("frames= and columns= must be at least 1")
    coco = json.loads((run / BOXES).read_text())
    by_image: dict[int, list[list[float]]] = {}
    for a in coco["annotations"]:
        by_image.setdefault(a["image_id"], []).append(a["bbox"])
    picked = _pick(coco["images"], set(by_image), cfg.frames)
    if not picked:
        raise TwopointError(f"{run}: no labelled frames")
    cells = []
    t0 = coco["images"][0]["stamp_ns"]
    for im in picked:
        name = Path(im["file_name"]).stem
        cost = decode_png16(
            (run / "costmaps" / f"{name}.png").read_bytes(), f"{run}/costmaps/{name}.png"
        )
        left = _frame_panel(run / im["file_name"], by_image.get(im["id"], []), ROWS * SCALE)
        cell = np.hstack([left, _cost_panel(cost)])
        cv2.putText(
            cell,
            f"t = {(im['stamp_ns'] - t0) / 1e9:.2f} s",
            (6, 18),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.5,
            (255, 255, 255),
            1,
        )
        cells.append(np.pad(cell, ((3, 3), (3, 3), (0, 0))))
    w = max(c.shape[1] for c in cells)
    cells = [np.pad(c, ((0, 0), (0, w - c.shape[1]), (0, 0))) for c in cells]
    while len(cells) % cfg.columns:
        cells.append(np.zeros_like(cells[0]))
    rows = [np.hstack(cells[i : i + cfg.columns]) for i in range(0, len(cells), cfg.columns)]
    ok, buf = cv2.imencode(_FORMATS[out.suffix.lower()], np.vstack(rows))
    if not ok:
        raise TwopointError("PNG encoding of the contact sheet failed")
    write_bytes(out, buf.tobytes())
    return out
