"""The runtime's side of the ONNX contract (``onnx_export``'s docstring): the input's name and
sizes, a frame made into the input, the onnxruntime session, the metadata check.

Imports numpy, opencv and onnxruntime only, so the runtime runs on a car without the training
stack. The detector's input is torchvision's antialiased bilinear resize (what its training data
module applies to uint8 frames), written here with numpy: :func:`antialiased_resize`, tested against
torchvision to within one grey level (tests/deploy/test_onnx_export.py).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from twopoint.errors import TwopointError

INPUT = "image"
OUTPUTS = {"lanecost": "cost", "yolov2": "region"}
MODEL_NAMES = tuple(OUTPUTS)
LANE_HW = (128, 160)  # rows, columns of the lane net's input and output


# ----- frames -> the input -------------------------------------------------------------------------
def prepare(model_name: str, rgb: np.ndarray, height: int, width: int) -> np.ndarray:
    """float32 (3, height, width) RGB in [0, 1] of a uint8 (H, W, 3) RGB frame of any size,
    resized as ``model_name`` was trained (module docstring)."""
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise TwopointError(f"expected a uint8 (H, W, 3) RGB frame, got {rgb.dtype} {rgb.shape}")
    if model_name == "lanecost":
        img = rgb
        if img.shape[:2] != (height, width):
            img = cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA)
    elif model_name == "yolov2":
        img = antialiased_resize(rgb, height, width)
    else:
        raise TwopointError(f"model_name={model_name!r}: expected one of {', '.join(MODEL_NAMES)}")
    return np.ascontiguousarray(img.transpose(2, 0, 1), dtype=np.float32) / np.float32(255.0)


_WEIGHTS: dict[tuple[int, int], Any] = {}


def _aa_weights(n_in: int, n_out: int) -> Any:
    """The (n_out, n_in) sparse matrix of an antialiased linear resize from ``n_in`` to ``n_out``
    samples: half-pixel centres; when shrinking, the triangle is stretched to the scale, and cut
    and renormalised at the ends (PIL's and torch's ``antialias=True``)."""
    key = (n_in, n_out)
    if key not in _WEIGHTS:
        from scipy import sparse

        scale = n_in / n_out
        support = max(scale, 1.0)  # the triangle's half width, input samples
        centre = (np.arange(n_out) + 0.5) * scale
        lo = np.maximum((centre - support + 0.5).astype(int), 0)
        hi = np.minimum((centre + support + 0.5).astype(int), n_in)
        idx = lo[:, None] + np.arange(int((hi - lo).max()))[None, :]
        w = np.maximum(0.0, 1.0 - np.abs((idx - centre[:, None] + 0.5) / support))
        w[idx >= hi[:, None]] = 0.0
        w /= w.sum(axis=1, keepdims=True)
        rows = np.broadcast_to(np.arange(n_out)[:, None], idx.shape)
        keep = w > 0
        _WEIGHTS[key] = sparse.csr_matrix(
            (w[keep].astype(np.float32), (rows[keep], idx[keep])), shape=(n_out, n_in)
        )
    return _WEIGHTS[key]


def antialiased_resize(rgb: np.ndarray, height: int, width: int) -> np.ndarray:
    """uint8 (height, width, C) of a uint8 (H, W, C) image by antialiased bilinear resampling,
    rows then columns, rounded to the nearest level (torchvision's ``resize(antialias=True)`` of a
    uint8 tensor, to within one level: torch computes in fixed point)."""
    h, w, c = rgb.shape
    if (h, w) == (height, width):
        return rgb
    rows = _aa_weights(h, height) @ rgb.reshape(h, w * c).astype(np.float32)  # (height, W*C)
    cols = rows.reshape(height, w, c).transpose(1, 0, 2).reshape(w, height * c)
    out = (_aa_weights(w, width) @ cols).reshape(width, height, c).transpose(1, 0, 2)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


# ----- onnxruntime --------------------------------------------------------------------------------
def session_options(threads: int = 1) -> Any:
    """The runtime's onnxruntime options: ``threads`` intra-op, one inter-op, sequential, all
    graph optimisations."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = int(threads)
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.log_severity_level = 3  # errors only
    return so


def open_session(model: str | Path | bytes, threads: int = 1) -> Any:
    """An onnxruntime CPU session of a path or serialised model with :func:`session_options`."""
    import onnxruntime as ort

    src = model if isinstance(model, bytes) else str(model)
    return ort.InferenceSession(
        src, sess_options=session_options(threads), providers=["CPUExecutionProvider"]
    )


def check_metadata(path: Path, meta: dict[str, str], want: str | None) -> dict[str, str]:
    """``meta`` if it is an export of ours (of model ``want`` when given); else TwopointError."""
    name = meta.get("model_name")
    if name not in MODEL_NAMES:
        raise TwopointError(f"{path}: not a twopoint ONNX export (no model_name lanecost|yolov2)")
    if want is not None and name != want:
        raise TwopointError(f"{path}: a {name} ONNX model, not {want}")
    return meta


def read_metadata(path: str | Path, model_name: str | None = None) -> dict[str, str]:
    """The ``metadata_props`` of one of our ONNX files; TwopointError (one line naming the file)
    if it is missing, not ONNX, not ours, or (``model_name`` given) of the other model."""
    import onnx

    p = Path(path)
    if not p.is_file():
        raise TwopointError(f"{p}: no such ONNX file")
    try:
        proto = onnx.load(str(p), load_external_data=False)
    except Exception as exc:  # protobuf's DecodeError and friends: any failure means "not ONNX"
        raise TwopointError(f"{p}: not an ONNX model ({type(exc).__name__})") from None
    return check_metadata(p, {m.key: m.value for m in proto.metadata_props}, model_name)
