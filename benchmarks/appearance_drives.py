"""Closed-loop vision drives in each appearance family, and what each factor costs (issue 20).

``python benchmarks/appearance_drives.py --bundle <dir> [--families heldout_wet_shadows ...]
[--tracks paper_oval tight_peanut] [--modes lanecost follow] [--seeds 0] [--laps 5]
[--ablation] [--work <dir>] [--centerline TRACK=CSV ...] [--jobs N]``

Every drive is ``twopoint drive`` in the field world (``--laps`` laps at 4 m/s, the lane and lead
tracks, no bag) with ``appearance=<family>``; the features' centerline is the surveyed one given
per track (``--centerline``), or, without one, the one the first centerline drive of that track
surveys. Per row: mean absolute lateral error from the true centerline, boundary contacts, and
the issue's lines (held-out families: lane cost <= 0.20 m, following <= 0.30 m, no contact). In
``heldout_offset_tracks`` (one worn line 0.4 m left of the centerline) the lane-cost drive's mean
signed offset (left positive) is the pull toward the tyre tracks; it is reported beside the same
track's ``clean`` drive (line: <= 0.10 m).

``--ablation`` adds lane-cost drives in ``clean`` plus one factor of the held-out families at a
time (the factor's settings as the named family has them), so a row says what that factor alone
costs against ``clean``.

Drives whose ``metrics.json`` is already in ``--work`` are read, not run again. Prints a table;
writes ``benchmarks/results/appearance_drives.json``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from drive_runs import cached_drive

OUT = Path(__file__).parent / "results" / "appearance_drives.json"
HELD_OUT = ["heldout_wet_shadows", "heldout_low_sun", "heldout_offset_tracks"]
LINE_M = {"lanecost": 0.20, "follow": 0.30}
TRAP_FAMILY, TRAP_LINE_M = "heldout_offset_tracks", 0.10
# one factor at a time, on the clean track, as the held-out family names it
ABLATION: dict[str, list[str]] = {
    "ruts (wet_shadows)": [
        "camera.appearance.tyre_tracks.strength=0.32",
        "camera.appearance.tyre_tracks.offset_m=0.1",
        "camera.appearance.tyre_tracks.wander_m=0.3",
        "camera.appearance.tyre_tracks.passes=2",
    ],
    "puddles (wet_shadows)": [
        "camera.appearance.puddles.per_100m=10.0",
        "camera.appearance.puddles.radius_m=[0.3,0.9]",
    ],
    "tree shadows (wet_shadows)": ["camera.appearance.tree_shadows.per_100m=25.0"],
    "low sun (low_sun)": ["camera.appearance.sun_elevation_deg=[5.0,12.0]"],
    "offset tyre line (offset_tracks)": [
        "camera.appearance.tyre_tracks.strength=0.35",
        "camera.appearance.tyre_tracks.offset_m=0.4",
        "camera.appearance.tyre_tracks.wander_m=0.05",
        "camera.appearance.tyre_tracks.passes=1",
    ],
}
KEYS = (
    "mean_abs_lateral_error_m",
    "mean_lateral_error_m",
    "max_abs_lateral_error_m",
    "boundary_contacts",
    "min_clearance_m",
    "laps_completed",
    "steering_rate_rms_per_s",
    "lane_gated_frames",
    "near_valid_fraction",
    "frames",
    "wall_s",
)


def drive(work: Path, name: str, args: list[str]) -> dict[str, Any]:
    """One drive's metrics.json (run now unless it is already in ``work``)."""
    out = work / name
    return cached_drive(
        name,
        out,
        ["drive", *args, f"out={out}"],
        lambda m: (
            f"|e| {m['mean_abs_lateral_error_m']:.3f} m, "
            f"mean e {m['mean_lateral_error_m']:+.3f} m, contacts {m['boundary_contacts']}"
        ),
    )


