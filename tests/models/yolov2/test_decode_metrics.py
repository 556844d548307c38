"""Decoding and NMS on a hand-made raw tensor; the paper's metrics and COCO AP on hand cases."""

from __future__ import annotations

import math

import pytest
import torch

from twopoint.models.yolov2.cfg import RegionSection
from twopoint.models.yolov2.decode import Detections, decode
from twopoint.models.yolov2.metrics import (
    coco_ap,
    coco_ground_truth,
    coco_results,
    evaluate,
    match_image,
)

# one class, two anchors (1 x 1 and 2 x 2 cells), a 2x2 grid: a 64x64 input
REGION = RegionSection(anchors=(1.0, 1.0, 2.0, 2.0), classes=1, coords=4, num=2, softmax=1)


def raw() -> torch.Tensor:
    out = torch.zeros(1, 2, 6, 2, 2)
    out[:, :, 4] = -10.0  # objectness ~0 everywhere
    # anchor 0 at row 0, col 1: centre ((1 + 0.5)/2, (0 + 0.5)/2) = (0.75, 0.25) -> (48, 16) px;
    # size exp(log 1.5)·1/2 = 0.75 -> 48 px: box (24, -8, 72, 40); objectness σ(3) = 0.9526
    out[0, 0, :5, 0, 1] = torch.tensor([0.0, 0.0, math.log(1.5), math.log(1.5), 3.0])
    # anchor 1 at the same cell, nearly the same box (size 2·exp(log 0.8)/2 = 0.8 -> 51.2 px),
    # lower score σ(2) = 0.8808: NMS removes it (IoU 48²/51.2² = 0.879)
    out[0, 1, :5, 0, 1] = torch.tensor([0.0, 0.0, math.log(0.8), math.log(0.8), 2.0])
    # anchor 0 at row 1, col 0: centre (0.25, 0.75) -> (16, 48), size 1/2 -> 32 px, score σ(-1.5)
    # = 0.182 > 0.15: kept (no overlap with the first)
    out[0, 0, :5, 1, 0] = torch.tensor([0.0, 0.0, 0.0, 0.0, -1.5])
    # anchor 1 at row 1, col 1: score σ(-2) = 0.119 < 0.15: dropped
    out[0, 1, 4, 1, 1] = -2.0
    return out.view(1, 12, 2, 2)


def test_decode_by_hand() -> None:
    (d,) = decode(raw(), REGION, conf_thresh=0.15, nms_iou=0.45, clip=False)
    assert len(d) == 2
    assert d.boxes[0].tolist() == pytest.approx([24.0, -8.0, 72.0, 40.0], abs=1e-4)
    assert float(d.scores[0]) == pytest.approx(1 / (1 + math.exp(-3)), rel=1e-6)
    assert d.boxes[1].tolist() == pytest.approx([0.0, 32.0, 32.0, 64.0], abs=1e-4)
    assert d.labels.tolist() == [0, 0]
    (d,) = decode(raw(), REGION, conf_thresh=0.15, nms_iou=0.0)  # no NMS; clipped to 64x64
    assert len(d) == 3 and d.boxes[0].tolist() == pytest.approx([24.0, 0.0, 64.0, 40.0], abs=1e-4)
    (d,) = decode(raw(), REGION, conf_thresh=0.15, image_size=(640, 128), clip=False)
    assert d.boxes[0].tolist() == pytest.approx([240.0, -16.0, 720.0, 80.0], abs=1e-3)


def _dets(boxes: list[list[float]], scores: list[float]) -> Detections:
    return Detections(
        torch.tensor(boxes).reshape(-1, 4),
        torch.tensor(scores),
        torch.zeros(len(scores), dtype=torch.long),
    )


def test_greedy_matching_and_paper_figures() -> None:
    gt0 = torch.tensor([[0.0, 0.0, 10.0, 10.0], [20.0, 20.0, 30.0, 30.0]])
    # image 0: a good detection of truth 0 (IoU 0.81), a second one on truth 0 (a FP: already
    # matched), and a weak one on truth 1 (overlap 2 x 2 = 4: IoU 4 / (100 + 100 - 4) = 0.0204)
    d0 = _dets([[0, 0, 9, 9], [1, 1, 10, 10], [28, 28, 38, 38]], [0.9, 0.8, 0.7])
    # image 1: a negative frame with one detection (a FP)
    d1 = _dets([[5, 5, 15, 15]], [0.5])
    # image 2: one truth, one detection below the confidence threshold (ignored)
    gt2 = torch.tensor([[0.0, 0.0, 10.0, 10.0]])
    d2 = _dets([[0, 0, 10, 10]], [0.1])
    m = match_image(d0.boxes, d0.scores, gt0, 0.15)
    assert m.tp == [True, False, False]
    assert m.matched_iou == pytest.approx([0.81])
    assert m.best_iou == pytest.approx([0.81, 4 / 196])
    r = evaluate([d0, d1, d2], [gt0, torch.zeros(0, 4), gt2], [(64, 64)] * 3, conf_thresh=0.15)
    assert (r.truths, r.detections, r.true_positives) == (3, 4, 1)
    assert r.recall == pytest.approx(1 / 3) and r.precision == pytest.approx(1 / 4)
    # Darknet's mean IoU: each truth's best IoU with any kept detection (0 when none)
    assert r.iou == pytest.approx((0.81 + 4 / 196 + 0.0) / 3)
    assert r.iou_matched == pytest.approx(0.81)


def test_coco_ap_perfect_and_empty() -> None:
    gts = [torch.tensor([[10.0, 10.0, 50.0, 40.0]]), torch.zeros(0, 4)]
    dets = [_dets([[10, 10, 50, 40]], [0.9]), _dets([], [])]
    gt = coco_ground_truth(gts, [(160, 128)] * 2)
    ap50, ap = coco_ap(gt, coco_results(dets))
    assert ap50 == pytest.approx(1.0) and ap == pytest.approx(1.0)
    assert coco_ap(gt, []) == (0.0, 0.0)
    # a box of IoU 0.6 counts at 0.5 but not above 0.6
    half = [_dets([[10, 10, 50, 28]], [0.9]), _dets([], [])]  # IoU 18/30 = 0.6
    ap50, ap = coco_ap(gt, coco_results(half))
    assert ap50 == pytest.approx(1.0) and 0.0 < ap < 0.5
