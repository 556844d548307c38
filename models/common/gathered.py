"""Whole-split validation figures under DDP: gather every rank's per-frame values, keep one copy
of each frame, and log the figures as the identical values they are on every rank.

Lightning's ``DistributedSampler`` (``shuffle=False`` for validation and test) hands rank ``r`` the
frames ``r, r + W, r + 2W, ...`` of a split padded with repeats of its first frames to a multiple
of the world size ``W``. A figure over the gathered frames with the repeats dropped is the
figure of a one-process run over the split (a median or mean of the batch means would not be).
Every rank then holds the same numbers; :func:`log_gathered` logs them with ``sync_dist=True`` and
``reduce_fx="max"``: the synchronisation Lightning asks for at epoch level (no "not synced"
warnings, and callbacks on every rank see the value), and the maximum of equal values is each of
them exactly (a mean over ranks need not be, in floating point).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import lightning as L
import torch


def gather_frames(
    module: L.LightningModule, frames: dict[str, torch.Tensor]
) -> dict[str, torch.Tensor]:
    """Every rank's per-frame tensors (each (n,), with ``index`` the frames' dataset positions),
    one entry per frame, in dataset order. A no-op order-by-index with one process."""
    trainer = module._trainer
    if trainer is not None and trainer.world_size > 1:
        frames = {k: module.all_gather(v).flatten() for k, v in frames.items()}
    index = frames["index"].long()
    order = torch.argsort(index, stable=True)
    first = torch.ones_like(order, dtype=torch.bool)
    first[1:] = index[order][1:] != index[order][:-1]  # the first copy of each repeated frame
    keep = order[first]
    return {k: v[keep] for k, v in frames.items()}


def gather_objects(module: L.LightningModule, items: list[Any]) -> list[Any]:
    """Every rank's list of per-frame items (picklable), interleaved back into dataset order
    (rank ``r``'s ``j``-th item is frame ``j W + r``); the caller drops the padding's repeats."""
    trainer = module._trainer
    if trainer is None or trainer.world_size <= 1:
        return list(items)
    import torch.distributed as dist

    parts: list[list[Any]] = [[] for _ in range(trainer.world_size)]
    dist.all_gather_object(parts, list(items))
    out = []
    for j in range(max(len(p) for p in parts)):
        out += [p[j] for p in parts if j < len(p)]
    return out


def log_gathered(
    module: L.LightningModule, stage: str, stats: dict[str, float], prog_bar: Iterable[str] = ()
) -> None:
    """Log ``<stage>/<key>`` for figures identical on every rank (module docstring)."""
    bar = set(prog_bar)
    for k, v in stats.items():
        module.log(f"{stage}/{k}", float(v), prog_bar=k in bar, sync_dist=True, reduce_fx="max")
