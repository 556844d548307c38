"""The car node over a real ROS1 master: open loop against ``twopoint replay``, closed loop with
the simulator as a ROS robot, and the node's latency.

``python benchmarks/bench_ros.py open --bundle <dir> --bag <run.bag> --mode lanecost [--rate 1.0]``:
``rosbag play --clock`` of the bag into ``twopoint ros car``, the commands taken with
``rosbag record``, against ``twopoint replay`` of the same bag; the steering |difference| (median,
p99, max) over the commands aligned on their stamps.

``python benchmarks/bench_ros.py closed --bundle <dir> --mode lanecost --track paper_oval
[--laps 5] [--world field]``: ``twopoint ros sim`` and ``twopoint ros car`` as two processes on
one master; the run's metrics and the node's per-frame latency (exposure stamp -> command
publish, and receipt -> publish, p50 / p99).

Each run starts its own roscore on a free port. Prints a table; writes
``benchmarks/results/ros_<open|closed>_<mode>[_<track>].json``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np

from twopoint.experiments.ros_procs import Roscore, cli, open_loop, percentiles, start, stop

RESULTS = Path(__file__).parent / "results"


def node_latency(car_csv: Path) -> dict[str, Any]:
    """p50 / p99 of the node's per-frame log (ms)."""
    with car_csv.open() as fh:
        rows = list(csv.DictReader(fh))
    out: dict[str, Any] = {"frames": len(rows)}
    for k in ("exposure_to_publish_ms", "receive_to_publish_ms", "compute_ms"):
        v = np.array([float(r[k]) for r in rows if r[k] not in ("", "nan")])
        out[k] = percentiles(v[np.isfinite(v)]) | (
            {"p50": float(np.percentile(v, 50))} if v.size else {}
        )
    return out


def closed_loop(
    bundle: str,
    mode: str,
    track: str,
    out: Path,
    laps: int,
    world: str,
    seed: int,
    pin: bool = False,
) -> dict[str, Any]:
    """``twopoint ros sim`` + ``twopoint ros car`` on one master (see the module docstring)."""
    out.mkdir(parents=True, exist_ok=True)
    scenario = "follow" if mode == "follow" else "solo"
    with Roscore(out) as core:
        env = core.env()
        sim_cpu, car_cpu = (["taskset", "-c", "0"], ["taskset", "-c", "1"]) if pin else ([], [])
        sim = start(
            sim_cpu
            + cli(
                "ros",
                "sim",
                f"world={world}",
                f"track={track}",
                f"scenario={scenario}",
                f"laps={laps}",
                f"seed={seed}",
                f"out={out / 'sim'}",
                "progress=false",
                "fail_on_contact=false",
            ),
            env,
            out / "sim.log",
        )
        t_end = time.monotonic() + 120
        while subprocess.run(
            ["rosparam", "get", "/use_sim_time"], env=env, capture_output=True
        ).returncode:
            if sim.poll() is not None or time.monotonic() > t_end:
                raise SystemExit(
                    f"ros sim did not come up: {(out / 'sim.log').read_text()[-2000:]}"
                )
            time.sleep(0.5)
        car = start(
            car_cpu
            + cli("ros", "car", f"bundle={bundle}", f"mode={mode}", f"log={out / 'car.csv'}"),
            env,
            out / "car.log",
        )
        try:
            sim.wait()
        finally:
            stop(car)
            stop(sim)
    metrics = out / "sim" / "metrics.json"
    if not metrics.is_file():
        lines = (out / "sim.log").read_text(errors="replace").strip().splitlines()
        raise SystemExit(f"ros sim wrote no metrics: {lines[-1] if lines else '(empty log)'}")
    m = json.loads(metrics.read_text())
    keep = (
        "mean_abs_lateral_error_m",
        "std_abs_lateral_error_m",
        "max_abs_lateral_error_m",
        "boundary_contacts",
        "laps_completed",
        "clock_rate_achieved",
        "stale_ticks",
        "ticks",
        "commands_received",
        "full_lock_fraction",
        "mean_abs_error_from_lead_path_m",
    )
    return {
        "bundle": bundle,
        "mode": mode,
        "track": track,
        "world": world,
        "seed": seed,
        "pinned": pin,
        **{k: m[k] for k in keep if k in m},
        "latency": node_latency(out / "car.csv"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("kind", choices=["open", "closed"])
    ap.add_argument("--bundle", required=True)
    ap.add_argument("--mode", default="lanecost")
    ap.add_argument("--bag", default="")
    ap.add_argument("--rate", type=float, default=1.0)
    ap.add_argument("--track", default="paper_oval")
    ap.add_argument("--laps", type=int, default=5)
    ap.add_argument("--world", default="field")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="/tmp/bench_ros")
    ap.add_argument(
        "--pin",
        action="store_true",
        help="closed: the simulator on CPU 0, the car node on CPU 1 (the car's computer is not the "
        "world's)",
    )
    ap.add_argument("--tag", default="", help="appended to the result's file name (_<tag>)")
    a = ap.parse_args()
    out = Path(a.out)
    if a.kind == "open":
        r = open_loop(a.bundle, a.bag, a.mode, out, a.rate)
        name = f"ros_open_{a.mode}"
        d = r["steering_abs_diff"]
        print("| mode | commands (replay / ROS / aligned) | steering |diff| median | p99 | max |")
        print(
            f"| {a.mode} | {r['replay_commands']} / {r['ros_commands']} / {r['aligned_commands']} | "
            f"{d.get('median', float('nan')):.4f} | {d.get('p99', float('nan')):.4f} | {d.get('max', float('nan')):.4f} |"
        )
    else:
        r = closed_loop(a.bundle, a.mode, a.track, out, a.laps, a.world, a.seed, a.pin)
        name = f"ros_closed_{a.mode}_{a.track}" + ("_pinned" if a.pin else "")
        lat = r["latency"]
        print(
            "| mode | track | mean |e| m | contacts | clock x real | exposure->publish p50 / p99 ms | receipt->publish p50 / p99 ms |"
        )
        e, rx = lat["exposure_to_publish_ms"], lat["receive_to_publish_ms"]
        print(
            f"| {a.mode} | {a.track} | {r['mean_abs_lateral_error_m']:.3f} | {r['boundary_contacts']} | "
            f"{r['clock_rate_achieved']:.2f} | {e.get('median', float('nan')):.1f} / {e.get('p99', float('nan')):.1f} | "
            f"{rx.get('median', float('nan')):.1f} / {rx.get('p99', float('nan')):.1f} |"
        )
    r["machine"] = {
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
        "load_1min": os.getloadavg()[0],
    }
    if a.world != "field":
        name += f"_{a.world}"
    if a.tag:
        name += f"_{a.tag}"
    r["machine"]["cpu"] = platform.processor() or platform.machine()
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{name}.json").write_text(json.dumps(r, indent=2))
    print(f"-> {RESULTS / f'{name}.json'}")


if __name__ == "__main__":
    main()
