"""Detection metrics: the paper's mean IoU, recall and precision, and COCO AP50 / AP (pycocotools).

Definitions (boxes x0, y0, x1, y1 in pixels of the same image; detections already decoded, above
the confidence threshold, after NMS — :func:`twopoint.models.yolov2.decode.decode`):

- per image, detections are taken in decreasing score; each is matched to the not yet matched
  truth of highest IoU with it; it is a true positive when that IoU > ``iou_tp`` (0.15, the paper's),
  else a false positive (and the truth stays free). Truths left free are misses.
- ``recall`` = true positives / truths; ``precision`` = true positives / detections (over all images;
  images without the car contribute only false positives). With no truths recall is 1; with no
  detections precision is 1 if there are no truths either, else 0.
- ``iou`` (the paper's mean IoU): Darknet's ``validate_detector_recall``: for every truth, the best
  IoU with ANY detection of its image (0 when there is none), averaged over all truths.
  ``iou_matched`` is the mean IoU over the true-positive pairs instead.
- ``ap50`` and ``ap``: COCO's AP at IoU 0.5 and averaged over IoU 0.5:0.95 (``pycocotools``'
  COCOeval, bbox, all areas, 100 detections), from COCO-format ground truth and the detections.
"""

from __future__ import annotations

import contextlib
import io
import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torchvision.ops import box_iou

from .decode import CONF_THRESH, Detections

#: The paper's true-positive IoU.
IOU_TP = 0.15


@dataclass(frozen=True)
class DetectionMetrics:
    """The figures of one evaluation (see the module docstring for the definitions)."""

    iou: float
    iou_matched: float
    recall: float
    precision: float
    ap50: float
    ap: float
    images: int
    truths: int
    detections: int
    true_positives: int
    conf_thresh: float
    iou_tp: float

    def as_dict(self) -> dict[str, float | int]:
        """The fields as a plain dict (JSON, logging)."""
        return asdict(self)

    def table(self) -> str:
        """A Markdown table of the figures, with the paper's beside them."""
        paper = {"iou": 0.50, "recall": 0.97, "precision": 0.92}
        lines = ["| figure | ours | paper |", "|---|---|---|"]
        for k in ("iou", "recall", "precision", "iou_matched", "ap50", "ap"):
            ref = f"{paper[k]:.2f}" if k in paper else ""
            lines.append(f"| {k} | {getattr(self, k):.3f} | {ref} |")
        lines.append(
            f"\n{self.images} frames, {self.truths} cars, {self.detections} detections "
            f"({self.true_positives} true) at confidence > {self.conf_thresh}, TP IoU > {self.iou_tp}"
        )
        return "\n".join(lines)


@dataclass(frozen=True)
class ImageMatch:
    """One image's matching: ``tp`` per detection (in the order given), the IoU of each true
    positive, and each truth's best IoU with any detection."""

    tp: list[bool]
    matched_iou: list[float]
    best_iou: list[float]


def match_image(
    det_boxes: torch.Tensor,
    det_scores: torch.Tensor,
    gt_boxes: torch.Tensor,
    iou_tp: float = IOU_TP,
) -> ImageMatch:
    """Greedy matching of one image's detections (n, 4) with scores (n,) to truths (m, 4)."""
    n, m = len(det_boxes), len(gt_boxes)
    if n == 0 or m == 0:
        return ImageMatch([False] * n, [], [0.0] * m)
    ious = box_iou(det_boxes.float(), gt_boxes.float())  # (n, m)
    best = ious.max(dim=0).values.tolist()
    free = torch.ones(m, dtype=torch.bool)
    tp = [False] * n
    matched: list[float] = []
    for d in torch.argsort(det_scores, descending=True, stable=True).tolist():
        cand = torch.where(free, ious[d], torch.full_like(ious[d], -1.0))
        g = int(cand.argmax())
        if free[g] and float(cand[g]) > iou_tp:
            free[g] = False
            tp[d] = True
            matched.append(float(cand[g]))
    return ImageMatch(tp, matched, best)