def arm_key(arm: str) -> str:
    """The drive-name part of ablation arm ``arm`` ("tree shadows (...)" -> "tree_shadows")."""
    return arm.split(" (")[0].replace(" ", "_")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bundle", required=True)
    ap.add_argument("--families", nargs="+", default=[*HELD_OUT, "clean"])
    ap.add_argument("--tracks", nargs="+", default=["paper_oval", "tight_peanut"])
    ap.add_argument("--modes", nargs="+", default=["lanecost", "follow"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--laps", type=int, default=5)
    ap.add_argument("--speed", type=float, default=4.0)
    ap.add_argument("--ablation", action="store_true", help="one factor at a time, lane cost")
    ap.add_argument("--work", default="appearance_drives_work")
    ap.add_argument("--centerline", nargs="*", default=[], help="TRACK=CSV, a surveyed centerline")
    ap.add_argument("--json", default=str(OUT))
    ap.add_argument("--jobs", type=int, default=1, help="drives run at once (one core each)")
    a = ap.parse_args()
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    centerlines = dict(kv.split("=", 1) for kv in a.centerline)
    t_start = time.perf_counter()

    def common(track: str, seed: int) -> list[str]:
        return [
            f"track={track}",
            f"seed={seed}",
            f"laps={a.laps}",
            f"speed={a.speed}",
            "world=field",
            "write_bag=false",
            "fail_on_contact=false",
            "progress=false",
        ]

    for track in a.tracks:  # a track without a surveyed centerline: its first centerline drive's
        if track not in centerlines:
            ref = drive(work, f"{track}_centerline", ["mode=centerline", *common(track, 0)])
            if ref.get("centerline"):
                centerlines[track] = ref["centerline"]
    drives: dict[str, list[str]] = {}
    for seed in a.seeds:
        for track in a.tracks:
            base = [*common(track, seed), f"bundle={a.bundle}"]
            base.append(f"centerline={centerlines.get(track, '')}")
            for fam in a.families:
                for mode in a.modes:
                    drives[f"{track}_s{seed}_{fam}_{mode}"] = [
                        f"mode={mode}",
                        f"appearance={fam}",
                        *base,
                    ]
            if a.ablation:
                for arm, over in ABLATION.items():
                    drives[f"{track}_s{seed}_only_{arm_key(arm)}_lanecost"] = [
                        "mode=lanecost",
                        "appearance=clean",
                        *base,
                        *over,
                    ]
    with ThreadPoolExecutor(max_workers=max(1, a.jobs)) as pool:
        done = dict(zip(drives, pool.map(lambda n: drive(work, n, drives[n]), drives), strict=True))
    rows = []
    for seed in a.seeds:
        for track in a.tracks:
            for fam in a.families:
                for mode in a.modes:
                    m = done[f"{track}_s{seed}_{fam}_{mode}"]
                    rows.append(row(track, seed, fam, mode, m))
            if a.ablation:
                for arm in ABLATION:
                    m = done[f"{track}_s{seed}_only_{arm_key(arm)}_lanecost"]
                    rows.append(row(track, seed, f"clean + {arm}", "lanecost", m))
    trap = tyre_trap(rows)
    write(a, rows, trap, time.perf_counter() - t_start)
    table(rows, trap)
    print(f"-> {a.json}")


def row(track: str, seed: int, family: str, mode: str, m: dict[str, Any]) -> dict[str, Any]:
    r: dict[str, Any] = {"track": track, "seed": seed, "family": family, "mode": mode}
    r.update({k: m[k] for k in KEYS if k in m})
    if "failed" in m:
        r["failed"] = m["failed"]
    if family.startswith("heldout_"):
        e = r.get("mean_abs_lateral_error_m", float("nan"))
        r["line_m"] = LINE_M[mode]
        r["meets"] = bool(
            "failed" not in r
            and e <= LINE_M[mode]
            and r.get("boundary_contacts", 1) == 0
            and r.get("laps_completed", 0) >= 1
        )
    return r


def tyre_trap(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per track and seed: the lane-cost drive's mean signed offset in the trap family, and the
    clean drive's, and the pull toward the tracks (their difference, left positive)."""
    out = []
    for r in rows:
        if r["family"] != TRAP_FAMILY or r["mode"] != "lanecost" or "failed" in r:
            continue
        clean = next(
            (
                c
                for c in rows
                if c["family"] == "clean"
                and c["mode"] == "lanecost"
                and c["track"] == r["track"]
                and c["seed"] == r["seed"]
                and "failed" not in c
            ),
            None,
        )
        offset = r["mean_lateral_error_m"]
        pull = offset - clean["mean_lateral_error_m"] if clean else None
        out.append(
            {
                "track": r["track"],
                "seed": r["seed"],
                "mean_offset_m": offset,
                "clean_mean_offset_m": clean["mean_lateral_error_m"] if clean else None,
                "pull_toward_tracks_m": pull,
                "line_m": TRAP_LINE_M,
                "meets": bool(offset <= TRAP_LINE_M and (pull is None or pull <= TRAP_LINE_M)),
            }
        )
    return out


def write(a: Any, rows: list[dict[str, Any]], trap: list[dict[str, Any]], wall_s: float) -> None:
    from twopoint.atomic import write_json

    write_json(
        Path(a.json),
        {
            "bundle": a.bundle,
            "laps": a.laps,
            "speed_mps": a.speed,
            "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
            "jobs": a.jobs,
            "wall_s": round(wall_s, 1),
            "rows": rows,
            "tyre_trap": trap,
        },
    )


def table(rows: list[dict[str, Any]], trap: list[dict[str, Any]]) -> None:
    print(
        f"{'track':<13} {'family':<38} {'mode':<9} {'|e| m':>7} {'mean e':>7} "
        f"{'contacts':>8} {'laps':>4} {'line':>5}"
    )
    for r in rows:
        if "failed" in r:
            print(f"{r['track']:<13} {r['family']:<38} {r['mode']:<9} FAILED {r['failed'][:60]}")
            continue
        line = "" if "meets" not in r else ("ok" if r["meets"] else "NOT")
        print(
            f"{r['track']:<13} {r['family']:<38} {r['mode']:<9} "
            f"{r['mean_abs_lateral_error_m']:>7.3f} {r['mean_lateral_error_m']:>+7.3f} "
            f"{r['boundary_contacts']:>8} {r['laps_completed']:>4} {line:>5}"
        )
    for t in trap:
        pull = t["pull_toward_tracks_m"]
        print(
            f"tyre-track trap, {t['track']} seed {t['seed']}: mean offset {t['mean_offset_m']:+.3f} m"
            + (
                f", clean {t['clean_mean_offset_m']:+.3f} m, pull {pull:+.3f} m"
                if pull is not None
                else ""
            )
            + f" (line {t['line_m']} m): {'ok' if t['meets'] else 'NOT'}"
        )


if __name__ == "__main__":
    main()
