"""The exported nets in onnxruntime: what the on-vehicle runtime calls, frame in, answer out.

No Lightning and no training code: an ONNX file written by
``twopoint.models.common.onnx_export`` (its contract: docs/deploy.md) and a uint8 RGB camera frame
of any size. The frame is resized exactly as in training (``onnx_export.prepare``: the lane net
``cv2.INTER_AREA`` to 160x128, the detector torchvision's antialiased bilinear resize to its
input), so the runtime sees what the evaluation saw.

The detector's head is read with the parameters of the file's ``region`` metadata (no ``.cfg``).
The runtime wants one box, the best: :meth:`DetectorOnnx.best` finds it with numpy (non-maximum
suppression never removes the best-scoring box, so no NMS is needed for it), and a test holds it
equal to the first box of :meth:`DetectorOnnx.detect`, which decodes every box with the
evaluation's own code (``twopoint.models.yolov2.decode``: torch, ``torchvision.ops.batched_nms``).
So the runtime, in either mode, needs numpy, opencv, scipy and onnxruntime only: no torch on the
car. Sessions: ``threads`` intra-op threads, one inter-op, sequential, all graph optimisations, CPU.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from twopoint.errors import TwopointError
from twopoint.models.common.onnx_runtime import INPUT, check_metadata, open_session, prepare
from twopoint.models.yolov2.cfg import RegionSection

CONF_THRESH = 0.15  # the paper's confidence threshold (twopoint.models.yolov2.decode.CONF_THRESH)

Box = tuple[float, float, float, float]  # x0, y0, x1, y1, pixels of the original frame


def _open(path: str | Path, want: str, threads: int) -> tuple[Any, dict[str, str], tuple[int, int]]:
    """(session, metadata, (height, width)) of ``path``, refused unless it is our ``want`` model."""
    p = Path(path)
    if not p.is_file():
        raise TwopointError(f"{p}: no such ONNX file")
    try:
        session = open_session(p, threads)
    except Exception as exc:  # onnxruntime's InvalidProtobuf, Fail, ...: not a loadable model
        why = str(exc).strip().splitlines()[0][:120] if str(exc).strip() else type(exc).__name__
        raise TwopointError(f"{p}: not an ONNX model onnxruntime can load ({why})") from None
    meta = check_metadata(p, dict(session.get_modelmeta().custom_metadata_map), want)
    (inp,) = session.get_inputs()
    shape = inp.shape
    if inp.name != INPUT or len(shape) != 4 or not all(isinstance(s, int) for s in shape[1:]):
        raise TwopointError(f"{p}: input {inp.name} {shape}, expected {INPUT} (N, 3, H, W)")
    return session, meta, (int(shape[2]), int(shape[3]))


class LaneCostOnnx:
    """The lane cost-map net: a uint8 RGB frame (any size) -> float32 (128, 160) cost in [0, 1]
    (15 px = 1 m, ego at the bottom centre)."""

    model_name = "lanecost"

    def __init__(self, path: str | Path, threads: int = 1) -> None:
        self.path = Path(path)
        self.session, self.metadata, self.input_hw = _open(path, self.model_name, threads)

    def inputs(self, frames: Sequence[np.ndarray]) -> np.ndarray:
        """float32 (N, 3, 128, 160) of uint8 (H, W, 3) RGB frames (``cv2.INTER_AREA``)."""
        return np.stack([prepare(self.model_name, f, *self.input_hw) for f in frames])

    def predict_batch(self, frames: Sequence[np.ndarray]) -> np.ndarray:
        """float32 (N, 128, 160) cost maps of N uint8 RGB frames."""
        return self.session.run(None, {INPUT: self.inputs(frames)})[0][:, 0]

    def predict(self, rgb: np.ndarray) -> np.ndarray:
        """float32 (128, 160) cost map of one uint8 (H, W, 3) RGB frame."""
        return self.predict_batch([rgb])[0]


class DetectorOnnx:
    """The single-class YOLOv2 (or tiny): a uint8 RGB frame (any size) -> boxes (x0, y0, x1, y1)
    in that frame's pixels with scores (``σ(obj)·p(car)``), best first, after NMS."""

    model_name = "yolov2"

    def __init__(
        self,
        path: str | Path,
        threads: int = 1,
        conf_thresh: float = CONF_THRESH,
        nms_iou: float = 0.3,
    ) -> None:
        self.path = Path(path)
        self.session, self.metadata, self.input_hw = _open(path, self.model_name, threads)
        self.conf_thresh, self.nms_iou = conf_thresh, nms_iou
        try:
            r = json.loads(self.metadata["region"])
            self.region = RegionSection(
                anchors=tuple(float(a) for a in r["anchors"]),
                classes=int(r["classes"]),
                coords=int(r["coords"]),
                num=int(r["num"]),
                softmax=int(r["softmax"]),
            )
            size = (int(r["height"]), int(r["width"]))
        except (KeyError, ValueError, TypeError) as exc:
            raise TwopointError(f"{self.path}: no usable region metadata ({exc})") from None
        if size != self.input_hw or self.region.num != len(self.region.anchors) // 2:
            raise TwopointError(f"{self.path}: region metadata {r} disagrees with the input")

    def inputs(self, frames: Sequence[np.ndarray]) -> np.ndarray:
        """float32 (N, 3, H, W) of uint8 (H0, W0, 3) RGB frames (torchvision's resize)."""
        return np.stack([prepare(self.model_name, f, *self.input_hw) for f in frames])

    def raw(self, frames: Sequence[np.ndarray]) -> np.ndarray:
        """The raw head (N, A·(5 + C), H/32, W/32) of N uint8 RGB frames."""
        return self.session.run(None, {INPUT: self.inputs(frames)})[0]

    def detect_batch(self, frames: Sequence[np.ndarray]) -> list[list[tuple[Box, float]]]:
        """:meth:`detect` of each of N frames (one session run)."""
        import torch  # the evaluation's decode and NMS (module docstring): following mode only

        from twopoint.models.yolov2.decode import decode

        sizes = [(int(f.shape[1]), int(f.shape[0])) for f in frames]
        out = torch.from_numpy(self.raw(frames))
        dets = decode(out, self.region, self.conf_thresh, self.nms_iou, image_size=sizes)
        return [
            [(tuple(b), float(s)) for b, s in zip(d.boxes.tolist(), d.scores.tolist(), strict=True)]
            for d in dets
        ]

    def best(self, rgb: np.ndarray) -> tuple[Box, float] | None:
        """The best-scoring box (x0, y0, x1, y1, pixels of ``rgb``, clipped to it) and its score
        when it exceeds ``conf_thresh``, else None: ``detect(rgb)[0]`` without torch."""
        r = self.region
        head = self.raw([rgb])[0].astype(np.float64)  # (A·(5 + C), H, W)
        _, gh, gw = head.shape
        k = r.coords + 1 + r.classes
        p = head.reshape(r.num, k, gh, gw)
        logits = p[:, r.coords + 1 :]
        if r.softmax:
            e = np.exp(logits - logits.max(axis=1, keepdims=True))
            prob = e / e.sum(axis=1, keepdims=True)
        else:
            prob = _sigmoid(logits)
        scores = _sigmoid(p[:, r.coords])[:, None] * prob  # (A, C, H, W)
        a, _, j, i = np.unravel_index(int(np.argmax(scores)), scores.shape)
        score = float(scores[a, :, j, i].max())
        if not score > self.conf_thresh:
            return None
        aw, ah = r.anchor_pairs[a]
        cx, cy = (i + _sigmoid(p[a, 0, j, i])) / gw, (j + _sigmoid(p[a, 1, j, i])) / gh
        bw, bh = math.exp(p[a, 2, j, i]) * aw / gw, math.exp(p[a, 3, j, i]) * ah / gh
        h_px, w_px = rgb.shape[:2]
        box = (
            min(max((cx - bw / 2) * w_px, 0.0), w_px),
            min(max((cy - bh / 2) * h_px, 0.0), h_px),
            min(max((cx + bw / 2) * w_px, 0.0), w_px),
            min(max((cy + bh / 2) * h_px, 0.0), h_px),
        )
        return box, score

    def detect(self, rgb: np.ndarray) -> list[tuple[Box, float]]:
        """Boxes (x0, y0, x1, y1) in pixels of ``rgb`` (uint8 (H, W, 3)) and scores, best first."""
        return self.detect_batch([rgb])[0]


def _sigmoid(x: Any) -> Any:
    return 1.0 / (1.0 + np.exp(-x))


def read_metadata(path: str | Path, model_name: str | None = None) -> dict[str, str]:
    """:func:`twopoint.models.common.onnx_runtime.read_metadata` (which imports ``onnx`` when
    called: the car's install has none)."""
    from twopoint.models.common.onnx_runtime import read_metadata as read

    return read(path, model_name)


__all__ = ["Box", "DetectorOnnx", "LaneCostOnnx", "read_metadata"]
