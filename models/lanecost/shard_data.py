"""The lane net's samples from a shard directory (``twopoint.models.common.shards``).

Validation and test splits are decoded into memory as from run directories (the same decoding,
the same arrays, so an evaluation from shards equals one from the directories); the training split
streams (:class:`LaneCostShardStream`: shuffled across shards, endless, resumable at a step).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import IterableDataset, get_worker_info

from twopoint.errors import TwopointError
from twopoint.models.common.shards import Sample, ShardCorpus, stream
from twopoint.models.lanecost.model import HEIGHT, WIDTH


def decode_sample(s: Sample, where: Path) -> tuple[np.ndarray, np.ndarray]:
    """(frame uint8 RGB (128, 160, 3) resized with INTER_AREA, cost map uint16 (128, 160))."""
    if "costmap.png" not in s.fields:
        raise TwopointError(f"{where}: {s.run}/{s.stamp} has no cost map (not a lane-net corpus)")
    bgr = cv2.imdecode(np.frombuffer(s.fields["jpg"], np.uint8), cv2.IMREAD_COLOR)
    cost = cv2.imdecode(np.frombuffer(s.fields["costmap.png"], np.uint8), cv2.IMREAD_UNCHANGED)
    if bgr is None or cost is None:
        raise TwopointError(f"{where}: {s.run}/{s.stamp}: cannot decode the frame or cost map")
    if cost.dtype != np.uint16 or cost.shape != (HEIGHT, WIDTH):
        raise TwopointError(
            f"{where}: {s.run}/{s.stamp}: expected a 16-bit {WIDTH}x{HEIGHT} cost map"
        )
    if bgr.shape[:2] != (HEIGHT, WIDTH):
        bgr = cv2.resize(bgr, (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(bgr[..., ::-1]), cost


def load_split(
    corpus: ShardCorpus, split: str, runs: set[str] | None = None
) -> dict[str, np.ndarray]:
    """Every sample of ``split`` (of ``runs`` only, where given) decoded: ``frames``, ``costmaps``,
    ``stamps``, in packing order."""
    frames, costs, stamps = [], [], []
    for s in corpus.samples(split):
        if runs is not None and s.run not in runs:
            continue
        f, c = decode_sample(s, corpus.root)
        frames.append(f)
        costs.append(c)
        stamps.append(int(s.stamp))
    if not frames:
        raise TwopointError(f"{corpus.root}: no {split} frames")
    return {"frames": np.stack(frames), "costmaps": np.stack(costs), "stamps": np.array(stamps)}


class LaneCostShardStream(IterableDataset[dict[str, torch.Tensor]]):
    """The training split as an endless shuffled stream; ``rank``/``world`` and ``start_step`` are
    set by the data module (a resumed run starts after the samples its steps used)."""

    def __init__(self, root: Path, seed: int, batch_size: int, frames: int) -> None:
        self.root, self.seed, self.batch_size, self.frames = root, seed, batch_size, frames
        self.rank, self.world, self.start_step = 0, 1, 0

    def __iter__(self) -> Iterator[dict[str, torch.Tensor]]:
        info = get_worker_info()
        w, workers = (info.id, info.num_workers) if info else (0, 1)
        # the loader takes batch k from worker k % workers: this worker made these already
        done = len(range(w, self.start_step, workers)) * self.batch_size
        corpus = ShardCorpus(self.root)
        readers = self.world * workers
        for i, s in enumerate(
            stream(corpus, "train", self.seed, self.rank * workers + w, readers, done)
        ):
            f, c = decode_sample(s, self.root)
            yield {
                "image": torch.from_numpy(f).permute(2, 0, 1).float().div_(255.0),
                "cost": torch.from_numpy(c.astype(np.float32)).div_(65535.0)[None],
                "index": torch.tensor(done + i),
            }
