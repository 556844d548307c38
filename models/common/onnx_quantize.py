"""Optional int8: static QDQ quantisation of an exported ONNX net, calibrated on recorded frames.

``onnxruntime.quantization.quantize_static`` in QDQ format: weights int8 per output channel,
activations uint8 (the U8S8 pair that x86 CPUs without VNNI run fastest), ranges from the
activations seen on calibration frames (``calibrate``: MinMax by default). The frames go through
the same resize as the runtime (``onnx_export.prepare``), read from the input file's metadata.
The output keeps the input's metadata and adds ``precision`` int8, ``quantization`` (JSON: format,
types, calibration method, frames) and ``int8_max_abs_diff`` (max |int8 − float32| over the
calibration frames). Measured accuracy: docs/deploy.md, "Export and int8".
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import onnx

from twopoint.atomic import write_bytes
from twopoint.errors import TwopointError
from twopoint.models.common.onnx_export import (
    INPUT,
    open_session,
    prepare,
    read_metadata,
    read_run_frames,
    set_metadata,
)

METHODS = ("minmax", "percentile", "entropy")
#: What is quantised: the convolutions (nearly all the FLOPs). Pads, pools, slices and activations
#: stay float: Darknet's maxpool pads with -inf, which would make a calibrated range infinite.
OP_TYPES = ("Conv", "ConvTranspose")


def _frames_of(calib: Sequence[np.ndarray] | str | Path, count: int) -> list[np.ndarray]:
    if isinstance(calib, str | Path):
        return read_run_frames(calib, count)
    frames = list(calib)[:count]
    if not frames:
        raise TwopointError("int8 calibration needs at least one frame (calib=<run dir>)")
    return frames


def _reader(batch: np.ndarray) -> object:
    """A ``CalibrationDataReader`` giving ``batch`` one frame at a time."""
    from onnxruntime.quantization import CalibrationDataReader

    class FrameReader(CalibrationDataReader):  # type: ignore[misc]
        def __init__(self) -> None:
            self._it: Iterator[np.ndarray] = iter(())
            self.rewind()

        def get_next(self) -> dict[str, np.ndarray] | None:
            x = next(self._it, None)
            return None if x is None else {INPUT: x[None]}

        def rewind(self) -> None:
            self._it = iter(batch)

    return FrameReader()


def quantize_int8(
    onnx_in: str | Path,
    onnx_out: str | Path,
    calib_frames: Sequence[np.ndarray] | str | Path,
    count: int = 200,
    calibrate: str = "minmax",
) -> dict[str, str]:
    """Write the int8 QDQ model of ``onnx_in`` (one of ours, float32) to ``onnx_out``.

    ``calib_frames``: uint8 (H, W, 3) RGB frames, or an autolabel run directory whose frames
    (``count`` of them, evenly spaced) are read. Returns the output's metadata.
    """
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    if calibrate not in METHODS:
        raise TwopointError(f"calibrate={calibrate!r}: expected one of {', '.join(METHODS)}")
    src = Path(onnx_in)
    meta = read_metadata(src)
    if meta.get("precision", "float32") != "float32":
        raise TwopointError(f"{src}: already {meta['precision']}; quantise the float32 export")
    spec = json.loads(meta["input_spec"])
    h, w = int(spec["shape"][2]), int(spec["shape"][3])
    frames = _frames_of(calib_frames, count)
    batch = np.stack([prepare(meta["model_name"], f, h, w) for f in frames])
    method = {
        "minmax": CalibrationMethod.MinMax,
        "percentile": CalibrationMethod.Percentile,
        "entropy": CalibrationMethod.Entropy,
    }[calibrate]
    with tempfile.TemporaryDirectory(prefix="twopoint_int8_") as tmp:
        pre, q = Path(tmp) / "pre.onnx", Path(tmp) / "int8.onnx"
        quant_pre_process(str(src), str(pre), skip_symbolic_shape=True)
        quantize_static(
            str(pre),
            str(q),
            _reader(batch),  # type: ignore[arg-type]
            quant_format=QuantFormat.QDQ,
            per_channel=True,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            calibrate_method=method,
            op_types_to_quantize=list(OP_TYPES),
        )
        proto = onnx.load(str(q))
    diff = _max_diff(src, proto.SerializeToString(), batch)
    quant = {
        "format": "QDQ",
        "activations": "uint8",
        "weights": "int8 per channel",
        "calibration": calibrate,
        "calibration_frames": len(batch),
    }
    new = {**meta, "precision": "int8", "quantization": json.dumps(quant)}
    new["int8_max_abs_diff"] = f"{diff:.3e}"
    set_metadata(proto, new)
    onnx.checker.check_model(proto)
    write_bytes(onnx_out, proto.SerializeToString())
    return new


def _max_diff(fp32: Path, int8: bytes, batch: np.ndarray) -> float:
    """max |int8 − float32| of the outputs over ``batch``, one frame at a time."""
    a, b = open_session(fp32), open_session(int8)
    worst = 0.0
    for x in batch:
        ya = a.run(None, {INPUT: x[None]})[0]
        yb = b.run(None, {INPUT: x[None]})[0]
        worst = max(worst, float(np.abs(ya - yb).max()))
    return worst


__all__ = ["METHODS", "quantize_int8"]
