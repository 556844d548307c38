"""A contact sheet of every appearance family (configs/appearance/): the same poses of one track
rendered through the nominal camera in each family, one row per family, one column per pose (the
last: the pose of the track that heads nearest the run's sun, where glare shows), the frame
factors (lens dirt, glare, rolling shutter at the yaw rate of 8 m/s along the track) applied as
the camera applies them; and what each family costs: the ground texture's build (once per run)
and a 640 x 512 frame with its frame factors, and those alone (per frame, one OpenCV thread). The simulator's real-time factor in a family: ``bench_sim.py
--appearance <family>``.

    python benchmarks/appearance_sheet.py --track paper_oval --out appearance_sheet.png \
        --json benchmarks/results/appearance_sheet.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import cv2
import numpy as np

from twopoint.camera import CameraModel
from twopoint.poses import planar_matrix
from twopoint.sim.appearance import any_frame_factor, apply_to_lighting, family_names, load_family
from twopoint.sim.distractors import place
from twopoint.sim.frame_factors import FrameFactors
from twopoint.sim.lighting import Lighting
from twopoint.sim.render import CameraRenderer
from twopoint.sim.tracks import load_track
from twopoint.track import Track


def _pose(track: Track, s_m: float) -> np.ndarray:
    xy = track.position(s_m)
    return planar_matrix(float(xy[0]), float(xy[1]), float(track.heading(s_m)))


def _frame(
    renderer: CameraRenderer,
    factors: FrameFactors | None,
    world_T_base: np.ndarray,
    t_ns: int,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """A frame as the camera gives it: rendered, then its frame factors."""
    img = renderer.render(world_T_base, [], rng)
    return img if factors is None else factors.apply(img, t_ns, world_T_base)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--track", default="paper_oval")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--poses", type=int, default=3, help="columns: poses spread along the track")
    ap.add_argument("--frames", type=int, default=40, help="640 x 512 frames timed per family")
    ap.add_argument("--out", type=Path, default=Path("appearance_sheet.png"))
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    speed_mps = 8.0  # the rolling shutter's yaw rate: the track's curvature at this speed
    cv2.setNumThreads(1)
    track = load_track(a.track)
    small, full = CameraModel.autorally(320, 256), CameraModel.autorally()
    names = ["clean"] + [n for n in family_names() if n != "clean"]
    rows, table = [], []
    for name in names:
        cfg = load_family(name)
        renderers, factors = {}, {}
        for key, cam in (("small", small), ("full", full)):
            rng = np.random.default_rng(a.seed)
            g_light, g_sun, g_paint, g_frame = rng.spawn(4)
            (g_place,) = rng.spawn(1)  # the distractors' (sim/distractors.py), after the others
            light = apply_to_lighting(Lighting.random(g_light), cfg, g_sun)
            d = cfg.distractors
            t0 = time.perf_counter()
            objs = place(track, d, g_place) if d.per_100m > 0 else []
            renderers[key] = CameraRenderer(
                track,
                cam,
                light,
                seed=a.seed,
                appearance=cfg,
                appearance_rng=g_paint,
                distractors=objs,
                distractor_range_m=d.max_range_m,
            )
            build_s = time.perf_counter() - t0
            factors[key] = FrameFactors(cfg, cam, light, g_frame) if any_frame_factor(cfg) else None

        stations = np.linspace(0.0, track.length_m, max(a.poses, a.frames), endpoint=False)
        grid = np.linspace(0.0, track.length_m, 720, endpoint=False)
        off = np.angle(np.exp(1j * (track.heading(grid) - light.sun_azimuth_rad)))
        shown = list(stations[:: max(1, len(stations) // a.poses)][: a.poses])
        shown.append(float(grid[int(np.argmin(np.abs(off)))]))  # towards the sun
        tiles = []
        for s in shown:
            if factors["small"] is not None:  # the frame before, 25 ms back: the yaw rate
                factors["small"].yaw_rate(0, _pose(track, s - 0.025 * speed_mps))
            tiles.append(_frame(renderers["small"], factors["small"], _pose(track, s), 25_000_000))
        row = np.concatenate(tiles, axis=1)
        cv2.putText(
            row, name, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA
        )
        rows.append(row)
        rng = np.random.default_rng(0)
        dt_ns = round(1e9 * float(stations[1] - stations[0]) / speed_mps)
        render_s = factor_s = 0.0
        for k, s in enumerate(stations[: a.frames]):
            T = _pose(track, float(s))
            t0 = time.perf_counter()
            img = renderers["full"].render(T, [], rng)
            t1 = time.perf_counter()
            if factors["full"] is not None:
                factors["full"].apply(img, k * dt_ns, T)
            render_s, factor_s = render_s + t1 - t0, factor_s + time.perf_counter() - t1
        frame_ms = 1e3 * (render_s + factor_s) / a.frames
        table.append(
            {
                "family": name,
                "sun_elevation_deg": round(float(np.degrees(light.sun_elevation_rad)), 1),
                "texture_build_s": round(build_s, 2),
                "frame_ms": round(frame_ms, 2),
                "frame_factors_ms": round(1e3 * factor_s / a.frames, 2),
                "distractors": len(objs),
            }
        )
    a.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(a.out), np.concatenate(rows, axis=0), [cv2.IMWRITE_JPEG_QUALITY, 80])
    head = (
        f"{'family':24s} {'sun deg':>8s} {'texture s':>10s} {'frame ms':>9s} {'factors':>8s} "
        f"{'objects':>8s}"
    )
    print(head)
    for r in table:
        print(
            f"{r['family']:24s} {r['sun_elevation_deg']:8.1f} {r['texture_build_s']:10.2f} "
            f"{r['frame_ms']:9.2f} {r['frame_factors_ms']:8.2f} {r['distractors']:8d}"
        )
    print(f"wrote {a.out}")
    if a.json is not None:
        meta = {"track": a.track, "seed": a.seed, "frames": a.frames}
        meta |= {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count()}
        a.json.write_text(json.dumps({"meta": meta, "families": table}, indent=1) + "\n")
        print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
