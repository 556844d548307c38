"""The leading-car box datasets (autolabel's COCO ``boxes.json`` per run) as a LightningDataModule.

One run directory holds ``frames/<stamp_ns>.jpg``, ``boxes.json`` (COCO: ``images`` with
``file_name`` "frames/<stamp_ns>.jpg", ``width``, ``height``, ``stamp_ns``; ``annotations`` with
``bbox`` [x, y, w, h] in pixels of that frame, origin at its top-left corner, and ``category_id`` 1)
and ``manifest.json`` (``{"split": "train" | "val" | "test", ...}``). Frames without the car are
listed with no annotation and are used as negatives. ``dirs`` lists run directories or their
parents; the split is by run (its manifest), never by frame.

Every frame is resized (plain resize, no letterbox) to the network input, ``width`` x ``height``
pixels: the camera's 5:4 frames at 320x256 or 416x320 keep their aspect ratio, and the boxes scale
by one factor per axis. Training adds, per frame and seeded (``seed``, frame index, draw count):

- a Darknet ``jitter`` crop: each side moves in or out by up to ``jitter`` of the frame's size (zero
  padding outside the frame), boxes cropped with it and clamped;
- a horizontal flip with probability ½ (``flip``);
- Darknet's colour distortion: hue shift uniform in ±``hue`` (fraction of the colour wheel),
  saturation and exposure factors ``rand_scale``: uniform in [1, s], inverted with probability ½
  (torchvision's ``adjust_hue``, ``adjust_saturation``, ``adjust_brightness``).

``photometric`` (default off; ``photometric.enabled=true``) adds brightness, contrast, noise and
JPEG jitter to training frames after the resize (``twopoint.models.common.photometric``).
``twopoint eval corruptions=[...]`` corrupts the test frames after the resize, as uint8 RGB
(``corrupt_test``; docs/robustness.md).

Image and boxes go through ``torchvision.transforms.v2.functional`` together (``tv_tensors.Image`` and
``tv_tensors.BoundingBoxes``); a box left narrower or lower than ``min_box_px`` is dropped.
"""

from __future__ import annotations

import json
import sys
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset
from torchvision import tv_tensors
from torchvision.transforms.v2 import functional as TF

from twopoint.errors import TwopointError
from twopoint.images import jpeg_truncation
from twopoint.models.common.photometric import Photometric
from twopoint.models.common.photometric import from_config as photometric_from

SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class Frame:
    """One labelled frame: the image path, its size in pixels, its boxes (n, 4) x0, y0, x1, y1 in
    frame pixels, zero-based class indices (COCO category_id − 1), the run and the COCO image id."""

    path: Path
    width: int
    height: int
    boxes: tuple[tuple[float, float, float, float], ...]
    labels: tuple[int, ...]
    run: Path
    image_id: int
    stamp_ns: int | None = None


def find_runs(dirs: list[str | Path]) -> list[Path]:
    """Run directories (holding ``boxes.json``) among ``dirs`` and their direct children, sorted
    within each entry; an entry that is neither is refused."""
    runs: list[Path] = []
    for d in dirs:
        p = Path(d)
        if (p / "boxes.json").is_file():
            if _unfinished(p):
                raise TwopointError(
                    f"{p}: an unfinished autolabel run (its job died or is still writing); "
                    "label it again"
                )
            runs.append(p)
            continue
        if not p.is_dir():
            raise TwopointError(f"{p}: no such directory")
        kids = sorted(c for c in p.iterdir() if (c / "boxes.json").is_file())
        for c in [c for c in kids if _unfinished(c)]:
            print(
                f"note: {c}: an unfinished or replaced run (.partial/.old), skipped",
                file=sys.stderr,
            )
            kids.remove(c)
        if not kids:
            raise TwopointError(f"{p}: neither a run (no boxes.json) nor a parent of runs")
        runs.extend(kids)
    return runs


def _unfinished(run: Path) -> bool:
    """Whether ``run`` is autolabel's temporary ``.<name>.partial`` (or a replaced ``.old``)."""
    return run.name.startswith(".") and run.name.endswith((".partial", ".old"))


