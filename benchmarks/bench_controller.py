"""One controller step, in microseconds: features + TPVDCM + steering map (and the baselines).

``python benchmarks/bench_controller.py`` prints a table and writes
``benchmarks/results/controller.json``. Inputs: poses along paper_oval, the centerline
extractor on it; a synthetic 160x128 quadratic cost map for the cost-map extractor.
"""

from __future__ import annotations

import math
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from twopoint import autorally as ar
from twopoint.atomic import write_json
from twopoint.control.features import (
    CenterlineFeatureConfig,
    CostMapFeatureConfig,
    centerline_features,
    costmap_features,
)
from twopoint.control.pursuit import PurePursuitConfig, pursuit_steer_rad
from twopoint.control.stanley import StanleyConfig, stanley_steer_rad
from twopoint.control.steering import SteeringMap, steering_gain_rad
from twopoint.control.tpvdcm import Tpvdcm, TpvdcmParams
from twopoint.sim.tracks import paper_oval

DT = 1.0 / 40.0


def _time_us(fn: Callable[[int], object], n: int, repeats: int = 5) -> tuple[float, float]:
    """Median and min over ``repeats`` of the mean time per call (us)."""
    per = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(n):
            fn(i)
        per.append((time.perf_counter() - t0) / n * 1e6)
    return float(np.median(per)), float(np.min(per))


def main() -> None:
    track = paper_oval()
    s = np.linspace(0.0, track.length_m, 997, endpoint=False)
    xy = track.offset_point(s, 0.2 * np.sin(s))
    yaw = track.heading(s) + 0.05 * np.cos(s)
    poses = [(float(x), float(y), float(h)) for (x, y), h in zip(xy, yaw, strict=True)]
    fcfg = CenterlineFeatureConfig()
    model = Tpvdcm(TpvdcmParams(), DT)
    smap = SteeringMap(
        ar.MAX_STEER_DEG,
        ar.SERVO_RATE_RPS,
        DT,
        steering_gain_rad(ar.WHEELBASE_M, 1.0, 3.0, 30.0, 10.0),
    )

    def tpvdcm_step(i: int) -> float:
        x, y, h = poses[i % len(poses)]
        near, far = centerline_features(track, x, y, h, fcfg)
        return smap(model.step(near.theta_rad, far.theta_rad))

    def tpvdcm_only(i: int) -> float:
        return model.step(0.01 * (i % 7), 0.02)

    def features_only(i: int) -> object:
        x, y, h = poses[i % len(poses)]
        return centerline_features(track, x, y, h, fcfg)

    pp, st = PurePursuitConfig(), StanleyConfig()

    def pursuit_step(i: int) -> float:
        x, y, h = poses[i % len(poses)]
        return smap.angle_to_command(
            pursuit_steer_rad(track, x, y, h, 4.0, pp, ar.LR_M, ar.WHEELBASE_M)
        )

    def stanley_step(i: int) -> float:
        x, y, h = poses[i % len(poses)]
        return smap.angle_to_command(stanley_steer_rad(track, x, y, h, 4.0, st, ar.LF_M))

    cols = np.arange(160)[None, :]
    line = 80.3 - 0.4 * np.arange(128)[::-1, None]
    cmap = np.minimum(((cols - line) / 15.0) ** 2 / 30.0, 1.0)
    ccfg = CostMapFeatureConfig()

    def costmap_step(i: int) -> float:
        near, far = costmap_features(cmap, ccfg)
        return smap(model.step(near.theta_rad, far.theta_rad))

    cases = {
        "tpvdcm step (centerline features + TPVDCM + steering map)": (tpvdcm_step, 5000),
        "  centerline features only (2 angles)": (features_only, 5000),
        "  TPVDCM only": (tpvdcm_only, 50000),
        "tpvdcm step with cost-map features (160x128)": (costmap_step, 5000),
        "pure pursuit step": (pursuit_step, 5000),
        "stanley step": (stanley_step, 5000),
    }
    rows = []
    for name, (fn, n) in cases.items():
        fn(0)
        med, best = _time_us(fn, n)
        rows.append(
            {"case": name, "median_us": round(med, 2), "min_us": round(best, 2), "calls": n}
        )
    budget = 1e6 / 40.0
    width = max(len(r["case"]) for r in rows)
    print(f"{'case':<{width}}  {'median us':>10}  {'min us':>8}")
    for r in rows:
        print(f"{r['case']:<{width}}  {r['median_us']:>10.2f}  {r['min_us']:>8.2f}")
    print(f"(control period at 40 Hz: {budget:.0f} us)")
    out = Path(__file__).resolve().parent / "results" / "controller.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    result = {
        "benchmark": "bench_controller",
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpu_affinity": sorted(os.sched_getaffinity(0))
        if hasattr(os, "sched_getaffinity")
        else None,
        "control_period_us": budget,
        "rows": rows,
        "finite": all(math.isfinite(r["median_us"]) for r in rows),
    }
    write_json(out, result)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
