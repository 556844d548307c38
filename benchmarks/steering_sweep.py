"""Steering smoothness of the vision drives, raw per-frame features against the tracks (issue 23).

``python benchmarks/steering_sweep.py --bundle <dir> [--tracks paper_oval tight_peanut]
[--seeds 0 1 2] [--variants nominal delay drop] [--modes lanecost follow] [--laps 5]
[--work <dir>] [--centerline TRACK=CSV ...] [--jobs N]``

For every track and seed, ``twopoint drive`` (field world, ``--laps`` laps at 4 m/s, no bag) in
centerline mode and in lane-cost and following mode with ``filter=none`` (each frame's own angles,
the paper) and ``filter=track`` (the lane and lead tracks), under three variants: ``nominal``;
``delay``, 50 ms of actuation delay the car is not told of (``actuation.extra_delay_s=0.05``; the
centerline reference drives with it too); ``drop``, 10 % of the camera frames lost at random
(``perturb.frame_drop_fraction=0.1``, seeded by the drive's seed; the centerline reference is the
nominal one). The features use a surveyed centerline per track (``--centerline``, or one surveyed
by the first centerline drive of the track). Drives whose ``metrics.json`` is already in
``--work`` are read, not run again, so the sweep resumes where it stopped.

Per row the steering rate RMS (command units per second over the driven ticks), its ratio to the
centerline drive's, the mean absolute lateral error from the true centerline, boundary contacts,
and the issue's lines: ratio <= 1.5, error no worse than the raw features' and within the deploy
lines (0.15 m lane cost, 0.25 m following), no contact. Prints a table; writes
``benchmarks/results/steering_sweep.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from drive_runs import cached_drive

OUT = Path(__file__).parent / "results" / "steering_sweep.json"
VARIANTS = {
    "nominal": [],
    "delay": ["actuation.extra_delay_s=0.05"],
    "drop": ["perturb.frame_drop_fraction=0.1"],
}
VISION = [("lanecost", "none"), ("lanecost", "track"), ("follow", "none"), ("follow", "track")]
ERROR_LINE_M = {"lanecost": 0.15, "follow": 0.25}
RATE_RATIO = 1.5


def drive(
    work: Path, track: str, seed: int, variant: str, mode: str, filt: str, centerline: str, a: Any
) -> dict[str, Any]:
    """One drive's metrics.json (run now unless it is already in ``work``)."""
    name = f"{track}_s{seed}_{variant}_{mode}" + (f"_{filt}" if filt else "")
    out = work / name
    args = [
        "drive",
        f"mode={mode}",
        f"track={track}",
        f"seed={seed}",
        f"laps={a.laps}",
        f"speed={a.speed}",
        f"out={out}",
        f"centerline={centerline}",
        "world=field",
        "write_bag=false",
        "fail_on_contact=false",
        "progress=false",
        *VARIANTS[variant],
    ]
    if a.duration > 0:
        args.append(f"duration_s={a.duration}")
    if mode != "centerline":
        args += [f"bundle={a.bundle}", f"filter={filt}"]
    return cached_drive(
        name,
        out,
        args,
        lambda m: (
            f"rate {m['steering_rate_rms_per_s']:.3f} /s, "
            f"|e| {m['mean_abs_lateral_error_m']:.3f} m, contacts {m['boundary_contacts']}"
        ),
    )


