"""The LightningModule that trains :class:`~twopoint.models.lanecost.model.LaneCostNet`.

Loss: L1 over every pixel of the cost map (the paper's). Logged, per stage (``train/``, ``val/``,
``test/``):

- ``l1``: mean absolute error over all pixels; ``score = 1 - l1`` (the paper's score);
- ``near_col_px_{median,mean}``, ``far_col_px_{median,mean}``: absolute error (pixels) of the
  sub-pixel column of the per-row minimum at 15 and 45 rows from the bottom, prediction vs label;
- ``theta_near_deg_{median,mean}``, ``theta_far_deg_{median,mean}``: the absolute errors (degrees)
  of the angles the controller steers by (``twopoint.models.lanecost.features``);
- ``theta_near_trough_deg_*``, ``theta_far_trough_deg_*``: the same from the trough centres, a
  diagnostic (a net that has the lane right but a flat trough shows small errors here only).

The validation and test figures are over the whole split (every frame's errors gathered across
processes, one copy of each: ``twopoint.models.common.gathered``), not averages of batch figures,
so a DDP run's validation score equals a one-process ``twopoint eval`` of its checkpoint. The checkpoint's hyperparameters are plain values
(``model_name``, ``net``: the :class:`LaneCostConfig` as a dict), so it loads with
``torch.load(..., weights_only=True)``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import asdict
from typing import Any

import lightning as L
import torch
import torch.nn.functional as F
from torch import nn

from twopoint.models.common.gathered import gather_frames, log_gathered
from twopoint.models.lanecost.features import point_errors
from twopoint.models.lanecost.model import LaneCostConfig, LaneCostNet

MODEL_NAME = "lanecost"
ERROR_KEYS = (
    "near_col_px",
    "far_col_px",
    "theta_near_deg",
    "theta_far_deg",
    "theta_near_trough_deg",
    "theta_far_trough_deg",
)
OptimizerFactory = Callable[[Iterator[nn.Parameter]], torch.optim.Optimizer]


def summarize(l1_sum: float, pixels: int, errors: dict[str, torch.Tensor]) -> dict[str, float]:
    """``l1``, ``score`` and the median and mean of each per-frame error."""
    l1 = l1_sum / max(pixels, 1)
    out = {"score": 1.0 - l1, "l1": l1}
    for k, v in errors.items():
        v = v.double()
        out[f"{k}_median"] = float(v.median()) if v.numel() else float("nan")
        out[f"{k}_mean"] = float(v.mean()) if v.numel() else float("nan")
    return out


class LaneCostModule(L.LightningModule):
    """Adam (or any ``_partial_`` optimizer) on the per-pixel L1 of the cost map."""

    def __init__(
        self,
        net: LaneCostConfig | dict[str, Any] | None = None,
        optimizer: OptimizerFactory | None = None,
        scheduler: Callable[[torch.optim.Optimizer], Any] | None = None,
    ) -> None:
        super().__init__()
        cfg = net if isinstance(net, LaneCostConfig) else LaneCostConfig(**dict(net or {}))
        self.save_hyperparameters({"model_name": MODEL_NAME, "net": asdict(cfg)})
        self.net = LaneCostNet(cfg)
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler
        self._acc: dict[str, list[torch.Tensor]] = {}  # per-frame errors of the running epoch
        self._l1: list[torch.Tensor] = []  # summed |error| of each frame
        self._index: list[torch.Tensor] = []  # each frame's position in its dataset
        self._pixels = 0  # pixels of a cost map
        self.last_metrics: dict[str, float] = {}  # of the last validation or test epoch

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)

    def configure_optimizers(self) -> Any:
        make = self.optimizer_factory or (lambda p: torch.optim.Adam(p, lr=1e-3))
        opt = make(self.parameters())
        if self.scheduler_factory is None:
            return opt
        sched = {"scheduler": self.scheduler_factory(opt), "interval": "step"}  # stepped per batch
        return {"optimizer": opt, "lr_scheduler": sched}

    # ----- training -------------------------------------------------------------------------
    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        pred = self.net(batch["image"])
        loss = F.l1_loss(pred, batch["cost"])
        self.log("train/l1", loss, prog_bar=True)
        self.log("train/score", 1.0 - loss.detach())
        return loss

    # ----- validation and test: whole-split figures ------------------------------------------
    def _eval_step(self, batch: dict[str, torch.Tensor]) -> None:
        pred = self.net(batch["image"])
        self._index.append(batch["index"].detach())
        self._l1.append(F.l1_loss(pred, batch["cost"], reduction="none").flatten(1).sum(1).detach())
        for k, v in point_errors(pred, batch["cost"]).items():
            self._acc.setdefault(k, []).append(v)
        self._pixels = pred[0].numel()

    def _eval_epoch_end(self, stage: str) -> dict[str, float]:
        frames = {"index": self._index, "l1": self._l1, **self._acc}
        cat = {
            k: torch.cat(v) if v else torch.zeros(0, device=self.device) for k, v in frames.items()
        }
        # every rank's frames, one copy of each (DistributedSampler repeats a few to even the ranks)
        cat = gather_frames(self, cat)
        errors = {k: cat[k].cpu() for k in ERROR_KEYS if k in cat}
        stats = summarize(float(cat["l1"].double().sum()), len(cat["l1"]) * self._pixels, errors)
        log_gathered(self, stage, stats, prog_bar=("score",))
        self._acc, self._l1, self._index, self._pixels = {}, [], [], 0
        self.last_metrics = stats
        return stats

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        self._eval_step(batch)

    def on_validation_epoch_end(self) -> None:
        self._eval_epoch_end("val")

    def test_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        self._eval_step(batch)

    def on_test_epoch_end(self) -> None:
        self._eval_epoch_end("test")

    # ----- evaluation figure ------------------------------------------------------------------
    def save_examples(self, dataset: Any, path: Any, n: int = 4) -> None:
        """Input, label and prediction of ``n`` frames of ``dataset`` as a PNG (``plots``)."""
        from twopoint.models.lanecost.plots import save_examples

        save_examples(self.net, dataset, path, n)
