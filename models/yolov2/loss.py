"""The YOLOv2 region loss, as Darknet's ``forward_region_layer`` (``src/region_layer.c``) computes it.

Notation: the raw head output is viewed as (B, A, 5 + C, H, W) (A anchors, C classes, an H x W grid);
for anchor ``a`` at cell (row ``j``, column ``i``) the predicted box, in units of the input image
(0..1), is ``x = (i + σ(tx))/W``, ``y = (j + σ(ty))/H``, ``w = exp(tw)·anchor_w/W``,
``h = exp(th)·anchor_h/H``; objectness ``σ(to)``; class probabilities ``softmax(tc)``. Truths are
(x, y, w, h) in the same units (centre and size, fractions of the image).

Darknet writes a "delta" (target − output, times a scale) for every output and back-propagates it
(through the logistic for x, y and objectness, directly for w, h and the softmax). The torch loss
here is the function whose gradient is exactly minus those deltas, summed over the batch and
divided by the batch size (Darknet divides the learning rate by the batch):

- ``noobj``: ½·noobject_scale·σ(to)² for every prediction whose best IoU with any truth of its
  image is ≤ ``thresh`` (0.6), unless a truth is assigned to it;
- ``prior``: while fewer than 12,800 images have been seen, ½·0.01·[(0.5 − σ(tx))² + (0.5 − σ(ty))²
  + tw² + th²] for every prediction with no truth assigned (pulls boxes to the anchor);
- each truth is assigned to the anchor whose shape (w, h, both boxes centred) has the best IoU with
  it (``bias_match``), at the cell that holds its centre; a later truth on the same cell and anchor
  replaces an earlier one, as Darknet's overwrite does;
- ``coord``: ½·coord_scale·(2 − w·h)·[(x·W − i − σ(tx))² + (y·H − j − σ(ty))²
  + (log(w·W/anchor_w) − tw)² + (log(h·H/anchor_h) − th)²];
- ``obj``: ½·object_scale·(IoU − σ(to))² with ``rescore`` (IoU of the predicted box with the truth,
  not differentiated), else target 1;
- ``cls``: class_scale·cross-entropy of the softmax (Darknet's delta ``onehot − p`` on the logits);
  with one class it is identically 0.

Darknet's printed ``cost`` is Σ delta² instead (squared scales); it is returned as ``darknet_cost``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from .cfg import RegionSection

#: Darknet's prior-matching term is applied while ``seen`` (images) is below this.
PRIOR_SEEN = 12800
#: and its scale
PRIOR_SCALE = 0.01


@dataclass
class RegionLossOutput:
    """The loss (per image of the batch; tensors with gradient) and Darknet's printed statistics."""

    total: torch.Tensor
    coord: torch.Tensor
    prior: torch.Tensor
    obj: torch.Tensor
    noobj: torch.Tensor
    cls: torch.Tensor
    #: mean IoU of each truth with the prediction of its assigned anchor ("Region Avg IOU")
    avg_iou: float
    #: fraction of truths whose assigned prediction has IoU > 0.5 ("Avg Recall")
    recall: float
    #: mean objectness at the assigned anchors ("Obj"), and over all predictions ("No Obj")
    avg_obj: float
    avg_anyobj: float
    #: mean probability of the true class at the assigned anchors ("Class")
    avg_cat: float
    #: number of truths
    count: int
    #: Σ delta² over the batch, the cost Darknet prints
    darknet_cost: float

    def terms(self) -> dict[str, float]:
        """The scalar terms and statistics, for logging."""
        return {
            "loss": float(self.total.detach()),
            "coord": float(self.coord.detach()),
            "prior": float(self.prior.detach()),
            "obj": float(self.obj.detach()),
            "noobj": float(self.noobj.detach()),
            "cls": float(self.cls.detach()),
            "avg_iou": self.avg_iou,
            "recall": self.recall,
            "avg_obj": self.avg_obj,
            "avg_anyobj": self.avg_anyobj,
        }