def run_split(run: Path) -> str:
    """The split named in ``<run>/manifest.json``."""
    path = run / "manifest.json"
    try:
        split = json.loads(path.read_text())["split"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise TwopointError(f"{path}: cannot read the run's split ({exc})") from exc
    if split not in SPLITS:
        raise TwopointError(f"{path}: split={split!r} is not one of {', '.join(SPLITS)}")
    return str(split)


BOX_TOLERANCE_PX = 0.5  # a box may reach this far past the frame's edge (rounding of the labels)


def _box_damage(bbox: Any, width: int, height: int) -> str | None:
    """Why a COCO ``bbox`` [x, y, w, h] cannot be a label of a ``width`` x ``height`` frame."""
    try:
        x, y, w, h = (float(v) for v in bbox)
    except (TypeError, ValueError):
        return f"bbox {bbox!r} is not four numbers"
    if not all(np.isfinite([x, y, w, h])):
        return f"bbox {bbox} is not finite"
    if w <= 0 or h <= 0:
        return f"bbox {bbox} has a negative or zero size"
    t = BOX_TOLERANCE_PX
    if x < -t or y < -t or x + w > width + t or y + h > height + t:
        return f"bbox {bbox} lies outside the {width}x{height} frame"
    return None


def load_run(
    run: Path, skip_damaged: bool = False, counts: dict[str, int] | None = None
) -> list[Frame]:
    """The frames of one run from its ``boxes.json`` (every listed image, with or without boxes).

    A box of negative or zero size or outside its frame, or a listed frame whose file is missing
    or truncated, is refused (TwopointError naming ``boxes.json`` and the image); with
    ``skip_damaged`` the frame is left out and counted in ``counts`` (``damaged_boxes``,
    ``damaged_frames``, ``missing_frames``).
    """
    path = run / "boxes.json"
    try:
        coco = json.loads(path.read_text())
        images = coco["images"]
        anns = coco.get("annotations", [])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise TwopointError(f"{path}: not a COCO boxes file ({exc})") from exc
    by_image: dict[int, list[dict[str, Any]]] = {}
    for a in anns:
        by_image.setdefault(int(a["image_id"]), []).append(a)
    counts = counts if counts is not None else {}
    frames = []
    for im in images:
        boxes, labels = [], []
        why, kind = None, ""
        for a in by_image.get(int(im["id"]), []):
            why = _box_damage(a.get("bbox"), int(im["width"]), int(im["height"]))
            if why is not None:
                why, kind = f"annotation {a.get('id')}: {why}", "damaged_boxes"
                break
            x, y, w, h = (float(v) for v in a["bbox"])
            boxes.append((x, y, x + w, y + h))
            labels.append(int(a.get("category_id", 1)) - 1)
        if why is None:
            frame_path = run / im["file_name"]
            if not frame_path.is_file():
                why, kind = f"{im['file_name']} is missing", "missing_frames"
            elif (bad := jpeg_truncation(_head_tail(frame_path))) is not None:
                why, kind = f"{im['file_name']}: {bad}", "damaged_frames"
        if why is not None:
            if not skip_damaged:
                raise TwopointError(
                    f"{path}: image {im['id']}: {why}; data.skip_damaged=true leaves such frames "
                    "out and counts them"
                )
            counts[kind] = counts.get(kind, 0) + 1
            continue
        frames.append(
            Frame(
                path=run / im["file_name"],
                width=int(im["width"]),
                height=int(im["height"]),
                boxes=tuple(boxes),
                labels=tuple(labels),
                run=run,
                image_id=int(im["id"]),
                stamp_ns=int(im["stamp_ns"]) if "stamp_ns" in im else None,
            )
        )
    return frames


@dataclass(frozen=True)
class Augment:
    """Training augmentation (Darknet's ``jitter``, ``hue``, ``saturation``, ``exposure``; a flip)."""

    jitter: float = 0.2
    hue: float = 0.1
    saturation: float = 1.5
    exposure: float = 1.5
    flip: bool = True


def _uniform(g: torch.Generator, lo: float, hi: float) -> float:
    return lo + (hi - lo) * float(torch.rand((), generator=g))


def _rand_scale(g: torch.Generator, s: float) -> float:
    scale = _uniform(g, 1.0, s)
    return scale if float(torch.rand((), generator=g)) < 0.5 else 1.0 / scale


class BoxDataset(Dataset[tuple[torch.Tensor, dict[str, Any]]]):
    """Frames as (image, target): image float32 (3, height, width) RGB in [0, 1]; target ``boxes``
    (n, 4) x0, y0, x1, y1 in network-input pixels, ``labels`` (n,), ``orig_boxes`` (frame pixels,
    unaugmented), ``orig_size`` (width, height), ``image_id``, ``path``."""

    def __init__(
        self,
        frames: list[Frame],
        width: int,
        height: int,
        augment: Augment | None = None,
        seed: int = 0,
        min_box_px: float = 2.0,
        images: dict[Path, bytes] | None = None,
        corrupt: Callable[[np.ndarray, int], np.ndarray] | None = None,
        photometric: Photometric | None = None,
    ) -> None:
        self.frames = frames
        self.photometric = photometric  # training only (with augment): models/common/photometric
        self.corrupt = corrupt  # on the uint8 RGB frame at the input size (eval corruptions=)
        self.images = images  # JPEG bytes by frame path (a shard corpus), else read from disk
        self.width, self.height = width, height
        self.augment = augment
        self.seed = seed
        self.min_box_px = min_box_px
        self._draws: dict[int, int] = {}

    def __len__(self) -> int:
        return len(self.frames)

    def _generator(self, index: int) -> torch.Generator:
        n = self._draws.get(index, 0)
        self._draws[index] = n + 1
        key = f"{self.seed}:{index}:{n}".encode()
        return torch.Generator().manual_seed(zlib.crc32(key))

    def __getitem__(self, index: int) -> tuple[torch.Tensor, dict[str, Any]]:
        fr = self.frames[index]
        if self.images is None:
            img = read_rgb(fr.path)
        else:
            from twopoint.models.yolov2.shard_data import decode_rgb

            img = decode_rgb(self.images[fr.path], fr.path)
        h0, w0 = img.shape[-2:]
        orig = torch.tensor(fr.boxes, dtype=torch.float32).reshape(-1, 4)
        if (w0, h0) != (fr.width, fr.height):  # the label's frame size rules; rescale if needed
            orig_img = orig * torch.tensor([w0 / fr.width, h0 / fr.height] * 2)
        else:
            orig_img = orig
        image = tv_tensors.Image(img)
        boxes = tv_tensors.BoundingBoxes(orig_img, format="XYXY", canvas_size=(h0, w0))
        labels = torch.tensor(fr.labels, dtype=torch.long)
        a = self.augment
        g = self._generator(index) if a is not None else None
        if a is not None and g is not None:
            dw, dh = int(a.jitter * w0), int(a.jitter * h0)
            left, right = (int(_uniform(g, -dw, dw)) for _ in range(2))
            top, bottom = (int(_uniform(g, -dh, dh)) for _ in range(2))
            cw, ch = w0 - left - right, h0 - top - bottom
            image = TF.crop(image, top, left, ch, cw)
            boxes = TF.crop(boxes, top, left, ch, cw)
            if a.flip and float(torch.rand((), generator=g)) < 0.5:
                image, boxes = TF.horizontal_flip(image), TF.horizontal_flip(boxes)
        image = TF.resize(image, [self.height, self.width], antialias=True)
        if self.photometric is not None and a is not None:
            image = tv_tensors.Image(self.photometric(image.as_subclass(torch.Tensor), index))
        if self.corrupt is not None:  # a camera corruption, before the frame becomes floats
            hwc = image.as_subclass(torch.Tensor).permute(1, 2, 0).contiguous().numpy()
            image = tv_tensors.Image(torch.from_numpy(self.corrupt(hwc, index)).permute(2, 0, 1))
        boxes = TF.clamp_bounding_boxes(TF.resize(boxes, [self.height, self.width]))
        x = TF.to_dtype(image, torch.float32, scale=True)
        if a is not None and g is not None:
            dhue = _uniform(g, -a.hue, a.hue)
            dsat = _rand_scale(g, a.saturation)
            dexp = _rand_scale(g, a.exposure)
            x = TF.adjust_hue(x, dhue) if dhue else x
            x = TF.adjust_saturation(x, dsat)
            x = TF.adjust_brightness(x, dexp).clamp(0, 1)
        b = boxes.as_subclass(torch.Tensor).float()
        keep = ((b[:, 2] - b[:, 0]) >= self.min_box_px) & ((b[:, 3] - b[:, 1]) >= self.min_box_px)
        target = {
            "boxes": b[keep],
            "labels": labels[keep],
            "orig_boxes": orig,
            "orig_labels": labels,
            "orig_size": (fr.width, fr.height),
            "image_id": fr.image_id,
            "path": str(fr.path),
        }
        return x.as_subclass(torch.Tensor), target


def _head_tail(path: Path) -> bytes:
    """The first and last 4 bytes of ``path`` (enough for the JPEG markers)."""
    with open(path, "rb") as f:
        head = f.read(4)
        f.seek(0, 2)
        f.seek(max(f.tell() - 4, 0))
        return head + f.read(4)


def read_rgb(path: Path) -> torch.Tensor:
    """A frame as uint8 (3, H, W) RGB (OpenCV's decoder); TwopointError for a truncated JPEG
    (which OpenCV would decode half grey with only libjpeg's warning)."""
    data = path.read_bytes() if path.is_file() else b""
    if path.suffix.lower() in (".jpg", ".jpeg") and (why := jpeg_truncation(data)) is not None:
        raise TwopointError(f"{path}: cannot read the frame ({why})")
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data else None
    if bgr is None:
        raise TwopointError(f"{path}: cannot read the frame (missing or not an image)")
    rgb = np.ascontiguousarray(bgr[:, :, ::-1].transpose(2, 0, 1))
    return torch.from_numpy(rgb)


def collate(
    batch: list[tuple[torch.Tensor, dict[str, Any]]],
) -> tuple[torch.Tensor, list[dict[str, Any]]]:
    """Images stacked to (B, 3, H, W); targets kept as a list."""
    return torch.stack([b[0] for b in batch]), [b[1] for b in batch]


def truths_normalised(targets: list[dict[str, Any]], width: int, height: int) -> list[torch.Tensor]:
    """Per-image (n, 4) centre-size boxes as fractions of the input (the loss's truths) from the
    targets' x0, y0, x1, y1 input pixels."""
    out = []
    for t in targets:
        b = t["boxes"]
        out.append(
            torch.stack(
                [
                    (b[:, 0] + b[:, 2]) / 2 / width,
                    (b[:, 1] + b[:, 3]) / 2 / height,
                    (b[:, 2] - b[:, 0]) / width,
                    (b[:, 3] - b[:, 1]) / height,
                ],
                dim=1,
            )
        )
    return out


class BoxDataModule(L.LightningDataModule):
    """Train / val / test loaders over the runs found in ``dirs`` (split by each run's manifest).

    ``width``, ``height``: network input in pixels (multiples of 32). ``batch_size`` images per
    step; ``num_workers`` loader processes (``pin_memory`` for a GPU, ``persistent_workers`` kept
    across epochs); ``seed`` fixes the augmentation and the shuffle order.
    """

    def __init__(
        self,
        dirs: list[str],
        width: int = 320,
        height: int = 256,
        batch_size: int = 4,
        num_workers: int = 0,
        pin_memory: bool = False,
        persistent_workers: bool = True,
        seed: int = 0,
        jitter: float = 0.2,
        hue: float = 0.1,
        saturation: float = 1.5,
        exposure: float = 1.5,
        flip: bool = True,
        augment: bool = True,
        skip_damaged: bool = False,
        photometric: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        self.photometric = photometric_from(photometric, seed)
        self.skip_damaged = skip_damaged
        self.skipped: dict[str, int] = {
            "damaged_boxes": 0,
            "damaged_frames": 0,
            "missing_frames": 0,
        }
        for what, v in (("width", width), ("height", height)):
            if v <= 0 or v % 32:
                raise TwopointError(f"data: {what}={v} is not a positive multiple of 32")
        self.dirs = [str(d) for d in dirs]
        self.width, self.height = width, height
        self.batch_size, self.num_workers, self.seed = batch_size, num_workers, seed
        self.pin_memory = pin_memory
        self.persistent_workers = persistent_workers and num_workers > 0
        self.aug = Augment(jitter, hue, saturation, exposure, flip) if augment else None
        self.frames: dict[str, list[Frame]] = {}
        self.images: dict[Path, bytes] | None = None  # a shard corpus's JPEGs (shard_data)
        self.test_split = "test"  # what test_dataloader scores (use_for_test)
        self.test_corruption: Callable[[np.ndarray, int], np.ndarray] | None = None

    def setup(self, stage: str | None = None) -> None:
        """Read the runs' manifests and boxes (once); ``fit`` needs a train run."""
        if not self.frames and len(self.dirs) == 1:
            from twopoint.models.common.shards import ShardCorpus, is_shard_dir

            if is_shard_dir(self.dirs[0]):  # twopoint corpus pack
                from twopoint.models.yolov2.shard_data import load_frames

                self.frames, self.images = load_frames(ShardCorpus(self.dirs[0]))
        if not self.frames:
            if not self.dirs:
                raise TwopointError("data: no dirs given (data.dirs=[<run or parent>, ...])")
            frames: dict[str, list[Frame]] = {s: [] for s in SPLITS}
            for run in find_runs(self.dirs):
                frames[run_split(run)].extend(load_run(run, self.skip_damaged, self.skipped))
            self.frames = frames
        if stage == "fit" and not self.frames["train"]:
            raise TwopointError(f"data: no train run among {', '.join(self.dirs)}")

    def dataset(self, split: str, train: bool | None = None) -> BoxDataset:
        """The dataset of ``split`` (``train``, ``val``, ``test``, or ``all``: every run whatever
        its manifest says, e.g. to evaluate on a track never trained on); augmented when ``train``
        (default: split == "train")."""
        if split not in (*SPLITS, "all"):
            raise TwopointError(f"data: split={split!r} is not one of train, val, test, all")
        self.setup("fit" if split == "train" else split)
        frames = (
            [f for s in SPLITS for f in self.frames[s]] if split == "all" else self.frames[split]
        )
        aug = self.aug if (split == "train" if train is None else train) else None
        corrupt = self.test_corruption if aug is None and split == self.test_split else None
        return BoxDataset(
            frames,
            self.width,
            self.height,
            aug,
            self.seed,
            images=self.images,
            corrupt=corrupt,
            photometric=self.photometric if aug is not None else None,
        )

    def corrupt_test(self, corrupt: Callable[[np.ndarray, int], np.ndarray] | None) -> None:
        """Score the test split with ``corrupt(frame, index)`` applied to each uint8 RGB frame
        at the input size (``twopoint eval corruptions=[...]``); None: clean again."""
        self.test_corruption = corrupt

    def loader(self, split: str) -> DataLoader[Any]:
        """An unshuffled, unaugmented loader of ``split`` (as :meth:`dataset`), for evaluation."""
        return DataLoader(
            self.dataset(split, train=False),
            batch_size=self.batch_size,
            shuffle=False,
            num_workers=self.num_workers,
            collate_fn=collate,
        )

    def _loader(self, split: str, shuffle: bool) -> DataLoader[Any]:
        g = torch.Generator().manual_seed(self.seed)
        return DataLoader(
            self.dataset(split, train=shuffle),
            batch_size=self.batch_size,
            shuffle=shuffle,
            num_workers=self.num_workers,
            collate_fn=collate,
            generator=g,
            pin_memory=self.pin_memory,
            persistent_workers=self.persistent_workers,
        )

    def use_for_test(self, split: str) -> None:
        """Score ``split`` (train, val, test, or all runs) as the test split (``twopoint eval``)."""
        if split not in (*SPLITS, "all"):
            raise TwopointError(f"split={split}: expected one of {', '.join(SPLITS)}, all")
        self.test_split = split

    def test_run_paths(self) -> list[Path]:
        """The directories of the runs the test split scores (as :meth:`use_for_test` set it)."""
        self.setup()
        split = self.test_split
        frames = (
            [f for s in SPLITS for f in self.frames[s]] if split == "all" else self.frames[split]
        )
        return sorted({Path(f.run) for f in frames})

    @property
    def datasets(self) -> dict[str, BoxDataset]:
        """The unaugmented test dataset (for the evaluation figure)."""
        return {"test": self.dataset(self.test_split, train=False)}

    def summary(self) -> dict[str, Any]:
        """Runs and frames per split (the test split as :meth:`use_for_test` set it)."""
        self.setup()
        out: dict[str, Any] = {}
        for s in SPLITS:
            frames = (
                self.frames[s]
                if not (s == "test" and self.test_split != "test")
                else (
                    [f for x in SPLITS for f in self.frames[x]]
                    if self.test_split == "all"
                    else self.frames[self.test_split]
                )
            )
            out[s] = {"runs": sorted({f.run.name for f in frames}), "frames": len(frames)}
        out["skipped"] = dict(self.skipped)  # frames left out as damaged (skip_damaged)
        return out

    def train_dataloader(self) -> DataLoader[Any]:
        return self._loader("train", shuffle=True)

    def val_dataloader(self) -> DataLoader[Any] | list[Any]:
        return self._loader("val", shuffle=False) if self.frames.get("val") else []

    def test_dataloader(self) -> DataLoader[Any] | list[Any]:
        if self.test_split != "test":
            return self._loader(self.test_split, shuffle=False)
        return self._loader("test", shuffle=False) if self.frames.get("test") else []


__all__ = [
    "SPLITS",
    "Augment",
    "BoxDataModule",
    "BoxDataset",
    "Frame",
    "collate",
    "find_runs",
    "load_run",
    "read_rgb",
    "run_split",
    "truths_normalised",
]
