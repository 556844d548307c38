"""The region loss's terms on a 1-truth example, against numbers worked out by hand below.

Grid 2x2 (W = H = 2), two anchors (1, 1) and (2, 2) cells (0.5 and 1.0 of the image), two classes,
Darknet's VOC scales (object 5, no-object 1, class 1, coord 1), thresh 0.6, rescore, bias_match.
One truth: centre (0.3, 0.6), size 0.4 x 0.5, class 1.

- its cell: column int(0.3·2) = 0, row int(0.6·2) = 1;
- anchor shape IoUs (centred): anchor 0 (0.5 x 0.5): inter 0.4·0.5 = 0.2, union 0.2 + 0.25 − 0.2
  = 0.25, IoU 0.8; anchor 1 (1 x 1): 0.2 / 1.0 = 0.2; so anchor 0.
- raw outputs are 0 except: at (anchor 0, row 1, col 0) tx 0.4, ty −0.2, tw 0.1, th −0.3, to 1.0,
  class logits (0.5, −0.5); at (anchor 1, row 1, col 0) a box exactly on the truth:
  tx = logit(0.6), ty = logit(0.2), tw = log(0.4), th = log(0.5) (IoU 1 > thresh: no no-object term).
"""

from __future__ import annotations

import math

import pytest
import torch

from twopoint.models.yolov2.cfg import RegionSection
from twopoint.models.yolov2.loss import RegionLoss


def sig(v: float) -> float:
    return 1.0 / (1.0 + math.exp(-v))


def logit(p: float) -> float:
    return math.log(p / (1.0 - p))


