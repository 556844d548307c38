"""YOLOv2 and YOLOv2-tiny CPU inference speed (torch): frames per second at the training size.

    python benchmarks/bench_yolov2.py [--frames 20] [--repeats 3] [--sizes 320x256 416x416]
        [--threads 1 2] [--nets yolov2-voc yolov2-tiny-voc]

Both nets re-headed to one class (the AutoRally car), random weights (speed does not depend on
them), eval mode, ``torch.inference_mode``, batch 1, float32; the time is the forward pass alone
(decoding and NMS are timed separately, ``decode ms``, on the same output). Per-frame medians, the
best of ``--repeats`` runs (the cores are shared). The default size is the training size, 320x256
(the camera's 5:4); 416x416 is the paper's. Prints a table and writes benchmarks/results/yolov2.json
(atomically). The paper's detector ran at 13 Hz on the car's GPU.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch

from twopoint.atomic import write_json
from twopoint.models.yolov2.darknet import build_darknet
from twopoint.models.yolov2.decode import decode
from twopoint.models.yolov2.weights import value_count

RESULTS = Path(__file__).resolve().parent / "results" / "yolov2.json"


def bench(
    name: str, width: int, height: int, threads: int, frames: int
) -> dict[str, float | str | int]:
    """One net at one size and thread count: forward ms and fps, decode ms, parameter counts."""
    torch.set_num_threads(threads)
    net = build_darknet(name, width, height, classes=1).eval()
    x = torch.rand(1, 3, height, width, generator=torch.Generator().manual_seed(0))
    times, dec = [], []
    with torch.inference_mode():
        for _ in range(3):  # warm-up
            net(x)
        for _ in range(frames):
            t = time.perf_counter()
            y = net(x)
            times.append(time.perf_counter() - t)
            t = time.perf_counter()
            decode(y, net.region)
            dec.append(time.perf_counter() - t)
    ms = 1e3 * float(np.median(times))
    return {
        "net": name,
        "width": width,
        "height": height,
        "threads": threads,
        "forward_ms": ms,
        "fps": 1e3 / ms,
        "mean_fps": 1.0 / float(np.mean(times)),
        "decode_ms": 1e3 * float(np.median(dec)),
        "darknet_weights": value_count(net.cfg),
        "torch_parameters": sum(p.numel() for p in net.parameters()),
    }


def _size(s: str) -> tuple[int, int]:
    w, h = s.lower().split("x")
    return int(w), int(h)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3, help="runs per case; the best is kept")
    ap.add_argument("--sizes", nargs="+", default=["320x256"], help="WxH, multiples of 32")
    ap.add_argument("--threads", nargs="+", type=int, default=[1, 2])
    ap.add_argument("--nets", nargs="+", default=["yolov2-voc", "yolov2-tiny-voc"])
    args = ap.parse_args()
    load = os.getloadavg()[0]
    rows = []
    for name in args.nets:
        for size in args.sizes:
            w, h = _size(size)
            for th in args.threads:
                runs = [bench(name, w, h, th, args.frames) for _ in range(args.repeats)]
                rows.append(min(runs, key=lambda r: float(r["forward_ms"])))
    head = ("net", "size", "threads", "forward ms", "fps", "(mean) fps", "decode ms")
    print("{:>16} {:>9} {:>7} {:>10} {:>7} {:>10} {:>9}".format(*head))
    for r in rows:
        print(
            f"{r['net']:>16} {r['width']:>4}x{r['height']:<4} {r['threads']:>7} "
            f"{r['forward_ms']:>10.1f} {r['fps']:>7.2f} {r['mean_fps']:>10.2f} {r['decode_ms']:>9.2f}"
        )
    print(f"per-frame medians, best of {args.repeats}; batch 1, float32; load {load:.2f}")
    result = {
        "benchmark": "yolov2",
        "what": "torch CPU inference, one-class heads, batch 1, float32, forward pass only",
        "frames": args.frames,
        "repeats": args.repeats,
        "load_average_1min": load,
        "cpu_affinity": sorted(os.sched_getaffinity(0)),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "machine": platform.processor() or platform.machine(),
        "results": rows,
    }
    write_json(RESULTS, result)
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