def coco_ground_truth(
    gt_boxes: list[torch.Tensor], sizes: list[tuple[int, int]], category_id: int = 1
) -> dict[str, Any]:
    """A COCO ground-truth dict from per-image truths (x0, y0, x1, y1 pixels) and (width, height);
    image ids are 1..N in list order."""
    images, anns = [], []
    for i, (boxes, (w, h)) in enumerate(zip(gt_boxes, sizes, strict=True), start=1):
        images.append({"id": i, "width": int(w), "height": int(h), "file_name": f"{i}.jpg"})
        for b in boxes.tolist():
            bw, bh = b[2] - b[0], b[3] - b[1]
            anns.append(
                {
                    "id": len(anns) + 1,
                    "image_id": i,
                    "category_id": category_id,
                    "bbox": [b[0], b[1], bw, bh],
                    "area": bw * bh,
                    "iscrowd": 0,
                }
            )
    return {
        "images": images,
        "annotations": anns,
        "categories": [{"id": category_id, "name": "autorally"}],
    }


def coco_results(dets: list[Detections], category_id: int = 1) -> list[dict[str, Any]]:
    """COCO detection results for image ids 1..N (list order), all with ``category_id``."""
    out = []
    for i, d in enumerate(dets, start=1):
        for b, s in zip(d.boxes.tolist(), d.scores.tolist(), strict=True):
            out.append(
                {
                    "image_id": i,
                    "category_id": category_id,
                    "bbox": [b[0], b[1], b[2] - b[0], b[3] - b[1]],
                    "score": float(s),
                }
            )
    return out


def coco_ap(gt: dict[str, Any], results: list[dict[str, Any]]) -> tuple[float, float]:
    """(AP50, AP@[.5:.95]) from pycocotools' COCOeval; NaN without truths, 0 without detections."""
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    if not gt["annotations"]:
        return math.nan, math.nan
    if not results:
        return 0.0, 0.0
    with contextlib.redirect_stdout(io.StringIO()):
        coco = COCO()
        coco.dataset = {k: list(v) for k, v in gt.items()}
        coco.createIndex()
        dt = coco.loadRes(results)
        ev = COCOeval(coco, dt, "bbox")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    ap, ap50 = float(ev.stats[0]), float(ev.stats[1])
    return (ap50 if ap50 >= 0 else math.nan), (ap if ap >= 0 else math.nan)


def evaluate(
    dets: list[Detections],
    gt_boxes: list[torch.Tensor],
    sizes: list[tuple[int, int]] | None = None,
    conf_thresh: float = CONF_THRESH,
    iou_tp: float = IOU_TP,
) -> DetectionMetrics:
    """All the figures for per-image detections and truths (x0, y0, x1, y1 pixels). Detections
    below ``conf_thresh`` are dropped first; ``sizes`` (width, height) go into the COCO images."""
    if len(dets) != len(gt_boxes):
        raise ValueError(f"{len(dets)} detection lists for {len(gt_boxes)} images")
    kept = []
    for d in dets:
        sel = d.scores > conf_thresh
        kept.append(Detections(d.boxes[sel], d.scores[sel], d.labels[sel]))
    tps = n_det = n_gt = 0
    matched: list[float] = []
    best: list[float] = []
    for d, g in zip(kept, gt_boxes, strict=True):
        m = match_image(d.boxes, d.scores, g, iou_tp)
        tps += sum(m.tp)
        n_det += len(d)
        n_gt += len(g)
        matched += m.matched_iou
        best += m.best_iou
    if sizes is None:
        sizes = [(1, 1)] * len(dets)
    ap50, ap = coco_ap(coco_ground_truth(gt_boxes, sizes), coco_results(kept))
    return DetectionMetrics(
        iou=float(np.mean(best)) if best else math.nan,
        iou_matched=float(np.mean(matched)) if matched else 0.0,
        recall=tps / n_gt if n_gt else 1.0,
        precision=tps / n_det if n_det else (1.0 if n_gt == 0 else 0.0),
        ap50=ap50,
        ap=ap,
        images=len(dets),
        truths=n_gt,
        detections=n_det,
        true_positives=tps,
        conf_thresh=conf_thresh,
        iou_tp=iou_tp,
    )


__all__ = [
    "IOU_TP",
    "DetectionMetrics",
    "ImageMatch",
    "coco_ap",
    "coco_ground_truth",
    "coco_results",
    "evaluate",
    "match_image",
]
