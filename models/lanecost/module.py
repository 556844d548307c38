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
processes), not averages of batch figures. The checkpoint's hyperparameters are plain values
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
        self._l1: list[torch.Tensor] = []  # summed |error| of each batch
        self._pixels = 0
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
        self._l1.append(F.l1_loss(pred, batch["cost"], reduction="sum").detach()[None])
        for k, v in point_errors(pred, batch["cost"]).items():
            self._acc.setdefault(k, []).append(v)
        self._pixels += pred.numel()

    def _eval_epoch_end(self, stage: str) -> dict[str, float]:
        l1 = torch.cat(self._l1).sum() if self._l1 else torch.zeros((), device=self.device)
        pixels = torch.tensor(float(self._pixels), device=self.device)
        errors = {k: torch.cat(v) for k, v in self._acc.items()}
        if self.trainer.world_size > 1:  # every rank's frames (DistributedSampler may repeat a few)
            l1 = self.all_gather(l1).sum()
            pixels = self.all_gather(pixels).sum()
            errors = {k: self.all_gather(v).flatten() for k, v in errors.items()}
        stats = summarize(
            float(l1), int(pixels), {k: errors[k].cpu() for k in ERROR_KEYS if k in errors}
        )
        # every rank holds the gathered figures: log them as they are (no further reduction)
        rest = {f"{stage}/{k}": v for k, v in stats.items() if k != "score"}
        self.log_dict(rest, sync_dist=False)
        self.log(f"{stage}/score", stats["score"], prog_bar=True, sync_dist=False)
        self._acc, self._l1, self._pixels = {}, [], 0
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
