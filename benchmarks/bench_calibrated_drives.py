"""Issue 19's drive acceptance: drawn cars driven calibrated and uncalibrated.

``python benchmarks/bench_calibrated_drives.py --nets <dir with lanecost.onnx, yolov2.onnx>
[--cars 1,2,3,4,5] [--tracks paper_oval,tight_peanut] [--modes centerline,lanecost,follow]
[--variants calibrated,nominal] [--laps 5] [--jobs 2] [--work DIR]``

Per car (``world=field car_id=<n>``), the lab's routine, from recordings only:
``simulate scenario=calibration`` + ``calibrate camera`` (the checkerboard and the taped ground
placements), a 90 s human drive wandering in speed + ``calibrate vehicle``; then two bundles of
the same networks (a ``twopoint demo``'s ``export/``, trained on the nominal car's frames):
``calibrated`` (``camera_info=``/``extrinsics=`` of the calibration, ``vehicle_file=`` of the
vehicle fit; the runtime warps each frame into the nets' nominal camera) and ``nominal`` (the
bag's CameraInfo, the packaged mount, the nominal vehicle: what a car that was never calibrated
runs). Each car drives each track in each mode and variant (``twopoint drive world=field
car_id=<n> seed=<n> laps=<laps>``; centerline mode with ``vehicle_file=`` or without). Lines:
centerline <= 0.10 m from the surveyed line with full lock < 2 % of ticks, lane cost <= 0.15 m,
following <= 0.25 m, no contact. Each step is skipped when its output exists (``--work`` resumes).
Prints a table, writes benchmarks/results/bench_calibrated_drives.json.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import platform
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from twopoint.atomic import write_json
from twopoint.errors import TwopointError
from twopoint.experiments.cli_runs import run_or_raise
from twopoint.experiments.demo_calibration import VARIED_SPEED
from twopoint.provenance import git_commit

RESULTS = Path(__file__).parent / "results" / "bench_calibrated_drives.json"
LINES = {"centerline": 0.10, "lanecost": 0.15, "follow": 0.25, "full_lock_fraction": 0.02}


QUIET = ("simulate", "drive", "camera")  # the commands (or subcommands) with a progress= key


def _run(args: list[str], log: Path, done: Path) -> None:
    """``twopoint <args>`` unless ``done`` exists (a finished earlier run)."""
    if not done.exists():
        quiet = ["progress=false"] if args[0] in QUIET or args[1] in QUIET else []
        run_or_raise([*args, *quiet], log)


def calibrate_car(work: Path, car: int, nets: Path) -> dict[str, Path]:
    """The car's calibration and its two bundles (see the module docstring)."""
    d = work / f"car{car}"
    d.mkdir(parents=True, exist_ok=True)
    common = ["world=field", f"car_id={car}", f"seed={car}"]
    _run(
        ["simulate", "scenario=calibration", *common, f"out={d / 'calsim'}"],
        d / "calibrate.log",
        d / "calsim" / "calibration.bag",
    )
    _run(
        [
            "calibrate",
            "camera",
            f"bag={d / 'calsim' / 'calibration.bag'}",
            f"ground_board={d / 'calsim' / 'board_on_ground.yaml'}",
            f"out={d / 'cal'}",
        ],
        d / "calibrate.log",
        d / "cal" / "extrinsics.yaml",
    )
    _run(
        [
            "simulate",
            "scenario=solo",
            *common,
            "duration_s=90",
            "camera.enabled=false",
            *VARIED_SPEED,
            f"out={d / 'human'}",
        ],
        d / "calibrate.log",
        d / "human" / "solo.bag",
    )
    _run(
        ["calibrate", "vehicle", f"bag={d / 'human' / 'solo.bag'}", f"out={d / 'vehicle.yaml'}"],
        d / "calibrate.log",
        d / "vehicle.yaml",
    )
    nets_args = [
        f"lanecost={nets / 'lanecost.onnx'}",
        f"detector={nets / 'yolov2.onnx'}",
        "mode=follow",
    ]
    _run(
        [
            "bundle",
            "build",
            *nets_args,
            f"camera_info={d / 'cal' / 'camera_info.yaml'}",
            f"extrinsics={d / 'cal' / 'extrinsics.yaml'}",
            f"vehicle_file={d / 'vehicle.yaml'}",
            f"out={d / 'bundle_calibrated'}",
        ],
        d / "calibrate.log",
        d / "bundle_calibrated" / "manifest.json",
    )
    _run(
        [
            "bundle",
            "build",
            *nets_args,
            f"bag={d / 'calsim' / 'calibration.bag'}",
            f"out={d / 'bundle_nominal'}",
        ],
        d / "calibrate.log",
        d / "bundle_nominal" / "manifest.json",
    )
    return {
        "calibrated": d / "bundle_calibrated",
        "nominal": d / "bundle_nominal",
        "vehicle": d / "vehicle.yaml",
    }


