"""Autolabel speed: cost-map labels per second on one core, the wall time to label a 5-lap
following run end to end, and the speed-up of a 2-process joblib multirun over many runs.

``taskset -c 1 python benchmarks/bench_autolabel.py --run <dir with follow.bag, follow_lead.bag,
follow_poses.tum, follow_lead_poses.tum, ../survey/centerline.csv>`` (what
``benchmarks/autolabel_accuracy.py --work W`` leaves in ``W/seed4``); without ``--run`` it makes
one with the CLI. The multirun part labels the run 4 times, once after another with one job and
then with ``hydra/launcher=joblib n_jobs=2`` (run it without taskset to give it both cores).
Table + JSON (``benchmarks/results/autolabel.json``).
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from twopoint.atomic import write_json
from twopoint.autolabel.costmap import CenterlineField, encode_png16
from twopoint.experiments.cli_runs import run_or_raise
from twopoint.poses import planar_matrix
from twopoint.sim.tracks import paper_oval


def labels_per_second(n: int = 3000) -> dict[str, float]:
    track = paper_oval()
    t0 = time.perf_counter()
    field = CenterlineField(track)
    setup = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    s = rng.uniform(0, track.length_m, n)
    xy = track.offset_point(s, rng.uniform(-1.0, 1.0, n))
    poses = [
        planar_matrix(x, y, h)
        for (x, y), h in zip(xy, track.heading(s) + rng.normal(0, 0.2, n), strict=True)
    ]
    t0 = time.perf_counter()
    for T in poses:
        field.cost(T)
    t_cost = time.perf_counter() - t0
    t0 = time.perf_counter()
    for T in poses:
        encode_png16(field.cost(T))
    t_png = time.perf_counter() - t0
    return {
        "field_setup_s": setup,
        "cost_maps_per_s": n / t_cost,
        "cost_maps_with_png_per_s": n / t_png,
    }


def autolabel_args(run: Path, out: Path) -> list[str]:
    return [
        f"bag={run / 'follow.bag'}",
        f"poses={run / 'follow_poses.tum'}",
        f"lead_bag={run / 'follow_lead.bag'}",
        f"lead_poses={run / 'follow_lead_poses.tum'}",
        f"centerline={run.parent / 'survey' / 'centerline.csv'}",
        f"out={out}",
        "progress=false",
    ]


def timed(args: list[str]) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-m", "twopoint.cli", *args], capture_output=True, text=True
    )
    if r.returncode != 0:
        raise SystemExit(f"twopoint {args[0]} failed: {r.stderr.strip().splitlines()[-1]}")
    return time.perf_counter() - t0


def make_run(work: Path, laps: float) -> Path:
    run, survey, log = work / "run", work / "survey", work / "log.txt"
    work.mkdir(parents=True, exist_ok=True)
    run_or_raise(
        ["simulate", "scenario=follow", f"laps={laps}", "seed=4", f"out={run}", "progress=false"],
        log,
    )
    run_or_raise(
        ["simulate", "scenario=survey", "seed=104", f"out={survey}", "progress=false"], log
    )
    run_or_raise(
        ["survey", f"bag={survey / 'survey.bag'}", f"out={survey / 'centerline.csv'}"], log
    )
    for b in ("follow", "follow_lead"):
        run_or_raise(
            [
                "localize",
                f"bag={run / (b + '.bag')}",
                f"out={run / (b + '_poses')}",
                "estimator.progress=false",
            ],
            log,
        )
    return run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", default="")
    ap.add_argument("--laps", type=float, default=5.0)
    ap.add_argument("--results", default="benchmarks/results/autolabel.json")
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_autolabel_"))
    run = Path(a.run) if a.run else make_run(tmp / "make", a.laps)
    rate = labels_per_second()
    wall = timed(["autolabel", *autolabel_args(run, tmp / "one")])
    frames = len(list((tmp / "one" / "frames").iterdir()))
    outs = [tmp / f"seq{i}" for i in range(4)]
    t_seq = sum(timed(["autolabel", *autolabel_args(run, o)]) for o in outs)
    sweep = ",".join(str(tmp / f"par{i}") for i in range(4))
    t_par = timed(
        [
            "autolabel",
            "-m",
            *autolabel_args(run, Path("X"))[:-2],
            f"out={sweep}",
            "progress=false",
            "hydra/launcher=joblib",
            "hydra.launcher.n_jobs=2",
        ]
    )
    res = {
        "machine": platform.processor() or platform.machine(),
        "cpu_affinity": sorted(os.sched_getaffinity(0)),
        **{k: round(v, 3) for k, v in rate.items()},
        "follow_run_frames": frames,
        "follow_run_label_wall_s": round(wall, 2),
        "follow_run_frames_per_s": round(frames / wall, 1),
        "four_runs_sequential_s": round(t_seq, 2),
        "four_runs_multirun_2_jobs_s": round(t_par, 2),
        "multirun_speedup": round(t_seq / t_par, 2),
    }
    for k, v in res.items():
        print(f"{k:<32} {v}")
    write_json(a.results, res)
    print(f"-> {a.results}")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
