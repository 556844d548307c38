"""Raw YOLOv2 output -> boxes in image pixels, with confidence threshold and NMS (torchvision.ops).

For anchor ``a`` at cell (row ``j``, column ``i``) of the H x W grid the box centre is
``((i + σ(tx))/W, (j + σ(ty))/H)`` and its size ``(exp(tw)·anchor_w/W, exp(th)·anchor_h/H)``,
fractions of the network input; they are scaled by the image size given (the network input's by
default: the nets take a plain resize of the frame, so one scale per axis maps to the original
frame). The score of class ``c`` is ``σ(to)·softmax(tc)[c]`` (Darknet's ``objectness × prob``); a
detection is kept when its score exceeds ``conf_thresh`` (0.15, the paper's), then per-class NMS.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torchvision.ops import batched_nms, clip_boxes_to_image

from .cfg import RegionSection
from .loss import decode_boxes

#: The paper's confidence threshold.
CONF_THRESH = 0.15
#: Darknet's NMS IoU for detection (``test_detector``: .45).
NMS_IOU = 0.45


@dataclass
class Detections:
    """One image's detections: ``boxes`` (n, 4) x0, y0, x1, y1 in pixels of the image (origin at
    the top-left corner, x right, y down), ``scores`` (n,) in 0..1, ``labels`` (n,) class indices;
    sorted by decreasing score."""

    boxes: torch.Tensor
    scores: torch.Tensor
    labels: torch.Tensor

    def __len__(self) -> int:
        return len(self.scores)


def decode(
    output: torch.Tensor,
    region: RegionSection,
    conf_thresh: float = CONF_THRESH,
    nms_iou: float = NMS_IOU,
    image_size: tuple[int, int] | list[tuple[int, int]] | None = None,
    max_detections: int = 100,
    clip: bool = True,
) -> list[Detections]:
    """Detections per image of raw ``output`` (B, A·(5 + C), H, W).

    ``image_size``: (width, height) in pixels that the boxes are scaled to, one for all or one per
    image; default the network input, 32·(W, H). ``nms_iou`` <= 0 skips NMS; ``clip`` clips the
    boxes to the image.
    """
    bsz, _, gh, gw = output.shape
    na, nc = region.num, region.classes
    k = region.coords + 1 + nc
    p = output.detach().float().view(bsz, na, k, gh, gw)
    anchors = torch.tensor(region.anchor_pairs, dtype=torch.float32, device=p.device)
    boxes = decode_boxes(p, anchors)  # (B, A, H, W, 4) centre-size, fractions
    obj = torch.sigmoid(p[:, :, region.coords])  # (B, A, H, W)
    cls_logits = p[:, :, region.coords + 1 :]
    prob = torch.softmax(cls_logits, dim=2) if region.softmax else torch.sigmoid(cls_logits)
    scores = obj.unsqueeze(2) * prob  # (B, A, C, H, W)
    if image_size is None:
        sizes = [(32 * gw, 32 * gh)] * bsz
    elif isinstance(image_size, tuple):
        sizes = [image_size] * bsz
    else:
        sizes = list(image_size)
    out: list[Detections] = []
    for b in range(bsz):
        w_px, h_px = sizes[b]
        cxcywh = boxes[b].reshape(-1, 4)  # (A·H·W, 4)
        xyxy = torch.stack(
            [
                (cxcywh[:, 0] - cxcywh[:, 2] / 2) * w_px,
                (cxcywh[:, 1] - cxcywh[:, 3] / 2) * h_px,
                (cxcywh[:, 0] + cxcywh[:, 2] / 2) * w_px,
                (cxcywh[:, 1] + cxcywh[:, 3] / 2) * h_px,
            ],
            dim=1,
        )
        if clip:
            xyxy = clip_boxes_to_image(xyxy, (h_px, w_px))
        s = scores[b].permute(0, 2, 3, 1).reshape(-1, nc)  # (A·H·W, C), same order as boxes
        idx, cls = torch.nonzero(s > conf_thresh, as_tuple=True)
        bx, sc = xyxy[idx], s[idx, cls]
        if nms_iou > 0 and len(sc):
            keep = batched_nms(bx, sc, cls, nms_iou)
        else:
            keep = torch.argsort(sc, descending=True)
        keep = keep[:max_detections]
        out.append(Detections(bx[keep], sc[keep], cls[keep]))
    return out


__all__ = ["CONF_THRESH", "NMS_IOU", "Detections", "decode"]