def box_iou_cxcywh(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """IoU of centre-size boxes ``a`` (..., 4) and ``b`` (..., 4), broadcast; Darknet's box_iou."""
    ax0, ax1 = a[..., 0] - a[..., 2] / 2, a[..., 0] + a[..., 2] / 2
    ay0, ay1 = a[..., 1] - a[..., 3] / 2, a[..., 1] + a[..., 3] / 2
    bx0, bx1 = b[..., 0] - b[..., 2] / 2, b[..., 0] + b[..., 2] / 2
    by0, by1 = b[..., 1] - b[..., 3] / 2, b[..., 1] + b[..., 3] / 2
    iw = (torch.minimum(ax1, bx1) - torch.maximum(ax0, bx0)).clamp(min=0)
    ih = (torch.minimum(ay1, by1) - torch.maximum(ay0, by0)).clamp(min=0)
    inter = iw * ih
    union = a[..., 2] * a[..., 3] + b[..., 2] * b[..., 3] - inter
    return torch.where(union > 0, inter / union.clamp(min=1e-12), torch.zeros_like(inter))


def decode_boxes(p: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
    """Predicted (x, y, w, h), fractions of the image, (B, A, H, W, 4), from the (B, A, K, H, W)
    view of the raw output and the (A, 2) anchors in grid cells."""
    _, _, _, h, w = p.shape
    cols = torch.arange(w, device=p.device, dtype=p.dtype).view(1, 1, 1, w)
    rows = torch.arange(h, device=p.device, dtype=p.dtype).view(1, 1, h, 1)
    aw = anchors[:, 0].view(1, -1, 1, 1)
    ah = anchors[:, 1].view(1, -1, 1, 1)
    x = (cols + torch.sigmoid(p[:, :, 0])) / w
    y = (rows + torch.sigmoid(p[:, :, 1])) / h
    bw = torch.exp(p[:, :, 2]) * aw / w
    bh = torch.exp(p[:, :, 3]) * ah / h
    return torch.stack([x, y, bw, bh], dim=-1)


class RegionLoss(nn.Module):
    """Darknet's region loss for one ``[region]`` section (anchors, scales, ``thresh``, ``rescore``,
    ``bias_match``, ``softmax``)."""

    def __init__(self, region: RegionSection) -> None:
        super().__init__()
        self.region = region
        self.register_buffer(
            "anchors", torch.tensor(region.anchor_pairs, dtype=torch.float32), persistent=False
        )

    def forward(
        self,
        output: torch.Tensor,
        truth_boxes: list[torch.Tensor],
        truth_labels: list[torch.Tensor] | None = None,
        seen: int = 0,
    ) -> RegionLossOutput:
        """The loss of raw ``output`` (B, A·(5 + C), H, W) against per-image truths: ``truth_boxes[b]``
        (n, 4) centre-size boxes, fractions of the image; ``truth_labels[b]`` (n,) class indices
        (all 0 when omitted). ``seen``: images trained on so far, this batch included (Darknet
        increments it before the forward pass)."""
        r = self.region
        bsz, _, gh, gw = output.shape
        na, nc = r.num, r.classes
        k = r.coords + 1 + nc
        p = output.view(bsz, na, k, gh, gw)
        dev, dt = output.device, output.dtype
        anchors = self.anchors.to(dev, dt)

        sx, sy = torch.sigmoid(p[:, :, 0]), torch.sigmoid(p[:, :, 1])
        tw, th = p[:, :, 2], p[:, :, 3]
        obj = torch.sigmoid(p[:, :, r.coords])
        logits = p[:, :, r.coords + 1 :]  # (B, A, C, H, W)
        with torch.no_grad():
            pred = decode_boxes(p.detach(), anchors)  # (B, A, H, W, 4)

        # truths, padded to (B, T, 4); degenerate boxes (w or h <= 0) dropped
        labels = truth_labels or [torch.zeros(len(t), dtype=torch.long) for t in truth_boxes]
        kept = [(t.to(dev, dt), lab.to(dev)) for t, lab in zip(truth_boxes, labels, strict=True)]
        kept = [
            (t[(t[:, 2] > 0) & (t[:, 3] > 0)], lab[(t[:, 2] > 0) & (t[:, 3] > 0)])
            for t, lab in kept
        ]
        nt = max((len(t) for t, _ in kept), default=0)
        tb = torch.zeros(bsz, max(nt, 1), 4, device=dev, dtype=dt)
        valid = torch.zeros(bsz, max(nt, 1), dtype=torch.bool, device=dev)
        for b, (t, _) in enumerate(kept):
            tb[b, : len(t)] = t
            valid[b, : len(t)] = True

        # no-object: best IoU of each prediction with any truth of its image
        with torch.no_grad():
            ious = box_iou_cxcywh(pred.view(bsz, -1, 1, 4), tb.view(bsz, 1, -1, 4))
            ious = torch.where(valid.view(bsz, 1, -1), ious, torch.zeros_like(ious))
            best = ious.max(dim=2).values.view(bsz, na, gh, gw)
        noobj_mask = best <= r.thresh

        # assignment of truths to (b, anchor, row, col)
        bi = torch.cat([torch.full((len(t),), b, device=dev) for b, (t, _) in enumerate(kept)])
        bi = bi.long()
        t_all = torch.cat([t for t, _ in kept]) if nt else torch.zeros(0, 4, device=dev, dtype=dt)
        lab_all = (
            torch.cat([lab for _, lab in kept]).long()
            if nt
            else torch.zeros(0, dtype=torch.long, device=dev)
        )
        ci = (t_all[:, 0] * gw).long().clamp(0, gw - 1)
        cj = (t_all[:, 1] * gh).long().clamp(0, gh - 1)
        with torch.no_grad():
            if r.bias_match:
                shape = torch.stack([anchors[:, 0] / gw, anchors[:, 1] / gh], dim=-1)  # (A, 2)
                shape = shape.unsqueeze(0).expand(len(t_all), na, 2)
            else:
                shape = pred[bi, :, cj, ci, 2:4]  # (N, A, 2)
            zeros = torch.zeros_like(shape)
            anchor_boxes = torch.cat([zeros, shape], dim=-1)
            truth_shift = torch.cat([torch.zeros_like(t_all[:, :2]), t_all[:, 2:]], dim=-1)
            shape_iou = box_iou_cxcywh(anchor_boxes, truth_shift.unsqueeze(1))  # (N, A)
            an = shape_iou.argmax(dim=1) if len(t_all) else torch.zeros(0, dtype=torch.long)
            an = an.to(dev)
            iou_t = box_iou_cxcywh(pred[bi, an, cj, ci], t_all)  # (N,)
        # a later truth on the same (b, a, j, i) replaces an earlier one
        flat = ((bi * na + an) * gh + cj) * gw + ci
        order = torch.arange(len(flat), device=dev)
        winner = torch.full((bsz * na * gh * gw,), -1, dtype=torch.long, device=dev)
        winner = winner.scatter_reduce(0, flat, order, reduce="amax")
        win = winner[flat] == order
        wb, wa, wj, wi = bi[win], an[win], cj[win], ci[win]
        wt, wl, wiou = t_all[win], lab_all[win], iou_t[win]
        assigned = torch.zeros(bsz, na, gh, gw, dtype=torch.bool, device=dev)
        assigned[wb, wa, wj, wi] = True

        # coordinate term at the assigned anchors
        awn, ahn = anchors[wa, 0], anchors[wa, 1]
        tx = wt[:, 0] * gw - wi.to(dt)
        ty = wt[:, 1] * gh - wj.to(dt)
        twt = torch.log(wt[:, 2] * gw / awn)
        tht = torch.log(wt[:, 3] * gh / ahn)
        cscale = r.coord_scale * (2 - wt[:, 2] * wt[:, 3])
        dx = tx - sx[wb, wa, wj, wi]
        dy = ty - sy[wb, wa, wj, wi]
        dw = twt - tw[wb, wa, wj, wi]
        dh = tht - th[wb, wa, wj, wi]
        coord_sq = dx**2 + dy**2 + dw**2 + dh**2
        coord = 0.5 * (cscale * coord_sq).sum()

        # prior term at every other anchor, early in training
        zero = output.sum() * 0.0
        free = ~assigned
        if seen < PRIOR_SEEN:
            prior_sq = (0.5 - sx) ** 2 + (0.5 - sy) ** 2 + tw**2 + th**2
            prior = 0.5 * PRIOR_SCALE * (prior_sq * free).sum()
            prior_cost = float((PRIOR_SCALE**2 * prior_sq.detach() * free).sum())
        else:
            prior, prior_cost = zero, 0.0

        # objectness
        noobj_sel = noobj_mask & free
        noobj = 0.5 * r.noobject_scale * (obj**2 * noobj_sel).sum()
        obj_target = wiou if r.rescore else torch.ones_like(wiou)
        do = obj_target - obj[wb, wa, wj, wi]
        obj_term = 0.5 * r.object_scale * (do**2).sum()

        # classes
        lg = logits[wb, wa, :, wj, wi]  # (M, C)
        if len(lg) == 0:
            cls, cls_cost, avg_cat = zero, 0.0, 0.0
        elif r.softmax:
            cls = r.class_scale * F.cross_entropy(lg, wl, reduction="sum")
            prob = torch.softmax(lg.detach(), dim=1)
            onehot = F.one_hot(wl, nc).to(dt)
            cls_cost = float((r.class_scale**2 * (onehot - prob) ** 2).sum())
        else:
            onehot = F.one_hot(wl, nc).to(dt)
            cls = r.class_scale * F.binary_cross_entropy_with_logits(lg, onehot, reduction="sum")
            prob = torch.sigmoid(lg.detach())
            cls_cost = float((r.class_scale**2 * (onehot - prob) ** 2).sum())

        total = (coord + prior + noobj + obj_term + cls) / bsz
        n_all = len(t_all)
        with torch.no_grad():
            if n_all:
                all_prob = (
                    torch.softmax(logits[bi, an, :, cj, ci], dim=1)
                    if r.softmax
                    else torch.sigmoid(logits[bi, an, :, cj, ci])
                )
                avg_cat = float(all_prob.gather(1, lab_all.view(-1, 1)).mean())
            darknet_cost = (
                float((cscale**2 * coord_sq.detach()).sum())
                + prior_cost
                + float((r.noobject_scale**2 * obj.detach() ** 2 * noobj_sel).sum())
                + float((r.object_scale**2 * do.detach() ** 2).sum())
                + cls_cost
            )
        return RegionLossOutput(
            total=total,
            coord=coord / bsz,
            prior=prior / bsz,
            obj=obj_term / bsz,
            noobj=noobj / bsz,
            cls=cls / bsz,
            avg_iou=float(iou_t.mean()) if n_all else 0.0,
            recall=float((iou_t > 0.5).float().mean()) if n_all else 0.0,
            avg_obj=float(obj.detach()[bi, an, cj, ci].mean()) if n_all else 0.0,
            avg_anyobj=float(obj.detach().mean()),
            avg_cat=avg_cat if n_all else 0.0,
            count=n_all,
            darknet_cost=darknet_cost,
        )


__all__ = [
    "PRIOR_SCALE",
    "PRIOR_SEEN",
    "RegionLoss",
    "RegionLossOutput",
    "box_iou_cxcywh",
    "decode_boxes",
]