def drive(
    work: Path, car: int, track: str, mode: str, variant: str, laps: int, feature_filter: str = ""
) -> dict:
    d = work / f"car{car}"
    tag = f"_{feature_filter}" if feature_filter and mode != "centerline" else ""
    out = d / f"{track}_{mode}_{variant}{tag}"
    args = [
        "drive",
        "world=field",
        f"car_id={car}",
        f"seed={car}",
        f"track={track}",
        f"mode={mode}",
        f"laps={laps}",
        "fail_on_contact=false",
        f"out={out}",
    ]
    if mode == "centerline":
        survey = d / f"{track}_survey.csv"
        if survey.exists():
            args.append(f"centerline={survey}")
        if variant == "calibrated":
            args.append(f"vehicle_file={d / 'vehicle.yaml'}")
    else:
        args.append(f"bundle={d / f'bundle_{variant}'}")
        if feature_filter:
            args.append(f"filter={feature_filter}")
    t0 = time.perf_counter()
    try:
        _run(args, d / f"{out.name}.log", out / "metrics.json")
    except TwopointError as exc:  # a drive that got nowhere (stuck off the track): a failed row
        return {
            "car": car,
            "track": track,
            "mode": mode,
            "variant": variant,
            "filter": feature_filter,
            "error_m": math.nan,
            "failed": str(exc),
            "pass": False,
        }
    m = json.loads((out / "metrics.json").read_text())
    surveyed = out / "survey" / "centerline.csv"
    if mode == "centerline" and surveyed.exists() and not (d / f"{track}_survey.csv").exists():
        (d / f"{track}_survey.csv").write_bytes(surveyed.read_bytes())
    err = m["mean_abs_lateral_error_m"]
    if mode == "centerline":
        err = m["mean_abs_lateral_error_surveyed_m"]
    elif mode == "follow":
        err = m["mean_abs_error_from_lead_path_m"]
    row = {
        "car": car,
        "track": track,
        "mode": mode,
        "variant": variant,
        "filter": m.get("features_filter", ""),
        "error_m": err,
        "mean_abs_lateral_error_m": m["mean_abs_lateral_error_m"],
        "full_lock_fraction": m["full_lock_fraction"],
        "boundary_contacts": m["boundary_contacts"],
        "laps_completed": m["laps_completed"],
        "steering_rate_rms_per_s": m["steering_rate_rms_per_s"],
        "wall_s": time.perf_counter() - t0,
    }
    ok = err <= LINES[mode] and m["boundary_contacts"] == 0 and m["laps_completed"] >= laps
    if mode == "centerline":
        ok = ok and m["full_lock_fraction"] < LINES["full_lock_fraction"]
    row["pass"] = bool(ok)
    return row


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--nets", required=True, help="a directory with lanecost.onnx and yolov2.onnx")
    ap.add_argument("--cars", default="1,2,3,4,5")
    ap.add_argument("--tracks", default="paper_oval,tight_peanut")
    ap.add_argument("--modes", default="centerline,lanecost,follow")
    ap.add_argument("--variants", default="calibrated,nominal")
    ap.add_argument("--laps", type=int, default=5)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument(
        "--filter",
        default="",
        help="the vision drives' features.filter (track | none); default the bundle's (track)",
    )
    ap.add_argument("--work", default="")
    ap.add_argument("--out", default=str(RESULTS))
    a = ap.parse_args()
    work = Path(a.work) if a.work else Path(tempfile.mkdtemp(prefix="bench_caldrive_"))
    cars = [int(c) for c in a.cars.split(",")]
    nets = Path(a.nets)
    t0 = time.perf_counter()
    with ThreadPoolExecutor(a.jobs) as pool:
        list(pool.map(lambda c: calibrate_car(work, c, nets), cars))
        # centerline first on each car and track, so its survey is there for the other variant
        combos = list(
            itertools.product(a.variants.split(","), cars, a.tracks.split(","), a.modes.split(","))
        )
        rows = list(
            pool.map(lambda c: drive(work, c[1], c[2], c[3], c[0], a.laps, a.filter), combos)
        )
    rows.sort(key=lambda r: (r["car"], r["track"], r["mode"], r["variant"], r["filter"]))
    print(
        f"\n{'car':>3} {'track':<13} {'mode':<10} {'variant':<10} {'error m':>8} {'lock %':>7} "
        f"{'contacts':>8} {'laps':>4} {'steer rate':>10}  pass"
    )
    for r in rows:
        if "failed" in r:
            print(
                f"{r['car']:>3} {r['track']:<13} {r['mode']:<10} {r['variant']:<10} {r['failed']}"
            )
            continue
        print(
            f"{r['car']:>3} {r['track']:<13} {r['mode']:<10} {r['variant']:<10} "
            f"{r['error_m']:8.3f} {100 * r['full_lock_fraction']:7.2f} {r['boundary_contacts']:>8} "
            f"{r['laps_completed']:>4} {r['steering_rate_rms_per_s']:10.2f}  "
            f"{'ok' if r['pass'] else 'FAIL'}"
        )
    calibrated = [r for r in rows if r["variant"] == "calibrated"]
    ok = bool(calibrated) and all(r["pass"] for r in calibrated)
    write_json(
        a.out,
        {
            "machine": platform.processor() or platform.machine(),
            "commit": git_commit(),
            "date": time.strftime("%Y-%m-%d"),
            "nets": str(nets),
            "laps": a.laps,
            "lines": LINES,
            "work": str(work),
            "wall_s": time.perf_counter() - t0,
            "rows": rows,
            "calibrated_all_pass": ok,
        },
    )
    print(f"calibrated all pass: {ok} -> {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
