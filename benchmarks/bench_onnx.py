"""The exported nets in onnxruntime on the CPU: latency per inference, batch 1, and int8 accuracy.

    python benchmarks/bench_onnx.py [--threads 1 2] [--seconds 8] [--cases lane tiny416 ...]
    python benchmarks/bench_onnx.py --accuracy --lane-ckpt <ckpt> --det-ckpt <ckpt>
        --lane-run <held-out run> --det-runs <held-out runs> --lane-calib <run> --det-calib <run>

Speed: each net is built with seeded random weights (the speed does not depend on them),
exported by ``twopoint.models.common.onnx_export`` (parity checked on noise frames) and run in
the runtime's session (``session_options``: intra-op ``threads``, one inter-op, sequential, all
graph optimisations). ``infer`` is ``session.run`` on a prepared (1, 3, H, W) input: p50, p99 and
frames/s = 1000 / p50. ``e2e`` is the wrapper's call on a 640x512 uint8 RGB frame (resize,
session, for the detector decode + NMS; torch at one thread): its p50. Cases: ``lane`` (the lane
net), ``tiny416`` / ``tiny160`` (YOLOv2-tiny, one class, 416x416 and the trained 160x128),
``voc416`` (yolov2-voc, one class), each also ``*_int8`` (static QDQ, calibrated on noise).
Goals: lane >= 200 Hz, tiny >= 30 Hz, voc >= 13 Hz. Writes benchmarks/results/onnx.json.

Accuracy (``--accuracy``): the trained checkpoints exported (parity on the held-out frames) and
quantised (calibrated on a training run), float32 against int8 on held-out runs: the lane net's
score (1 − L1) and θ errors (``lanecost.features.point_errors``) on the first ``--frames`` frames,
the detector's recall, precision, IoU, AP50 (``yolov2.metrics.evaluate``). Writes
benchmarks/results/onnx_int8.json.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import onnxruntime as ort
import torch

from twopoint.atomic import write_json
from twopoint.deploy.onnx_models import DetectorOnnx, LaneCostOnnx
from twopoint.models.common.onnx_export import (
    INPUT,
    export_onnx,
    open_session,
    prepare,
    random_frames,
)
from twopoint.models.common.onnx_quantize import quantize_int8
from twopoint.models.lanecost.model import LaneCostNet
from twopoint.models.yolov2.darknet import build_darknet

RESULTS = Path(__file__).resolve().parent / "results"
CASES = {  # name: (model, cfg, width, height, goal Hz)
    "lane": ("lanecost", None, 160, 128, 200.0),
    "tiny416": ("yolov2", "yolov2-tiny-voc", 416, 416, 30.0),
    "tiny160": ("yolov2", "yolov2-tiny-voc", 160, 128, 30.0),
    "voc416": ("yolov2", "yolov2-voc", 416, 416, 13.0),
}


def _net(case: str) -> torch.nn.Module:
    model, cfg, w, h, _ = CASES[case]
    torch.manual_seed(0)
    return LaneCostNet() if model == "lanecost" else build_darknet(cfg, w, h, classes=1)


def _times(
    fn: Callable[[], object], seconds: float, warmup: int = 5, most: int = 2000
) -> np.ndarray:
    """Seconds per call of ``fn``: at least 20 calls, then until ``seconds`` or ``most`` calls."""
    for _ in range(warmup):
        fn()
    out: list[float] = []
    t_end = time.perf_counter() + seconds
    while len(out) < 20 or (time.perf_counter() < t_end and len(out) < most):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return np.array(out)


def bench(path: Path, case: str, precision: str, threads: int, seconds: float) -> dict[str, Any]:
    """One exported file at one thread count: infer p50/p99 ms and fps, wrapper e2e p50 ms."""
    model, _, w, h, goal = CASES[case]
    sess = open_session(path, threads)
    frame = random_frames(256, 320, 1, seed=1)[0]  # 512x640 RGB, the corpus camera's size
    x = prepare(model, frame, h, w)[None]
    t = _times(lambda: sess.run(None, {INPUT: x}), seconds)
    wrap: Any = LaneCostOnnx(path, threads) if model == "lanecost" else DetectorOnnx(path, threads)
    call = wrap.predict if model == "lanecost" else wrap.detect
    e2e = _times(lambda: call(frame), seconds / 2)
    p50 = 1e3 * float(np.median(t))
    return {
        "case": case,
        "model": model,
        "precision": precision,
        "width": w,
        "height": h,
        "threads": threads,
        "infer_p50_ms": p50,
        "infer_p99_ms": 1e3 * float(np.percentile(t, 99)),
        "fps": 1e3 / p50,
        "e2e_p50_ms": 1e3 * float(np.median(e2e)),
        "calls": len(t),
        "goal_hz": goal,
        "meets_goal": 1e3 / p50 >= goal,
        "file_mb": path.stat().st_size / 1e6,
    }


def speed(args: argparse.Namespace) -> None:
    torch.set_num_threads(1)  # the wrappers' resize and decode
    load0 = os.getloadavg()
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_onnx_") as tmp:
        for case in args.cases:
            model, _, w, h, _ = CASES[case]
            fp32 = Path(tmp) / f"{case}.onnx"
            export_onnx(_net(case), fp32, random_frames(h, w, 2))
            files = [("fp32", fp32)]
            if not args.no_int8:
                q = Path(tmp) / f"{case}_int8.onnx"
                quantize_int8(fp32, q, random_frames(h, w, 8, seed=2))
                files.append(("int8", q))
            for precision, path in files:
                for th in args.threads:
                    rows.append(bench(path, case, precision, th, args.seconds))
                    _print_row(rows[-1])
    load1 = os.getloadavg()
    print(
        f"batch 1; p50/p99 per inference; e2e = wrapper on a 640x512 frame; "
        f"load average (1, 5, 15 min) before {_load(load0)}, after {_load(load1)} on "
        f"{os.cpu_count()} cores"
    )
    result = {
        "benchmark": "onnx",
        "what": "onnxruntime CPU inference of the exported nets, random weights, batch 1",
        "load_average_before": list(load0),
        "load_average_after": list(load1),
        "cpu_affinity": sorted(os.sched_getaffinity(0)),
        "cpu_count": os.cpu_count(),
        "onnxruntime": ort.__version__,
        "torch": torch.__version__,
        "machine": platform.processor() or platform.machine(),
        "results": rows,
    }
    write_json(RESULTS / "onnx.json", result)
    print(f"wrote {RESULTS / 'onnx.json'}")


HEAD = ("case", "size", "prec", "thr", "p50 ms", "p99 ms", "fps", "e2e ms", "goal")


def _print_row(r: dict[str, Any]) -> None:
    if not getattr(_print_row, "headed", False):
        print("{:>8} {:>9} {:>5} {:>3} {:>7} {:>7} {:>7} {:>7} {:>6}".format(*HEAD))
        _print_row.headed = True  # type: ignore[attr-defined]
    ok = "met" if r["meets_goal"] else "MISSED"
    print(
        f"{r['case']:>8} {r['width']:>4}x{r['height']:<4} {r['precision']:>5} {r['threads']:>3} "
        f"{r['infer_p50_ms']:>7.2f} {r['infer_p99_ms']:>7.2f} {r['fps']:>7.1f} "
        f"{r['e2e_p50_ms']:>7.2f} {ok:>6}",
        flush=True,
    )


def _load(v: tuple[float, float, float]) -> str:
    return "/".join(f"{x:.2f}" for x in v)


# ----- int8 accuracy on held-out runs ------------------------------------------------------------
def _rgb(path: Path) -> np.ndarray:
    return np.ascontiguousarray(cv2.imread(str(path), cv2.IMREAD_COLOR)[..., ::-1])


def _export_ckpt(ckpt: str, out: Path, frames: list[np.ndarray]) -> Any:
    """A checkpoint's module built from its hyper-parameters, exported with parity on ``frames``."""
    from twopoint.models.common.checkpoints import load_checkpoint

    c = load_checkpoint(ckpt)
    hp = dict(c["hyper_parameters"])
    if hp["model_name"] == "lanecost":
        from twopoint.models.lanecost.module import LaneCostModule

        m: Any = LaneCostModule(net=hp["net"])
    else:
        from twopoint.models.yolov2.module import YoloV2Module

        m = YoloV2Module(**{k: v for k, v in hp.items() if k != "init_weights"})
    m.load_state_dict(c["state_dict"])
    return export_onnx(m.eval(), out, frames, hparams=hp)


