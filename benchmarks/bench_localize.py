"""Localization speed: batch mode on a 5-minute simulated bag (x real time), online update latency.

Run on one core: ``taskset -c 1 python benchmarks/bench_localize.py [--duration 300]``. Prints a table
and writes benchmarks/results/bench_localize.json.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from twopoint.atomic import write_json
from twopoint.config import compose
from twopoint.localization.evaluate import errors
from twopoint.localization.pipeline import localize_samples, read_samples
from twopoint.poses import read_ground_truth
from twopoint.sim.simulate import simulate


def _cfg(name: str, overrides: list[str]):  # type: ignore[no-untyped-def]
    return compose(name, overrides)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--bag", default="", help="existing bag instead of simulating one")
    args = ap.parse_args()
    if args.bag:
        bag = Path(args.bag)
    else:
        out = Path(tempfile.mkdtemp(prefix="bench_loc_"))
        scfg = _cfg(
            "simulate",
            [
                "scenario=solo",
                f"duration_s={args.duration}",
                "seed=7",
                "camera.enabled=false",
                f"out={out}",
                "progress=false",
            ],
        )
        bag = simulate(scfg)[-1]
    cfg = _cfg("localize", ["bag=x", "out=y", "estimator.progress=false"])
    rows = {}
    for mode in ("batch", "online"):
        t0 = time.perf_counter()
        samples, parser = read_samples(bag, cfg.sensors, progress=False)
        t_read = time.perf_counter() - t0
        res = localize_samples(samples, parser, cfg.sensors, cfg.estimator, mode, timing=True)
        wall = time.perf_counter() - t0
        dur = (samples[-1].t_ns - samples[0].t_ns) * 1e-9
        gt = read_ground_truth(bag)
        tg, Tg = gt.t_ns * 1e-9, gt.world_T_base
        tr = res.trajectory
        e = errors(tr.t_ns * 1e-9, tr.world_T_base, tg, Tg)
        lat = np.array(res.update_latency_s) * 1e3
        rows[mode] = {
            "bag_duration_s": round(dur, 2),
            "read_s": round(t_read, 3),
            "wall_s": round(wall, 3),
            "x_real_time": round(dur / wall, 1),
            "states": res.states,
            "update_latency_median_ms": round(float(np.median(lat)), 3),
            "update_latency_p99_ms": round(float(np.percentile(lat, 99)), 3),
            "position_rmse_m": round(e["position_rmse_m"], 4),
            "heading_rmse_deg": round(e["heading_rmse_deg"], 3),
        }
    cols = list(rows["batch"])
    print(f"{'mode':<8}" + "".join(f"{c:>26}" for c in cols))
    for mode, r in rows.items():
        print(f"{mode:<8}" + "".join(f"{r[c]:>26}" for c in cols))
    result = {
        "bag": str(bag),
        "cpu_affinity": sorted(os.sched_getaffinity(0)),
        "python": sys.version.split()[0],
        "modes": rows,
    }
    dest = Path(__file__).resolve().parent / "results" / "bench_localize.json"
    write_json(dest, result)
    print(f"-> {dest}")


if __name__ == "__main__":
    main()
