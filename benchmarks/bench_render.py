"""Camera render speed on one core: frames per second at 160x128, 320x256, 640x512 (and 1280x1024).

    taskset -c 1 python benchmarks/bench_render.py [--frames 400] [--repeats 3] [--full] [--tilted]

A follow scene on the paper oval (ego at 4 m/s, the lead 2.5 m ahead, 40 Hz poses). ``--tilted``
adds the field world's case at 640x512: the same scene with both cars rolling and pitching
(+-4 deg, the uneven ground's range; the renderer's tilted path), with the field camera's image
effects (blur, gains, vignette) applied band by band as the camera does (``render(...,
post=effects)``: included in the render time; ``effects ms`` is then the post-process of the
finished frame, ``ImageEffects.apply``, timed for comparison and not counted). Render time and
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
from twopoint.config import compose
from twopoint.images import encode_compressed
from twopoint.sim.image_effects import ImageEffects
from twopoint.sim.lighting import Lighting
from twopoint.sim.render import CameraRenderer
from twopoint.sim.tracks import load_track

RESULTS = Path(__file__).resolve().parent / "results" / "render.json"


def _pose(track, s_m: float, tilt_deg: float = 0.0) -> np.ndarray:
    p, h = track.position(s_m), float(track.heading(s_m))
    T = np.eye(4)
    T[:2, :2] = [[np.cos(h), -np.sin(h)], [np.sin(h), np.cos(h)]]
    if tilt_deg:  # roll and pitch of uneven ground: waves of about 8 m and 3 m along the track
        roll = np.radians(tilt_deg * np.sin(2 * np.pi * s_m / 8.0))
        pitch = np.radians(tilt_deg * np.cos(2 * np.pi * s_m / 3.0))
        cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
        Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
        Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
        T[:3, :3] = T[:3, :3] @ Ry @ Rx
    T[:2, 3] = p
    T[2, 3] = 0.095
    return T


def bench(
    width: int, height: int, frames: int, quality: int, tilt_deg: float = 0.0
) -> dict[str, float]:
    """Timings of one resolution: build s, render ms and fps, JPEG ms, combined fps, JPEG kB;
    with ``tilt_deg`` the tilted path and the field camera's image effects (``effects_ms``)."""
    track = load_track("paper_oval")
    t = time.perf_counter()
    model = CameraModel.autorally(width, height)
    renderer = CameraRenderer(track, model, Lighting(), seed=0)
    build_s = time.perf_counter() - t
    effects = None
    if tilt_deg:
        cam_cfg = compose("simulate", ["world=field"]).camera
        effects = ImageEffects(cam_cfg, model, np.random.default_rng(1))
    rng = np.random.default_rng(0)
    s = 4.0 * np.arange(frames + 20) / 40.0
    poses = [(_pose(track, si, tilt_deg), _pose(track, si + 2.5, tilt_deg)) for si in s]
    for ego, lead in poses[:20]:  # warm-up
        renderer.render(ego, [lead], rng)
    post = None
    if effects is not None:  # the same effects as a post-process (timed for comparison)
        post = ImageEffects(effects.cfg, model, np.random.default_rng(1))
    imgs, render_t, jpeg_t, sizes, effects_t = [], [], [], [], []
    for i, (ego, lead) in enumerate(poses[20:]):
        t = time.perf_counter()
        if effects is not None:  # the camera's way: the effects band by band, in the render
            effects.begin(25_000_000 * i, ego)
        img = renderer.render(ego, [lead], rng, post=effects)
        render_t.append(time.perf_counter() - t)
        if post is not None:
            plain = renderer.render(ego, [lead], rng)
            t = time.perf_counter()
            post.apply(plain, 25_000_000 * i, ego)
            effects_t.append(time.perf_counter() - t)
        imgs.append(img)
    for img in imgs:
        t = time.perf_counter()
        sizes.append(len(encode_compressed(img, 0, quality).data))
        jpeg_t.append(time.perf_counter() - t)
    # the median per frame is robust to the preemption spikes of a shared machine; mean as well
    r_med, j_med = float(np.median(render_t)), float(np.median(jpeg_t))
    e_med = float(np.median(effects_t)) if effects_t else 0.0  # (not part of the frame's time)
    return {
        "path": "tilted" if tilt_deg else "level",
        "width": width,
        "height": height,
        "build_s": build_s,
        "render_ms": 1e3 * r_med,
        "render_fps": 1.0 / r_med,
        "render_mean_ms": 1e3 * float(np.mean(render_t)),
        "jpeg_ms": 1e3 * j_med,
        "jpeg_mean_ms": 1e3 * float(np.mean(jpeg_t)),
        "effects_ms": 1e3 * e_med,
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
    ap.add_argument(
        "--tilted",
        type=float,
        nargs="?",
        const=4.0,
        default=0.0,
        metavar="DEG",
        help="also the tilted path + field image effects at 640x512 (roll / pitch amplitude)",
    )
    args = ap.parse_args()
    cv2.setNumThreads(1)
    sizes = [(160, 128, 0.0), (320, 256, 0.0), (640, 512, 0.0)]
    sizes += [(1280, 1024, 0.0)] if args.full else []
    sizes += [(640, 512, args.tilted)] if args.tilted else []
    load = os.getloadavg()[0]
    rows = []
    for w, h, tilt in sizes:  # best of --repeats runs (lowest median render time): shared cores
        runs = [bench(w, h, args.frames, args.quality, tilt) for _ in range(args.repeats)]
        rows.append(min(runs, key=lambda r: r["render_ms"]))
    head = (
        "path",
        "size",
        "render ms",
        "render fps",
        "effects ms",
        "jpeg ms",
        "render+jpeg fps",
        "(mean) fps",
        "jpeg kB",
    )
    print("{:>6} {:>10} {:>10} {:>11} {:>10} {:>8} {:>16} {:>11} {:>8}".format(*head))
    for r in rows:
        print(
            f"{r['path']:>6} {r['width']:>5}x{r['height']:<4} {r['render_ms']:>10.2f} "
            f"{r['render_fps']:>11.0f} {r['effects_ms']:>10.2f} {r['jpeg_ms']:>8.2f} "
            f"{r['render_jpeg_fps']:>16.0f} {r['render_jpeg_mean_fps']:>11.0f} {r['jpeg_kb']:>8.1f}"
        )
    print(
        f"per-frame medians, best of {args.repeats}; (mean) counts every preemption; load {load:.2f}"
    )
    if args.tilted:
        print("tilted: the effects inside the render time; effects ms: the post-process, apart")
    result = {
        "benchmark": "render",
        "scene": "paper_oval follow, lead 2.5 m ahead, 4 m/s, 40 Hz poses",
        "tilted_deg": args.tilted,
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