def lane_accuracy(args: argparse.Namespace, tmp: Path) -> dict[str, Any]:
    from twopoint.models.common.onnx_export import read_run_frames
    from twopoint.models.lanecost.data import _pairs, decode_costmap
    from twopoint.models.lanecost.features import point_errors

    pairs = _pairs(Path(args.lane_run))[: args.frames]
    frames = [_rgb(f) for _, f, _ in pairs]
    label = np.stack([decode_costmap(c) for _, _, c in pairs]).astype(np.float32) / 65535.0
    fp32 = tmp / "lane.onnx"
    exp = _export_ckpt(args.lane_ckpt, fp32, frames[:: max(1, len(frames) // 16)])
    q = tmp / "lane.int8.onnx"
    quantize_int8(fp32, q, read_run_frames(args.lane_calib, args.calib_frames))
    out: dict[str, Any] = {"run": args.lane_run, "frames": len(frames), "parity": exp.metadata}
    maps = {}
    for prec, path in (("fp32", fp32), ("int8", q)):
        m = LaneCostOnnx(path)
        pred = np.concatenate(
            [m.predict_batch(frames[i : i + 50]) for i in range(0, len(frames), 50)]
        )
        maps[prec] = pred
        e = point_errors(torch.from_numpy(pred)[:, None], torch.from_numpy(label)[:, None])
        row = {"score": 1.0 - float(np.abs(pred - label).mean())}
        for k in ("theta_near_deg", "theta_far_deg"):
            row[f"{k}_median"] = float(e[k].median())
            row[f"{k}_mean"] = float(e[k].double().mean())
        out[prec] = row
    d = np.abs(maps["int8"] - maps["fp32"])
    out["int8_vs_fp32"] = {"mean_abs": float(d.mean()), "max_abs": float(d.max())}
    return out


def det_accuracy(args: argparse.Namespace, tmp: Path) -> dict[str, Any]:
    from twopoint.models.common.onnx_export import read_run_frames
    from twopoint.models.yolov2.data import load_run
    from twopoint.models.yolov2.decode import Detections
    from twopoint.models.yolov2.metrics import evaluate

    frs = [f for run in args.det_runs for f in load_run(Path(run))[: args.frames]]
    frames = [_rgb(f.path) for f in frs]
    gts = [torch.tensor(f.boxes, dtype=torch.float32).reshape(-1, 4) for f in frs]
    sizes = [(f.width, f.height) for f in frs]
    fp32 = tmp / "det.onnx"
    exp = _export_ckpt(args.det_ckpt, fp32, frames[:: max(1, len(frames) // 16)])
    q = tmp / "det.int8.onnx"
    quantize_int8(fp32, q, read_run_frames(args.det_calib, args.calib_frames))
    out: dict[str, Any] = {"runs": args.det_runs, "frames": len(frames), "parity": exp.metadata}
    for prec, path in (("fp32", fp32), ("int8", q)):
        d = DetectorOnnx(path)  # conf 0.15 (the paper), NMS 0.3 (docs/yolov2.md)
        dets = []
        for im in frames:
            r = d.detect(im)
            b = torch.tensor([x[0] for x in r], dtype=torch.float32).reshape(-1, 4)
            s = torch.tensor([x[1] for x in r], dtype=torch.float32)
            dets.append(Detections(b, s, torch.zeros(len(s), dtype=torch.long)))
        m = evaluate(dets, gts, sizes)
        out[prec] = {k: float(getattr(m, k)) for k in ("recall", "precision", "iou", "ap50", "ap")}
    return out


def accuracy(args: argparse.Namespace) -> None:
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory(prefix="bench_onnx_acc_") as t:
        tmp = Path(t)
        res: dict[str, Any] = {"benchmark": "onnx_int8", "load_average": list(os.getloadavg())}
        res["lanecost"] = lane_accuracy(args, tmp)
        res["yolov2"] = det_accuracy(args, tmp)
    lane, det = res["lanecost"], res["yolov2"]
    print(f"lane net, {lane['frames']} frames of {lane['run']}:")
    print(
        f"{'':>6} {'score':>8} {'θnear med':>10} {'θnear mean':>11} {'θfar med':>9} {'θfar mean':>10}"
    )
    for p in ("fp32", "int8"):
        r = lane[p]
        print(
            f"{p:>6} {r['score']:>8.4f} {r['theta_near_deg_median']:>10.3f} "
            f"{r['theta_near_deg_mean']:>11.3f} {r['theta_far_deg_median']:>9.3f} "
            f"{r['theta_far_deg_mean']:>10.3f}"
        )
    print(
        f"  int8 - fp32 cost: mean {lane['int8_vs_fp32']['mean_abs']:.4f}, max {lane['int8_vs_fp32']['max_abs']:.4f}"
    )
    print(f"detector, {det['frames']} frames of {', '.join(Path(r).name for r in det['runs'])}:")
    print(f"{'':>6} {'recall':>7} {'precision':>9} {'IoU':>6} {'AP50':>6} {'AP':>6}")
    for p in ("fp32", "int8"):
        r = det[p]
        print(
            f"{p:>6} {r['recall']:>7.4f} {r['precision']:>9.4f} {r['iou']:>6.3f} "
            f"{r['ap50']:>6.3f} {r['ap']:>6.3f}"
        )
    write_json(RESULTS / "onnx_int8.json", res)
    print(f"wrote {RESULTS / 'onnx_int8.json'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", nargs="+", type=int, default=[1, 2])
    ap.add_argument("--seconds", type=float, default=8.0, help="timing per case and thread count")
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--no-int8", action="store_true", help="float32 only")
    ap.add_argument("--accuracy", action="store_true", help="int8 vs float32 on held-out runs")
    ap.add_argument("--lane-ckpt")
    ap.add_argument("--det-ckpt")
    ap.add_argument("--lane-run", help="held-out lane run (frames/, costmaps/)")
    ap.add_argument("--det-runs", nargs="+", help="held-out box runs (boxes.json)")
    ap.add_argument("--lane-calib", help="a training run to calibrate the lane net on")
    ap.add_argument("--det-calib", help="a training run to calibrate the detector on")
    ap.add_argument("--frames", type=int, default=1000, help="first frames of each held-out run")
    ap.add_argument("--calib-frames", type=int, default=200)
    args = ap.parse_args()
    accuracy(args) if args.accuracy else speed(args)


if __name__ == "__main__":
    main()
