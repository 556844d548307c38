"""A PNG of detections against the labels: a grid of frames, truths green, detections red with
their score (boxes in frame pixels, as :func:`twopoint.models.yolov2.module.evaluate_loader` gives)."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import torch

from twopoint.atomic import atomic_path
from twopoint.errors import TwopointError

from .decode import Detections


def detections_png(
    rows: list[tuple[str, Detections, torch.Tensor]],
    out: str | os.PathLike[str],
    max_frames: int = 12,
    columns: int = 4,
    tile_width: int = 320,
) -> Path:
    """Draw up to ``max_frames`` of (frame path, detections, truths (n, 4) x0, y0, x1, y1 px),
    frames with a truth or a detection first, as a grid of ``tile_width``-px tiles; write ``out``."""
    if not rows:
        raise TwopointError("detections_png: no frames to draw")
    busy = [r for r in rows if len(r[1]) or len(r[2])]
    pick = (busy + [r for r in rows if r not in busy])[:max_frames]
    tiles = []
    for path, dets, truths in pick:
        img = cv2.imread(path, cv2.IMREAD_COLOR)
        if img is None:
            raise TwopointError(f"{path}: cannot read the frame")
        s = tile_width / img.shape[1]
        img = cv2.resize(img, (tile_width, round(img.shape[0] * s)), interpolation=cv2.INTER_AREA)
        for b in truths.tolist():
            p = [round(v * s) for v in b]
            cv2.rectangle(img, (p[0], p[1]), (p[2], p[3]), (0, 200, 0), 2)
        for b, sc in zip(dets.boxes.tolist(), dets.scores.tolist(), strict=True):
            p = [round(v * s) for v in b]
            cv2.rectangle(img, (p[0], p[1]), (p[2], p[3]), (0, 0, 230), 1)
            cv2.putText(
                img,
                f"{sc:.2f}",
                (p[0], max(10, p[1] - 3)),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.4,
                (0, 0, 230),
                1,
                cv2.LINE_AA,
            )
        tiles.append(img)
    h = max(t.shape[0] for t in tiles)
    tiles = [np.pad(t, ((0, h - t.shape[0]), (0, 0), (0, 0))) for t in tiles]
    while len(tiles) % columns and len(tiles) > columns:
        tiles.append(np.zeros_like(tiles[0]))
    cols = min(columns, len(tiles))
    grid = np.vstack([np.hstack(tiles[i : i + cols]) for i in range(0, len(tiles), cols)])
    target = Path(out)
    with atomic_path(target) as tmp:
        ok, buf = cv2.imencode(".png", grid)
        if not ok:
            raise TwopointError(f"{target}: PNG encoding failed")
        tmp.write_bytes(buf.tobytes())
    return target


__all__ = ["detections_png"]
