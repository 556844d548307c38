"""How many survey laps a track needs: the surveyed centerline against the true one.

``python benchmarks/bench_survey.py [--tracks paper_oval,tight_peanut] [--laps 1,5,15,25]
[--seed 0] [--world field] [--work DIR]``

Per track, one survey bag of the most laps (``twopoint simulate scenario=survey``, the field
world's person driving with a wander about the line, camera off), then ``twopoint survey
laps=<n>`` for each n (the bag's first n laps averaged), each scored against the true track:
mean and max absolute offset, and the signed offset by the true line's curvature. Beside them, the
person's *driven* line (the bag's ground truth, every lap) averaged point by point along the
track: what the survey of every lap would be with a perfect localisation, so the survey's own
share of the offset is the difference. The truth is read here, by the benchmark only. Prints a
table, writes benchmarks/results/survey.json.
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from twopoint.atomic import write_json
from twopoint.experiments.cli_runs import run_or_raise
from twopoint.poses import read_ground_truth
from twopoint.provenance import git_commit
from twopoint.sim.tracks import load_track
from twopoint.track import Track

RESULTS = Path(__file__).parent / "results" / "survey.json"
CURVATURE_BINS = ((-np.inf, -0.05), (-0.05, 0.05), (0.05, 0.15), (0.15, np.inf))  # 1/m, left +


def offsets(true: Track, xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(signed lateral offset from ``true``, m, left positive; the true line's curvature there)."""
    pr = true.project(xy_m)
    return pr.lateral_m, true.curvature(pr.s_m)


def by_curvature(lat: np.ndarray, k: np.ndarray) -> dict[str, float]:
    out = {}
    for lo, hi in CURVATURE_BINS:
        m = (k >= lo) & (k < hi)
        if m.any():
            out[f"k_{lo:+.2f}_{hi:+.2f}"] = float(lat[m].mean())
    return out


def driven_line(true: Track, bag: Path) -> dict[str, Any]:
    """The person's driven line (ground truth) averaged over every lap, per 0.1 m of the true track."""
    gt = read_ground_truth(bag)
    xy = gt.world_T_base[:, :2, 3]
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    moving = np.r_[step, 0.0] > 1e-3
    pr = true.project(xy[moving])
    bins = np.floor(pr.s_m / 0.1).astype(int)
    n = int(np.ceil(true.length_m / 0.1))
    total = np.bincount(bins, pr.lateral_m, minlength=n)[:n]
    count = np.bincount(bins, minlength=n)[:n]
    mean = total[count > 0] / count[count > 0]
    k = true.curvature((np.nonzero(count > 0)[0] + 0.5) * 0.1)
    return {
        "mean_abs_offset_m": float(np.abs(mean).mean()),
        "max_abs_offset_m": float(np.abs(mean).max()),
        "signed_by_curvature_m": by_curvature(mean, k),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tracks", default="paper_oval,tight_peanut")
    ap.add_argument("--laps", default="1,5,15,25")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--world", default="field")
    ap.add_argument("--work", default="")
    ap.add_argument("--results", default=str(RESULTS))
    a = ap.parse_args()
    laps = sorted(int(n) for n in a.laps.split(","))
    work = Path(a.work or tempfile.mkdtemp(prefix="bench_survey_"))
    work.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    driven: dict[str, dict[str, Any]] = {}  # per track: the driven line, all laps
    t_start = time.perf_counter()
    for track in a.tracks.split(","):
        true = load_track(track)
        sim = work / track
        bag = sim / "survey.bag"
        log = work / f"{track}.log"
        if not bag.exists():
            run_or_raise(
                [
                    "simulate",
                    "scenario=survey",
                    f"laps={laps[-1] + 0.5}",
                    f"seed={a.seed}",
                    f"track={track}",
                    f"world={a.world}",
                    "camera.enabled=false",
                    "progress=false",
                    f"out={sim}",
                ],
                log,
            )
        driven[track] = driven_line(true, bag)
        for n in laps:
            csv = sim / f"centerline_{n}.csv"
            t0 = time.perf_counter()
            run_or_raise(["survey", f"bag={bag}", f"laps={n}", f"out={csv}"], log)
            lat, k = offsets(true, load_track(str(csv)).xy_m)
            rows.append(
                {
                    "track": track,
                    "laps": n,
                    "mean_abs_offset_m": float(np.abs(lat).mean()),
                    "max_abs_offset_m": float(np.abs(lat).max()),
                    "signed_by_curvature_m": by_curvature(lat, k),
                    "survey_wall_s": time.perf_counter() - t0,
                }
            )
            print(f"{track} laps={n}: {rows[-1]['mean_abs_offset_m']:.3f} m", flush=True)
    print()
    print(
        "| track | laps | mean abs offset [m] | max [m] | driven line, all laps: mean / max [m] |"
    )
    print("|---|---|---|---|---|")
    for r in rows:
        f = driven[r["track"]]
        print(
            f"| {r['track']} | {r['laps']} | {r['mean_abs_offset_m']:.3f} | "
            f"{r['max_abs_offset_m']:.3f} | {f['mean_abs_offset_m']:.3f} / "
            f"{f['max_abs_offset_m']:.3f} |"
        )
    doc = {
        "machine": platform.processor() or platform.machine(),
        "commit": git_commit(),
        "seed": a.seed,
        "world": a.world,
        "wall_s": time.perf_counter() - t_start,
        "rows": rows,
        "driven_line": driven,
    }
    write_json(Path(a.results), doc)
    print(f"-> {a.results}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
