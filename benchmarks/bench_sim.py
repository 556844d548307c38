"""Simulation speed of `twopoint simulate` as a multiple of real time (goal >= 5x with the camera).

Runs the ``solo`` (and ``follow``) scenario for ``--seconds`` of simulated time, without and with
the camera at the default 640x512 JPEG, writing real bags to a temporary directory. Reports the
end-to-end multiple (setup incl. texture generation + simulation + bag writing) and the steady
multiple (without the one-off setup), and the multiple on CPU time (end to end), which is what an
uncontended core would give when the machine is shared (``--repeats N``: the fastest of N runs per
row). Prints a table, writes benchmarks/results/sim.json
(``--world field``: the field world's sensors, camera effects and people; writes sim_field.json;
``--appearance <family>``: configs/appearance/, docs/appearance.md).

    taskset -c 1 python benchmarks/bench_sim.py --seconds 60
    taskset -c 1 python benchmarks/bench_sim.py --world field --seconds 20
    taskset -c 1 python benchmarks/bench_sim.py --seconds 20 --results /tmp/sim_ideal.json  # reference
    taskset -c 1 python benchmarks/bench_sim.py --world field --appearance heldout_wet_shadows \
        --no-follow --seconds 20 --results benchmarks/results/sim_field_heldout_wet_shadows.json
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

from twopoint.atomic import write_json
from twopoint.config import compose
from twopoint.sim.scenario import build_cars
from twopoint.sim.simulate import SimulateConfig, simulate
from twopoint.sim.tracks import load_track

RESULTS = Path(__file__).parent / "results" / "sim.json"


def config(
    scenario: str,
    camera: bool,
    seconds: float,
    out: Path,
    world: str = "ideal",
    appearance: str = "clean",
) -> SimulateConfig:
    cfg: SimulateConfig = compose("simulate", [f"world={world}", f"appearance={appearance}"])
    cfg.scenario, cfg.duration_s, cfg.out, cfg.progress = scenario, seconds, str(out), False
    cfg.seed = 0
    cfg.camera.enabled = camera
    return cfg  # type: ignore[return-value]


def measure(
    scenario: str,
    camera: bool,
    seconds: float,
    tmp: Path,
    world: str = "ideal",
    appearance: str = "clean",
) -> dict[str, float | str | bool]:
    cfg = config(scenario, camera, seconds, tmp / f"{scenario}_{camera}", world, appearance)
    t0 = time.perf_counter()
    build_cars(cfg.scenario, load_track(cfg.track), cfg, 0)
    setup_s = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    paths = simulate(cfg)
    total_s = time.perf_counter() - t0
    cpu_s = time.process_time() - c0
    loop_s = max(total_s - setup_s, 1e-9)
    return {
        "world": world,
        "appearance": appearance,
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
    ap.add_argument("--world", default="ideal", help="world=ideal|field (configs/world/)")
    ap.add_argument("--appearance", default="clean", help="a family of configs/appearance/")
    ap.add_argument(
        "--repeats", type=int, default=1, help="runs per row; the fastest is kept (shared cores)"
    )
    ap.add_argument(
        "--results", type=Path, default=None, help="JSON to write (default: results/sim*.json)"
    )
    args = ap.parse_args()
    runs = [("solo", False), ("solo", True)] + ([] if args.no_follow else [("follow", True)])
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for scenario, camera in runs:
            tries = [
                measure(
                    scenario, camera, args.seconds, Path(d) / str(k), args.world, args.appearance
                )
                for k in range(max(1, args.repeats))
            ]
            rows.append(min(tries, key=lambda r: float(r["wall_s"])))
    head = [
        "world",
        "appearance",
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
        "repeats": max(1, args.repeats),
        "runs": rows,
    }
    results = RESULTS if args.world == "ideal" else RESULTS.with_name(f"sim_{args.world}.json")
    results = args.results if args.results is not None else results
    write_json(results, info)
    print(f"wrote {results}")


if __name__ == "__main__":
    main()
