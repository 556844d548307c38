"""Simulation speed of `twopoint simulate` as a multiple of real time (goal >= 5x with the camera).

Runs the ``solo`` (and ``follow``) scenario for ``--seconds`` of simulated time, without and with
the camera at the default 640x512 JPEG, writing real bags to a temporary directory. Reports the
end-to-end multiple (setup incl. texture generation + simulation + bag writing) and the steady
multiple (without the one-off setup), and the multiple on CPU time (end to end), which is what an
uncontended core would give when the machine is shared. Prints a table, writes benchmarks/results/sim.json.

    taskset -c 1 python benchmarks/bench_sim.py --seconds 60
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

from omegaconf import OmegaConf

from twopoint.atomic import write_json
from twopoint.sim.scenario import build_cars
from twopoint.sim.simulate import SimulateConfig, sensor_config, simulate
from twopoint.sim.tracks import load_track

RESULTS = Path(__file__).parent / "results" / "sim.json"


def config(scenario: str, camera: bool, seconds: float, out: Path) -> SimulateConfig:
    cfg = OmegaConf.to_object(OmegaConf.structured(SimulateConfig))
    cfg.scenario, cfg.duration_s, cfg.out, cfg.progress = scenario, seconds, str(out), False
    cfg.camera.enabled = camera
    return cfg  # type: ignore[return-value]


def measure(
    scenario: str, camera: bool, seconds: float, tmp: Path
) -> dict[str, float | str | bool]:
    cfg = config(scenario, camera, seconds, tmp / f"{scenario}_{camera}")
    t0 = time.perf_counter()
    build_cars(
        cfg.scenario,
        load_track(cfg.track),
        cfg.vehicle,
        sensor_config(cfg),
        cfg.driver,
        cfg.camera,
        0,
    )
    setup_s = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    paths = simulate(cfg)
    total_s = time.perf_counter() - t0
    cpu_s = time.process_time() - c0
    loop_s = max(total_s - setup_s, 1e-9)
    return {
        "scenario": scenario,
        "camera": f"{cfg.camera.width}x{cfg.camera.height} jpeg q{cfg.camera.jpeg_quality}"
        if camera
        else "off",
        "sim_s": seconds,
        "setup_s": round(setup_s, 3),
        "wall_s": round(total_s, 3),
        "x_realtime_end_to_end": round(seconds / total_s, 2),
        "x_realtime_steady": round(seconds / loop_s, 2),
        "cpu_s": round(cpu_s, 3),
        "x_realtime_cpu": round(seconds / cpu_s, 2),
        "bag_mb": round(sum(p.stat().st_size for p in paths) / 1e6, 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per run")
    ap.add_argument("--no-follow", action="store_true", help="skip the follow scenario")
    args = ap.parse_args()
    runs = [("solo", False), ("solo", True)] + ([] if args.no_follow else [("follow", True)])
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for scenario, camera in runs:
            rows.append(measure(scenario, camera, args.seconds, Path(d)))
    head = [
        "scenario",
        "camera",
        "sim_s",
        "setup_s",
        "wall_s",
        "x_realtime_end_to_end",
        "x_realtime_steady",
        "cpu_s",
        "x_realtime_cpu",
        "bag_mb",
    ]
    print(" | ".join(head))
    for r in rows:
        print(" | ".join(str(r[h]) for h in head))
    info = {
        "goal": ">= 5x real time for solo with the camera",
        "cpu": platform.processor() or platform.machine(),
        "cpus_allowed": len(os.sched_getaffinity(0)),
        "load_average_1min": os.getloadavg()[0],
        "runs": rows,
    }
    write_json(RESULTS, info)
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