def iou_xywh(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    ix = max(0.0, min(a[0] + a[2] / 2, b[0] + b[2] / 2) - max(a[0] - a[2] / 2, b[0] - b[2] / 2))
    iy = max(0.0, min(a[1] + a[3] / 2, b[1] + b[3] / 2) - max(a[1] - a[3] / 2, b[1] - b[3] / 2))
    return ix * iy / (a[2] * a[3] + b[2] * b[3] - ix * iy)


REGION = RegionSection(
    anchors=(1.0, 1.0, 2.0, 2.0),
    classes=2,
    coords=4,
    num=2,
    softmax=1,
    rescore=1,
    object_scale=5.0,
    noobject_scale=1.0,
    class_scale=1.0,
    coord_scale=1.0,
    thresh=0.6,
    bias_match=1,
)
TRUTH = (0.3, 0.6, 0.4, 0.5)


def raw_output(classes: int = 2) -> torch.Tensor:
    k = 5 + classes
    out = torch.zeros(1, 2, k, 2, 2)
    out[0, 0, :5, 1, 0] = torch.tensor([0.4, -0.2, 0.1, -0.3, 1.0])
    if classes == 2:
        out[0, 0, 5:, 1, 0] = torch.tensor([0.5, -0.5])
    out[0, 1, :4, 1, 0] = torch.tensor([logit(0.6), logit(0.2), math.log(0.4), math.log(0.5)])
    return out.view(1, 2 * k, 2, 2).requires_grad_(True)


def test_terms_by_hand() -> None:
    out = raw_output()
    r = RegionLoss(REGION)(out, [torch.tensor([TRUTH])], [torch.tensor([1])], seen=4)

    # the assigned prediction (anchor 0 at row 1, col 0)
    pred = ((0 + sig(0.4)) / 2, (1 + sig(-0.2)) / 2, math.exp(0.1) * 1 / 2, math.exp(-0.3) * 1 / 2)
    iou = iou_xywh(pred, TRUTH)
    # by hand: pred = (0.29934, 0.72508, 0.55259, 0.37041), x 0.02305..0.57564, y 0.53987..0.91028;
    # truth x 0.1..0.5, y 0.35..0.85; intersection 0.4 x 0.31013 = 0.124052;
    # union 0.204684 + 0.2 - 0.124052 = 0.280632; IoU 0.4420
    assert iou == pytest.approx(0.4420, abs=1e-4)

    scale = 1.0 * (2 - 0.4 * 0.5)  # 1.8
    tx, ty = 0.3 * 2 - 0, 0.6 * 2 - 1  # 0.6, 0.2
    tw, th = math.log(0.4 * 2 / 1), math.log(0.5 * 2 / 1)  # log 0.8, 0
    coord = (
        0.5
        * scale
        * ((tx - sig(0.4)) ** 2 + (ty - sig(-0.2)) ** 2 + (tw - 0.1) ** 2 + (th + 0.3) ** 2)
    )
    obj = 0.5 * 5.0 * (iou - sig(1.0)) ** 2
    # no-object: 8 predictions, minus the assigned one, minus anchor 1 at (1, 0) (IoU 1 > 0.6);
    # the other six all have raw 0 (objectness 0.5) and IoU <= 0.2 with the truth
    noobj = 6 * 0.5 * 1.0 * 0.5**2
    # prior (seen < 12800): the seven unassigned; the six all-zero ones contribute 0
    prior = (
        0.5 * 0.01 * ((0.5 - 0.6) ** 2 + (0.5 - 0.2) ** 2 + math.log(0.4) ** 2 + math.log(0.5) ** 2)
    )
    cls = -math.log(math.exp(-0.5) / (math.exp(0.5) + math.exp(-0.5)))  # class 1's softmax

    assert r.coord.item() == pytest.approx(coord, rel=1e-5)
    assert r.obj.item() == pytest.approx(obj, rel=1e-5)
    assert r.noobj.item() == pytest.approx(noobj, rel=1e-6)
    assert r.prior.item() == pytest.approx(prior, rel=1e-5)
    assert r.cls.item() == pytest.approx(cls, rel=1e-5)
    assert r.total.item() == pytest.approx(coord + obj + noobj + prior + cls, rel=1e-5)
    assert r.avg_iou == pytest.approx(iou, rel=1e-5)
    assert r.recall == 0.0 and r.count == 1  # Darknet's recall counts IoU > 0.5
    assert r.avg_obj == pytest.approx(sig(1.0), rel=1e-6)
    p1 = math.exp(-0.5) / (math.exp(0.5) + math.exp(-0.5))
    assert r.avg_cat == pytest.approx(p1, rel=1e-5)
    # Darknet's printed cost: sum of squared deltas (scales squared)
    sq = (tx - sig(0.4)) ** 2 + (ty - sig(-0.2)) ** 2 + (tw - 0.1) ** 2 + (th + 0.3) ** 2
    cost = (
        scale**2 * sq
        + 0.01**2 * (prior / (0.5 * 0.01))
        + 6 * 0.5**2
        + 25 * (iou - sig(1.0)) ** 2
        + (0 - (1 - p1)) ** 2
        + (1 - p1) ** 2
    )
    assert r.darknet_cost == pytest.approx(cost, rel=1e-5)

    # the gradient is minus Darknet's delta, through the logistic for x, y, objectness
    r.total.backward()
    g = out.grad.view(1, 2, 7, 2, 2)
    assert float(g[0, 0, 2, 1, 0]) == pytest.approx(-scale * (tw - 0.1), rel=1e-5)
    dx = scale * (tx - sig(0.4)) * sig(0.4) * (1 - sig(0.4))
    assert float(g[0, 0, 0, 1, 0]) == pytest.approx(-dx, rel=1e-4)
    assert float(g[0, 0, 6, 1, 0]) == pytest.approx(-(1 - p1), rel=1e-5)


def test_after_12800_images_no_prior_and_one_class_constant() -> None:
    region = RegionSection(**{**REGION.__dict__, "classes": 1, "extra": ()})
    out = raw_output(classes=1)
    r = RegionLoss(region)(out, [torch.tensor([TRUTH])], seen=12_800)
    assert r.prior.item() == 0.0
    assert r.cls.item() == 0.0
    assert r.noobj.item() == pytest.approx(6 * 0.5 * 0.25)


def test_thresh_and_no_truth() -> None:
    """With thresh 0.1 only the three free predictions of IoU <= 0.1 keep a no-object term
    (anchor 0 at (0, 1) and (1, 1): IoU 0; anchor 1 at (0, 1): 0.1/1.1 = 0.0909; the others have
    0.06/0.39 = 0.154, 0.16/1.04 = 0.154, 0.125/1.075 = 0.116, and 1); an image without truths
    gets only no-object terms (and priors)."""
    region = RegionSection(**{**REGION.__dict__, "thresh": 0.1, "extra": ()})
    r = RegionLoss(region)(raw_output(), [torch.tensor([TRUTH])], [torch.tensor([1])], seen=20_000)
    assert r.noobj.item() == pytest.approx(3 * 0.5 * 0.25, rel=1e-6)
    r = RegionLoss(REGION)(raw_output(), [torch.zeros(0, 4)], seen=20_000)
    assert r.coord.item() == r.obj.item() == r.cls.item() == 0.0
    noobj = 6 * 0.125 + 0.5 * sig(1.0) ** 2 + 0.125
    assert r.noobj.item() == pytest.approx(noobj, rel=1e-6) and r.count == 0


def test_two_truths_same_anchor_last_wins() -> None:
    """Darknet overwrites: a second truth on the same cell and anchor replaces the first."""
    t2 = (0.35, 0.65, 0.45, 0.5)
    loss = RegionLoss(REGION)
    both = loss(raw_output(), [torch.tensor([TRUTH, t2])], [torch.tensor([1, 1])], seen=20_000)
    last = loss(raw_output(), [torch.tensor([t2])], [torch.tensor([1])], seen=20_000)
    assert both.coord.item() == pytest.approx(last.coord.item(), rel=1e-6)
    assert both.count == 2