def summarise(m: dict[str, Any]) -> dict[str, Any]:
    keys = (
        "steering_rate_rms_per_s",
        "steering_mean_abs_change",
        "mean_abs_lateral_error_m",
        "max_abs_lateral_error_m",
        "boundary_contacts",
        "min_clearance_m",
        "mean_abs_error_from_lead_path_m",
        "lane_gated_frames",
        "frames",
        "far_from_detector_fraction",
        "actuation_delay_s",
        "wall_s",
    )
    out = {k: m[k] for k in keys if k in m}
    lat = m.get("latency", {})
    if "latency_ms_p99" in lat:
        out["latency_ms_p99"] = lat["latency_ms_p99"]
    if "failed" in m:
        out["failed"] = m["failed"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bundle", default="")
    ap.add_argument("--tracks", nargs="+", default=["paper_oval", "tight_peanut"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--laps", type=int, default=5)
    ap.add_argument("--duration", type=float, default=0.0, help="> 0: s per drive (smoke runs)")
    ap.add_argument("--speed", type=float, default=4.0)
    ap.add_argument("--work", default="steering_sweep_work")
    ap.add_argument("--centerline", nargs="*", default=[], help="TRACK=CSV, a surveyed centerline")
    ap.add_argument("--json", default=str(OUT))
    ap.add_argument(
        "--centerline-only", action="store_true", help="only the reference drives (no bundle yet)"
    )
    ap.add_argument("--jobs", type=int, default=1, help="drives run at once (one core each)")
    ap.add_argument(
        "--modes",
        nargs="+",
        default=list(dict.fromkeys(m for m, _ in VISION)),
        choices=list(dict.fromkeys(m for m, _ in VISION)),
        help="the vision modes driven (each raw and tracked)",
    )
    a = ap.parse_args()
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    centerlines = dict(kv.split("=", 1) for kv in a.centerline)
    t_start = time.perf_counter()
    # seed-major: a stopped sweep has every variant of the first seeds
    cells = [(s, v, t) for s in a.seeds for v in a.variants for t in a.tracks]
    modes = [] if a.centerline_only else [(m, f) for m, f in VISION if m in a.modes]

    def drives_of(cell: tuple[int, str, str]) -> list[tuple[str, int, str, str, str]]:
        seed, variant, track = cell
        cl_variant = "nominal" if variant == "drop" else variant
        return [(track, seed, cl_variant, "centerline", "")] + [
            (track, seed, variant, mode, filt) for mode, filt in modes
        ]

    def run(d: tuple[str, int, str, str, str]) -> dict[str, Any]:
        return drive(work, *d, centerlines.get(d[0], ""), a)

    # a track without a given centerline is surveyed by its first centerline drive
    for track in a.tracks:
        if track not in centerlines:
            first = next(d for c in cells for d in drives_of(c) if d[0] == track)
            ref = run(first)
            if ref.get("centerline"):
                centerlines[track] = ref["centerline"]
    todo = list(dict.fromkeys(d for c in cells for d in drives_of(c)))
    with ThreadPoolExecutor(max_workers=max(1, a.jobs)) as pool:
        done = dict(zip(todo, pool.map(run, todo), strict=True))
    rows: list[dict[str, Any]] = []
    for cell in cells:
        seed, variant, track = cell
        ds = drives_of(cell)
        row: dict[str, Any] = {
            "track": track,
            "seed": seed,
            "variant": variant,
            "centerline": summarise(done[ds[0]]),
        }
        for d in ds[1:]:
            row[f"{d[3]}_{d[4]}"] = summarise(done[d])
        row["checks"] = checks(row)
        rows.append(row)
    write(a, rows, time.perf_counter() - t_start)
    table(rows)
    print(f"-> {a.json}")


def checks(row: dict[str, Any]) -> dict[str, Any]:
    """The issue's lines for the tracked drives of one row (None where a drive is missing)."""
    out: dict[str, Any] = {}
    ref = row["centerline"].get("steering_rate_rms_per_s")
    for mode in ("lanecost", "follow"):
        raw, trk = row.get(f"{mode}_none", {}), row.get(f"{mode}_track", {})
        if "steering_rate_rms_per_s" not in trk or ref is None:
            out[mode] = None
            continue
        ratio = trk["steering_rate_rms_per_s"] / ref
        err = trk["mean_abs_lateral_error_m"]
        # a raw drive that did not finish (left the track) is worse than any finished one
        raw_err = raw.get("mean_abs_lateral_error_m", math.inf if "failed" in raw else math.nan)
        c = {
            "rate_ratio": ratio,
            "rate_ratio_raw": raw.get("steering_rate_rms_per_s", float("nan")) / ref,
            "rate_ok": ratio <= RATE_RATIO,
            "error_no_worse_than_raw": err <= raw_err,
            "error_within_line": err <= ERROR_LINE_M[mode],
            "no_contact": trk["boundary_contacts"] == 0,
        }
        lines = ("rate_ok", "error_no_worse_than_raw", "error_within_line", "no_contact")
        c["all"] = all(bool(c[k]) for k in lines)
        out[mode] = c
    return out


def write(a: Any, rows: list[dict[str, Any]], wall_s: float) -> None:
    path = Path(a.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {
        "machine": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0],
        "bundle": a.bundle,
        "laps": a.laps,
        "speed_mps": a.speed,
        "wall_s": wall_s,
        "rows": rows,
    }
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(doc, indent=2))
    tmp.replace(path)


def table(rows: list[dict[str, Any]]) -> None:
    def f(d: dict[str, Any], k: str, fmt: str = ".3f") -> str:
        v = d.get(k)
        return format(v, fmt) if isinstance(v, int | float) else "-"

    print(
        f"{'track':<13}{'seed':>4} {'variant':<8}{'centerline':>11}"
        f"{'lane raw':>10}{'lane trk':>10}{'ratio':>6}{'|e| raw':>8}{'|e| trk':>8}"
        f"{'fol raw':>9}{'fol trk':>9}{'ratio':>6}{'|e| raw':>8}{'|e| trk':>8}  ok"
    )
    for r in rows:
        cells = [f"{r['track']:<13}{r['seed']:>4} {r['variant']:<8}"]
        cells.append(f"{f(r['centerline'], 'steering_rate_rms_per_s'):>11}")
        ok = []
        for mode in ("lanecost", "follow"):
            raw, trk = r.get(f"{mode}_none", {}), r.get(f"{mode}_track", {})
            c = r["checks"].get(mode) or {}
            cells.append(
                f"{f(raw, 'steering_rate_rms_per_s'):>10}{f(trk, 'steering_rate_rms_per_s'):>10}"
                f"{f(c, 'rate_ratio', '.2f'):>6}{f(raw, 'mean_abs_lateral_error_m'):>8}"
                f"{f(trk, 'mean_abs_lateral_error_m'):>8}"
                + (f"{'':>1}" if mode == "lanecost" else "")
            )
            ok.append("y" if c.get("all") else "n")
        print("".join(cells) + "  " + "/".join(ok))


if __name__ == "__main__":
    main()
