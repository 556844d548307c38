"""Camera render speed on one core: frames per second at 160x128, 320x256, 640x512 (and 1280x1024).

    taskset -c 1 python benchmarks/bench_render.py [--frames 400] [--repeats 3] [--full]

A follow scene on the paper oval (ego at 4 m/s, the lead 2.5 m ahead, 40 Hz poses). Render time and
JPEG encode time (quality 90, into a sensor_msgs/CompressedImage) are measured separately, per frame
(medians, and means). OpenCV runs single-threaded. The sim needs render + encode >= 200 frames/s at 640x512 for 5x real time
at 40 Hz. Prints a table and writes benchmarks/results/render.json (atomically).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import cv2
import numpy as np

from twopoint.atomic import write_json
from twopoint.camera import CameraModel
from twopoint.images import encode_compressed
from twopoint.sim.lighting import Lighting
from twopoint.sim.render import CameraRenderer
from twopoint.sim.tracks import load_track

RESULTS = Path(__file__).resolve().parent / "results" / "render.json"


def _pose(track, s_m: float) -> np.ndarray:
    p, h = track.position(s_m), float(track.heading(s_m))
    T = np.eye(4)
    T[:2, :2] = [[np.cos(h), -np.sin(h)], [np.sin(h), np.cos(h)]]
    T[:2, 3] = p
    T[2, 3] = 0.095
    return T


def bench(width: int, height: int, frames: int, quality: int) -> dict[str, float]:
    """Timings of one resolution: build s, render ms and fps, JPEG ms, combined fps, JPEG kB."""
    track = load_track("paper_oval")
    t = time.perf_counter()
    renderer = CameraRenderer(track, CameraModel.autorally(width, height), Lighting(), seed=0)
    build_s = time.perf_counter() - t
    rng = np.random.default_rng(0)
    s = 4.0 * np.arange(frames + 20) / 40.0
    poses = [(_pose(track, si), _pose(track, si + 2.5)) for si in s]
    for ego, lead in poses[:20]:  # warm-up
        renderer.render(ego, [lead], rng)
    imgs, render_t, jpeg_t, sizes = [], [], [], []
    for ego, lead in poses[20:]:
        t = time.perf_counter()
        imgs.append(renderer.render(ego, [lead], rng))
        render_t.append(time.perf_counter() - t)
    for img in imgs:
        t = time.perf_counter()
        sizes.append(len(encode_compressed(img, 0, quality).data))
        jpeg_t.append(time.perf_counter() - t)
    # the median per frame is robust to the preemption spikes of a shared machine; mean as well
    r_med, j_med = float(np.median(render_t)), float(np.median(jpeg_t))
    return {
        "width": width,
        "height": height,
        "build_s": build_s,
        "render_ms": 1e3 * r_med,
        "render_fps": 1.0 / r_med,
        "render_mean_ms": 1e3 * float(np.mean(render_t)),
        "jpeg_ms": 1e3 * j_med,
        "jpeg_mean_ms": 1e3 * float(np.mean(jpeg_t)),
        "render_jpeg_fps": 1.0 / (r_med + j_med),
        "render_jpeg_mean_fps": 1.0 / (float(np.mean(render_t)) + float(np.mean(jpeg_t))),
        "jpeg_kb": float(np.mean(sizes)) / 1024.0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--quality", type=int, default=90)
    ap.add_argument("--full", action="store_true", help="also 1280x1024")
    ap.add_argument("--repeats", type=int, default=3, help="runs per size; the best is kept")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    sizes = [(160, 128), (320, 256), (640, 512)] + ([(1280, 1024)] if args.full else [])
    load = os.getloadavg()[0]
    rows = []
    for w, h in sizes:  # best of --repeats runs (lowest median render time): the cores are shared
        runs = [bench(w, h, args.frames, args.quality) for _ in range(args.repeats)]
        rows.append(min(runs, key=lambda r: r["render_ms"]))
    head = (
        "size",
        "render ms",
        "render fps",
        "jpeg ms",
        "render+jpeg fps",
        "(mean) fps",
        "jpeg kB",
    )
    print("{:>10} {:>10} {:>11} {:>8} {:>16} {:>11} {:>8}".format(*head))
    for r in rows:
        print(
            f"{r['width']:>5}x{r['height']:<4} {r['render_ms']:>10.2f} {r['render_fps']:>11.0f} "
            f"{r['jpeg_ms']:>8.2f} {r['render_jpeg_fps']:>16.0f} {r['render_jpeg_mean_fps']:>11.0f} "
            f"{r['jpeg_kb']:>8.1f}"
        )
    print(
        f"per-frame medians, best of {args.repeats}; (mean) counts every preemption; load {load:.2f}"
    )
    result = {
        "benchmark": "render",
        "scene": "paper_oval follow, lead 2.5 m ahead, 4 m/s, 40 Hz poses",
        "frames": args.frames,
        "repeats": args.repeats,
        "load_average_1min": load,
        "jpeg_quality": args.quality,
        "cpu_affinity": sorted(os.sched_getaffinity(0)),
        "opencv_threads": cv2.getNumThreads(),
        "opencv": cv2.__version__,
        "numpy": np.__version__,
        "machine": platform.processor() or platform.machine(),
        "results": rows,
    }
    write_json(RESULTS, result)
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
