"""The runtime a bundle describes: its networks in onnxruntime, its controller, its camera."""

from __future__ import annotations

from twopoint.control.stack import build_controller
from twopoint.deploy.bundle import load_bundle
from twopoint.deploy.config import MODES
from twopoint.deploy.onnx_models import DetectorOnnx, LaneCostOnnx
from twopoint.deploy.runtime import VisionRuntime
from twopoint.deploy.tracking import FILTERS
from twopoint.errors import TwopointError


def runtime_from_bundle(
    bundle: str,
    mode: str,
    speed_mps: float,
    threads: int = 1,
    detector_inline: bool = True,
    motion: str | None = None,
    feature_filter: str = "",
) -> VisionRuntime:
    """The on-vehicle runtime of ``bundle`` (verified first) in ``mode`` at ``speed_mps``.

    The car runs what the bundle's vehicle.yaml says (controller, car stack, runtime); only the
    mode, the speed target, the thread count, inline detection and (if given) the motion source
    of the latency compensation (``runtime.motion``) and ``runtime.features.filter`` (track |
    none) are the caller's.
    """
    if mode not in MODES:
        raise TwopointError(f"mode={mode}: expected one of {', '.join(MODES)}")
    b = load_bundle(bundle)
    veh = b.vehicle
    rt = veh.runtime
    if feature_filter:
        if feature_filter not in FILTERS:
            raise TwopointError(f"filter={feature_filter}: expected one of {', '.join(FILTERS)}")
        rt.features.filter = feature_filter
    rt.mode, rt.speed_mps, rt.threads, rt.detector_async = (
        mode,
        speed_mps,
        threads,
        not detector_inline,
    )
    if motion is not None:
        rt.motion = motion
    if mode == "follow" and b.detector_onnx is None:
        raise TwopointError(f"bundle={bundle}: mode=follow needs a detector.onnx in the bundle")
    lane = LaneCostOnnx(b.lanecost_onnx, threads=threads)
    det = None
    if mode == "follow":
        assert b.detector_onnx is not None
        det = DetectorOnnx(
            b.detector_onnx,
            threads=threads,
            conf_thresh=rt.detection.min_confidence,
            nms_iou=rt.nms_iou,
        )
    controller = build_controller(veh.controller, veh.car, speed_mps)
    return VisionRuntime(veh, controller, lane, b.camera, det, net_camera=b.net_camera)
