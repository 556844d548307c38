"""What each appearance factor of issue 20's second part costs, one OpenCV thread: a ground
factor the build of paper_oval's ground texture (50 texels/m, once per run) with it alone against
the clean build; a frame factor (sim/frame_factors.py) a 640 x 512 frame: the rolling shutter
while turning, the glare with the sun in view, the lens dirt, the dust behind a leading car 3 m
ahead at 4 m/s (to and fro); each alone, then all four.

    taskset -c 1 python benchmarks/bench_appearance_factors.py \
        --json benchmarks/results/appearance_factors.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from pathlib import Path

import cv2
import numpy as np

from twopoint.camera import CameraModel
from twopoint.poses import planar_matrix
from twopoint.sim.appearance import (
    AppearanceConfig,
    DustConfig,
    EdgesConfig,
    GlareConfig,
    GravelConfig,
    LeavesConfig,
    LensDirtConfig,
    RollingShutterConfig,
    WetDryConfig,
)
from twopoint.sim.frame_factors import FrameFactors
from twopoint.sim.lighting import Lighting
from twopoint.sim.render import CameraRenderer
from twopoint.sim.texture import build_ground_texture
from twopoint.sim.tracks import load_track

DT_NS = 25_000_000  # 40 Hz


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--builds", type=int, default=3, help="texture builds per row (fastest kept)")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    cv2.setNumThreads(1)
    track = load_track("paper_oval")
    ground = {
        "clean": AppearanceConfig(),
        "edges (grass 0.4 m, dirt 0.4 m)": AppearanceConfig(
            edges=EdgesConfig(grass_m=0.4, dirt_m=0.4)
        ),
        "wet_dry (0.3 / 0.2)": AppearanceConfig(wet_dry=WetDryConfig(wet_cover=0.3, dry_cover=0.2)),
        "gravel (cover 0.12, 2 stones/m2)": AppearanceConfig(
            gravel=GravelConfig(cover=0.12, stones_per_m2=2.0)
        ),
        "leaves (3/m2)": AppearanceConfig(leaves=LeavesConfig(per_m2=3.0)),
    }
    builds = []
    for name, cfg in ground.items():
        best = math.inf
        for _ in range(a.builds):
            t0 = time.perf_counter()
            build_ground_texture(
                track, Lighting(), 0, appearance=cfg, appearance_rng=np.random.default_rng(1)
            )
            best = min(best, time.perf_counter() - t0)
        builds.append({"ground": name, "texture_build_s": round(best, 3)})
        print(f"{name:34s} {best:7.3f} s")
    cam = CameraModel.autorally()
    s0 = 10.0

    def pose(s: float) -> np.ndarray:
        xy = track.position(s)
        return planar_matrix(float(xy[0]), float(xy[1]), float(track.heading(s)))

    light = Lighting(sun_azimuth_rad=float(track.heading(s0)) + 0.2, sun_elevation_rad=0.15)
    renderer = CameraRenderer(track, cam, light, seed=0)
    me = pose(s0)
    lead = [pose(s0 + 3.0 + 0.1 * (k % 2)) for k in range(a.frames + 1)]  # 4 m/s to and fro
    frame = renderer.render(me, [lead[0]], np.random.default_rng(0))
    cases = {
        "rolling_shutter": AppearanceConfig(rolling_shutter=RollingShutterConfig(readout_s=0.03)),
        "glare": AppearanceConfig(glare=GlareConfig(strength=0.8)),
        "lens_dirt (5 blobs)": AppearanceConfig(lens_dirt=LensDirtConfig(blobs=5)),
        "dust": AppearanceConfig(dust=DustConfig(opacity=0.6)),
    }
    cases["all four"] = AppearanceConfig(
        rolling_shutter=cases["rolling_shutter"].rolling_shutter,
        glare=cases["glare"].glare,
        lens_dirt=cases["lens_dirt (5 blobs)"].lens_dirt,
        dust=cases["dust"].dust,
    )
    yaw0 = math.atan2(me[1, 0], me[0, 0])
    rows = []
    for name, cfg in cases.items():
        ff = FrameFactors(cfg, cam, light, np.random.default_rng(1))
        elapsed = 0.0
        for k in range(a.frames + 1):
            # the car turning at 1 rad/s on the spot (to and fro)
            T = planar_matrix(me[0, 3], me[1, 3], yaw0 + (k % 2) * 0.025)
            img = frame.copy()
            t0 = time.perf_counter()
            ff.apply(img, k * DT_NS, T, [lead[k]])
            if k > 0:  # the first frame has no rate yet
                elapsed += time.perf_counter() - t0
        rows.append({"factor": name, "ms": round(1e3 * elapsed / a.frames, 3)})
        print(f"{name:34s} {rows[-1]['ms']:7.3f} ms")
    if a.json is not None:
        meta = {"frames": a.frames, "size": [cam.width, cam.height]}
        meta |= {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count()}
        meta["load_average_1min"] = os.getloadavg()[0]
        a.json.write_text(
            json.dumps({"meta": meta, "ground": builds, "frame": rows}, indent=1) + "\n"
        )
        print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
