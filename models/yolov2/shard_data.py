"""The detector's frames from a shard directory (``twopoint.models.common.shards``).

Each split's frames become the same :class:`~twopoint.models.yolov2.data.Frame` records a run
directory gives (from the ``boxes.json`` record packed with each frame), and their JPEG bytes are
held in memory and decoded as ``read_rgb`` decodes the files (OpenCV), so an evaluation from
the shards equals one from the directories. (Unlike the lane net's, the detector's training split
is not streamed: its JPEG bytes are held in memory, about 30-60 kB a frame.)
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import torch

from twopoint.errors import TwopointError
from twopoint.models.common.shards import ShardCorpus
from twopoint.models.yolov2.data import SPLITS, Frame


def load_frames(corpus: ShardCorpus) -> tuple[dict[str, list[Frame]], dict[Path, bytes]]:
    """Frames per split (packing order) and the JPEG bytes by each frame's (virtual) path."""
    frames: dict[str, list[Frame]] = {s: [] for s in SPLITS}
    jpegs: dict[Path, bytes] = {}
    for split in SPLITS:
        for s in corpus.samples(split):
            if "boxes.json" not in s.fields:
                raise TwopointError(
                    f"{corpus.root}: {s.run}/{s.stamp} has no boxes (not a detector corpus)"
                )
            rec = json.loads(s.fields["boxes.json"])
            im = rec.get("image")
            if not im:
                continue  # a frame boxes.json did not list (run directories skip it too)
            boxes, labels = [], []
            for a in rec.get("annotations", []):
                x, y, w, h = (float(v) for v in a["bbox"])
                if w > 0 and h > 0:
                    boxes.append((x, y, x + w, y + h))
                    labels.append(int(a.get("category_id", 1)) - 1)
            path = corpus.root / s.run / f"{s.stamp}.jpg"
            jpegs[path] = s.fields["jpg"]
            frames[split].append(
                Frame(
                    path=path,
                    width=int(im["width"]),
                    height=int(im["height"]),
                    boxes=tuple(boxes),
                    labels=tuple(labels),
                    run=corpus.root / s.run,
                    image_id=int(im["id"]),
                    stamp_ns=int(im["stamp_ns"]) if "stamp_ns" in im else None,
                )
            )
    return frames, jpegs


def decode_rgb(data: bytes, where: Path) -> torch.Tensor:
    """JPEG bytes as uint8 (3, H, W) RGB, as ``read_rgb`` decodes a file."""
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise TwopointError(f"{where}: cannot decode the frame")
    return torch.from_numpy(np.ascontiguousarray(bgr[:, :, ::-1].transpose(2, 0, 1)))
