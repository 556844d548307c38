"""The YOLOv2 LightningModule: a Darknet net, the region loss, SGD or Adam, the paper's val metrics.

``seen`` (images trained on, as in Darknet's header) is a buffer of the module, so it is saved in
checkpoints and written into exported ``.weights``; it switches the prior-matching term off after
12,800 images. Batches are ``(images, targets)`` from :mod:`twopoint.models.yolov2.data`.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from typing import Any

import lightning as L
import torch
import torch.nn.functional as F

from twopoint.errors import TwopointError
from twopoint.models.common.gathered import gather_objects, log_gathered

from .darknet import Darknet, build_darknet
from .data import truths_normalised
from .decode import CONF_THRESH, NMS_IOU, Detections, decode
from .loss import RegionLoss
from .metrics import IOU_TP, DetectionMetrics, evaluate
from .weights import init_from_weights

MODEL_NAME = "yolov2"
METRIC_NAMES = ("iou", "recall", "precision", "ap50", "ap")


class YoloV2Module(L.LightningModule):
    """YOLOv2 (or tiny) from a Darknet cfg, re-headed to ``classes``, trained with the region loss.

    Args:
        cfg: a shipped cfg name (``yolov2-voc``, ``yolov2-tiny-voc``) or a ``.cfg`` path.
        classes: detector classes (1: the AutoRally car); the head is re-headed when it differs.
        width, height: network input, pixels (multiples of 32; 320x256 suits the 5:4 camera).
        init_weights: a Darknet ``.weights`` file to start from: the full net, a ``partial`` prefix
            (e.g. ``darknet19_448.conv.23``) or the same cfg with another class count (the VOC
            file); ``None`` is random initialisation.
        optimizer: ``sgd`` (momentum, weight decay ``decay``, as Darknet) or ``adam`` (L2 ``decay``).
        lr: learning rate; momentum; decay: L2 weight decay per step (Darknet's ``decay``).
        burn_in: steps of Darknet's burn-in, lr·(step/burn_in)⁴; 0 for none.
        conf_thresh: detection confidence for val metrics (0.15, the paper); iou_tp: IoU of a true
            positive (0.15); nms_iou: NMS IoU (0.45).
        multiscale: every 10 steps train at a random input size, 0.75..1.25 of (width, height) in
            steps of 32 px (Darknet's ``random=1``, aspect kept close).
        bn_momentum: torch batch-norm momentum (Darknet's rolling averages: 0.01).
        scheduler: a factory (optimizer -> LR scheduler, e.g. a Hydra ``_partial_``), stepped
            every batch, instead of the burn-in; ``None``: constant lr (after any burn-in).
    """

    def __init__(
        self,
        cfg: str = "yolov2-tiny-voc",
        classes: int = 1,
        width: int = 320,
        height: int = 256,
        init_weights: str | None = None,
        optimizer: str = "sgd",
        lr: float = 1e-3,
        momentum: float = 0.9,
        decay: float = 5e-4,
        burn_in: int = 0,
        conf_thresh: float = CONF_THRESH,
        iou_tp: float = IOU_TP,
        nms_iou: float = NMS_IOU,
        multiscale: bool = False,
        bn_momentum: float = 0.1,
        scheduler: Callable[[torch.optim.Optimizer], Any] | None = None,
        model_name: str = MODEL_NAME,
    ) -> None:
        super().__init__()
        if model_name != MODEL_NAME:
            raise TwopointError(f"model: model_name={model_name!r} is not {MODEL_NAME}")
        if optimizer not in ("sgd", "adam"):
            raise TwopointError(f"model: optimizer={optimizer!r} is not sgd or adam")
        if scheduler is not None and burn_in:
            raise TwopointError("model: give either burn_in or a scheduler, not both")
        self.save_hyperparameters(ignore=["scheduler"])
        self.scheduler_factory = scheduler
        self.net: Darknet = build_darknet(cfg, width, height, classes, bn_momentum)
        self.init_report = init_from_weights(self.net, init_weights) if init_weights else "random"
        self.loss_fn = RegionLoss(self.net.region)
        self.register_buffer("seen", torch.zeros((), dtype=torch.int64))
        self._val: list[tuple[Detections, torch.Tensor, tuple[int, int]]] = []
        self._train_size = (width, height)
        self.last_detection_metrics: DetectionMetrics | None = None
        self.last_metrics: dict[str, float] = {}  # of the last validation or test epoch

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """Raw head output (B, A·(5 + C), H/32, W/32) of images (B, 3, H, W) in [0, 1]."""
        return self.net(images)

    def _multiscale(self, images: torch.Tensor) -> torch.Tensor:
        if not (self.hparams.multiscale and self.training):
            return images
        if self.global_step % 10 == 0:
            w0, h0 = self.hparams.width, self.hparams.height
            f = random.Random(self.global_step).uniform(0.75, 1.25)
            self._train_size = (max(32, round(w0 * f / 32) * 32), max(32, round(h0 * f / 32) * 32))
        w, h = self._train_size
        if images.shape[-1] == w and images.shape[-2] == h:
            return images
        # the targets are fractions of the image, so only the pixels need resizing
        return F.interpolate(images, size=(h, w), mode="bilinear", align_corners=False)

    def training_step(
        self, batch: tuple[torch.Tensor, list[dict[str, Any]]], _: int
    ) -> torch.Tensor:
        images, targets = batch
        h, w = images.shape[-2:]
        # Darknet counts the batch before its forward pass; every process's images (DDP)
        world = self._trainer.world_size if self._trainer is not None else 1
        self.seen += len(images) * world
        x = self._multiscale(images)
        out = self.loss_fn(
            self.net(x),
            truths_normalised(targets, w, h),
            [t["labels"] for t in targets],
            int(self.seen),
        )
        for k, v in out.terms().items():
            self.log(f"train/{k}", v, prog_bar=k == "loss", batch_size=len(images))
        return out.total

    def _eval_step(self, batch: tuple[torch.Tensor, list[dict[str, Any]]]) -> None:
        images, targets = batch
        sizes = [tuple(t["orig_size"]) for t in targets]
        dets = decode(
            self.net(images),
            self.net.region,
            self.hparams.conf_thresh,
            self.hparams.nms_iou,
            image_size=sizes,  # type: ignore[arg-type]
        )
        for d, t, s in zip(dets, targets, sizes, strict=True):
            self._val.append((_cpu(d), t["orig_boxes"].cpu(), s, str(t["path"])))  # type: ignore[arg-type]

    def _eval_end(self, prefix: str) -> None:
        # every rank's frames, one copy of each (DistributedSampler repeats a few), in split order
        frames = {}
        for item in gather_objects(self, self._val):
            frames.setdefault(item[3], item[:3])
        self._val = []
        if not frames:
            return
        dets, gts, sizes = zip(*frames.values(), strict=True)
        m = evaluate(
            list(dets), list(gts), list(sizes), self.hparams.conf_thresh, self.hparams.iou_tp
        )
        self.last_detection_metrics = m
        self.last_metrics = {k: float(getattr(m, k)) for k in METRIC_NAMES}
        log_gathered(self, prefix, self.last_metrics, prog_bar=("recall", "precision"))

    def validation_step(self, batch: tuple[torch.Tensor, list[dict[str, Any]]], _: int) -> None:
        self._eval_step(batch)

    def test_step(self, batch: tuple[torch.Tensor, list[dict[str, Any]]], _: int) -> None:
        self._eval_step(batch)

    def on_validation_epoch_start(self) -> None:
        self._val = []

    def on_test_epoch_start(self) -> None:
        self._val = []

    def on_validation_epoch_end(self) -> None:
        self._eval_end("val")

    def on_test_epoch_end(self) -> None:
        self._eval_end("test")

    def save_examples(self, dataset: Any, path: Any, n: int = 12) -> None:
        """A PNG of up to ``n`` frames of ``dataset`` with detections against the labels."""
        from torch.utils.data import DataLoader

        from twopoint.models.yolov2.data import collate
        from twopoint.models.yolov2.viz import detections_png

        loader = DataLoader(dataset, batch_size=8, shuffle=False, collate_fn=collate)
        _, rows = evaluate_loader(
            self, loader, self.hparams.conf_thresh, self.hparams.iou_tp, self.hparams.nms_iou
        )
        detections_png(rows, path, max_frames=n)

    def configure_optimizers(self) -> Any:
        hp = self.hparams
        if hp.optimizer == "sgd":
            opt: torch.optim.Optimizer = torch.optim.SGD(
                self.parameters(), lr=hp.lr, momentum=hp.momentum, weight_decay=hp.decay
            )
        else:
            opt = torch.optim.Adam(self.parameters(), lr=hp.lr, weight_decay=hp.decay)
        burn = int(hp.burn_in)
        if not burn and self.scheduler_factory is None:
            return opt
        sched = self.scheduler_factory(opt) if self.scheduler_factory else _burn_in(opt, burn)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}


def _burn_in(opt: torch.optim.Optimizer, steps: int) -> torch.optim.lr_scheduler.LRScheduler:
    """Darknet's burn-in: lr·(step/steps)⁴ for the first ``steps`` steps."""
    return torch.optim.lr_scheduler.LambdaLR(opt, lambda step: min(1.0, ((step + 1) / steps) ** 4))


def load_checkpoint(path: str, map_location: str = "cpu") -> YoloV2Module:
    """A trained module from a Lightning checkpoint (its ``init_weights`` file is not re-read)."""
    try:
        return YoloV2Module.load_from_checkpoint(path, map_location=map_location, init_weights=None)
    except (OSError, KeyError, RuntimeError) as exc:
        raise TwopointError(f"{path}: cannot load the YOLOv2 checkpoint ({exc})") from exc


def _cpu(d: Detections) -> Detections:
    return Detections(d.boxes.cpu(), d.scores.cpu(), d.labels.cpu())


@torch.no_grad()
def predict(
    module: YoloV2Module | Darknet,
    images: torch.Tensor,
    conf_thresh: float = CONF_THRESH,
    nms_iou: float = NMS_IOU,
    image_size: tuple[int, int] | list[tuple[int, int]] | None = None,
) -> list[Detections]:
    """Detections of images (B, 3, H, W) in [0, 1] (eval mode), boxes in ``image_size`` pixels."""
    net = module.net if isinstance(module, YoloV2Module) else module
    was = net.training
    net.eval()
    try:
        return decode(net(images), net.region, conf_thresh, nms_iou, image_size)
    finally:
        net.train(was)


@torch.no_grad()
def evaluate_loader(
    module: YoloV2Module | Darknet,
    loader: Any,
    conf_thresh: float = CONF_THRESH,
    iou_tp: float = IOU_TP,
    nms_iou: float = NMS_IOU,
) -> tuple[DetectionMetrics, list[tuple[str, Detections, torch.Tensor]]]:
    """The paper's figures and COCO AP over a loader of (images, targets) (boxes in frame pixels);
    also each frame's (path, detections, truths), e.g. for a PNG of detections against labels."""
    rows: list[tuple[str, Detections, torch.Tensor]] = []
    sizes: list[tuple[int, int]] = []
    device = next((module.net if isinstance(module, YoloV2Module) else module).parameters()).device
    for images, targets in loader:
        s = [tuple(t["orig_size"]) for t in targets]
        dets = predict(module, images.to(device), conf_thresh, nms_iou, s)  # type: ignore[arg-type]
        for d, t in zip(dets, targets, strict=True):
            rows.append((t["path"], _cpu(d), t["orig_boxes"]))
        sizes += s  # type: ignore[arg-type]
    m = evaluate([r[1] for r in rows], [r[2] for r in rows], sizes, conf_thresh, iou_tp)
    return m, rows


__all__ = ["YoloV2Module", "evaluate_loader", "load_checkpoint", "predict"]
