"""Issue 19's camera acceptance: ``twopoint calibrate camera`` on drawn cameras against truth.json.

``python benchmarks/bench_calibrate_camera.py [--cars 1,2,3,4,5] [--work DIR]``: per car,
``twopoint simulate scenario=calibration world=field car_id=<n> seed=<n>`` (the board held in 80
poses, then laid on the ground 5 times and taped), ``twopoint calibrate camera``, and the errors
against ``<run>/truth.json`` (read here only). Lines: fx, fy within 0.5 %, cx, cy within 2 px, k1
within 0.02, reprojection RMS <= 0.3 px, mount pitch and roll within 0.2 deg, yaw within 0.3 deg,
translation within 1.5 cm (each axis). With ``--labels``: a 30 s following run of the same car
labelled from the ground-truth poses three ways (``twopoint autolabel``): with the truth's camera
(K, D, mount from truth.json, written as calibration files here), with the calibration, and with
the nominal AutoRally camera (the bag's CameraInfo, the packaged mount); boxes compared with
``autolabel compare`` against the truth's: the issue's IoU >= 0.90, and what not calibrating costs.
Prints a table, writes benchmarks/results/bench_calibrate_camera.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from twopoint.atomic import write_json
from twopoint.autolabel.compare import CompareConfig, compare_runs
from twopoint.experiments.cli_runs import run_or_raise
from twopoint.poses import read_ground_truth, write_tum
from twopoint.provenance import git_commit
from twopoint.sim.tracks import load_track

LINES = {
    "f_rel": 0.005,
    "c_px": 2.0,
    "k1": 0.02,
    "rms_px": 0.3,
    "pitch_roll_deg": 0.2,
    "yaw_deg": 0.3,
    "translation_m": 0.015,
}


def one_car(work: Path, car: int) -> dict:
    d = work / f"car{car}"
    t0 = time.perf_counter()
    d.mkdir(parents=True, exist_ok=True)
    run_or_raise(
        [
            "simulate",
            "scenario=calibration",
            "world=field",
            f"car_id={car}",
            f"seed={car}",
            f"out={d / 'sim'}",
            "progress=false",
        ],
        d / "simulate.log",
    )
    t1 = time.perf_counter()
    run_or_raise(
        [
            "calibrate",
            "camera",
            f"bag={d / 'sim' / 'calibration.bag'}",
            f"ground_board={d / 'sim' / 'board_on_ground.yaml'}",
            f"out={d / 'cal'}",
            "progress=false",
        ],
        d / "calibrate.log",
    )
    t2 = time.perf_counter()
    truth = json.loads((d / "sim" / "truth.json").read_text())["camera"]
    rep = json.loads((d / "cal" / "calibration.json").read_text())
    K, Kt = np.asarray(rep["K"]), np.asarray(truth["K"])
    dt = np.asarray(rep["translation_m"]) - np.asarray(truth["translation_m"])
    drpy = np.asarray(rep["rpy_deg"]) - np.asarray(truth["rpy_deg"])
    row = {
        "car": car,
        "views": len(rep["views_used"]),
        "rms_px": rep["reprojection_rms_px"],
        "fx_rel": K[0, 0] / Kt[0, 0] - 1.0,
        "fy_rel": K[1, 1] / Kt[1, 1] - 1.0,
        "cx_px": K[0, 2] - Kt[0, 2],
        "cy_px": K[1, 2] - Kt[1, 2],
        "k1": rep["D"][0] - truth["D"][0],
        "k1_true": truth["D"][0],
        "roll_deg": drpy[0],
        "pitch_deg": drpy[1],
        "yaw_deg": drpy[2],
        "translation_m": dt.tolist(),
        "placement_spread": rep["placement_spread"],
        "simulate_s": t1 - t0,
        "calibrate_s": t2 - t1,
    }
    row["pass"] = bool(
        abs(row["fx_rel"]) <= LINES["f_rel"]
        and abs(row["fy_rel"]) <= LINES["f_rel"]
        and abs(row["cx_px"]) <= LINES["c_px"]
        and abs(row["cy_px"]) <= LINES["c_px"]
        and abs(row["k1"]) <= LINES["k1"]
        and row["rms_px"] <= LINES["rms_px"]
        and max(abs(row["roll_deg"]), abs(row["pitch_deg"])) <= LINES["pitch_roll_deg"]
        and abs(row["yaw_deg"]) <= LINES["yaw_deg"]
        and float(np.max(np.abs(dt))) <= LINES["translation_m"]
    )
    return row


def _truth_files(truth: dict, d: Path) -> tuple[Path, Path]:
    """The truth's camera as the two calibration files autolabel takes (benchmark only)."""
    K, D = np.asarray(truth["K"]), np.asarray(truth["D"])
    info = d / "truth_camera_info.yaml"
    info.write_text(
        f"image_width: {truth['width']}\nimage_height: {truth['height']}\ncamera_name: left_camera\n"
        f"camera_matrix: {{rows: 3, cols: 3, data: {K.ravel().tolist()}}}\n"
        f"distortion_model: plumb_bob\n"
        f"distortion_coefficients: {{rows: 1, cols: 5, data: {D.tolist()}}}\n"
    )
    ext = d / "truth_extrinsics.yaml"
    ext.write_text(
        f"translation_m: {list(truth['translation_m'])}\nrpy_deg: {list(truth['rpy_deg'])}\n"
    )
    return info, ext


def label_boxes(work: Path, car: int, track: str) -> dict:
    """Box IoU against the truth's camera: calibrated and nominal (see module docstring)."""
    d = work / f"car{car}"
    run = d / "follow"
    log = d / "labels.log"
    run_or_raise(
        [
            "simulate",
            "scenario=follow",
            "world=field",
            f"car_id={car}",
            f"seed={car}",
            f"track={track}",
            "duration_s=30",
            f"out={run}",
            "progress=false",
        ],
        log,
    )
    for b in ("follow", "follow_lead"):
        write_tum(run / f"{b}_gt.tum", read_ground_truth(run / f"{b}.bag"))
    centerline = d / f"{track}.csv"
    load_track(track).to_csv(centerline)
    truth = json.loads((run / "truth.json").read_text())["camera"]
    t_info, t_ext = _truth_files(truth, d)
    cal = d / "cal"

    def label(name: str, *extra: str) -> Path:
        out = d / "labels" / name
        run_or_raise(
            [
                "autolabel",
                f"bag={run / 'follow.bag'}",
                f"poses={run / 'follow_gt.tum'}",
                f"lead_bag={run / 'follow_lead.bag'}",
                f"lead_poses={run / 'follow_lead_gt.tum'}",
                f"centerline={centerline}",
                f"out={out}",
                "progress=false",
                "force=true",
                *extra,
            ],
            log,
        )
        return out

    ref = label("truth", f"intrinsics={t_info}", f"extrinsics={t_ext}")
    res = {}
    for name, extra in (
        (
            "calibrated",
            (f"intrinsics={cal / 'camera_info.yaml'}", f"extrinsics={cal / 'extrinsics.yaml'}"),
        ),
        ("nominal", ()),
    ):
        b = compare_runs(CompareConfig(a=str(label(name, *extra)), b=str(ref)))["boxes"]
        res[name] = b
    return res


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cars", default="1,2,3,4,5")
    ap.add_argument("--work", default="")
    ap.add_argument("--out", default="benchmarks/results/bench_calibrate_camera.json")
    ap.add_argument("--labels", action="store_true", help="also the box labels of a follow run")
    ap.add_argument("--track", default="paper_oval")
    args = ap.parse_args()
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bench_calcam_"))
    rows = []
    for car in [int(c) for c in args.cars.split(",")]:
        row = one_car(work, car)
        if args.labels:
            row["boxes"] = label_boxes(work, car, args.track)
        print(json.dumps(row), flush=True)
        rows.append(row)
    print(
        f"\n{'car':>3} {'views':>5} {'RMS px':>6} | {'fx %':>6} {'fy %':>6} {'cx px':>6} {'cy px':>6} "
        f"{'k1':>7} (true) | {'roll':>6} {'pitch':>6} {'yaw':>6} deg | {'dx':>6} {'dy':>6} {'dz':>6} cm"
    )
    for r in rows:
        t = np.asarray(r["translation_m"]) * 100
        print(
            f"{r['car']:>3} {r['views']:>5} {r['rms_px']:6.3f} | {100 * r['fx_rel']:6.3f} "
            f"{100 * r['fy_rel']:6.3f} {r['cx_px']:6.2f} {r['cy_px']:6.2f} {r['k1']:7.4f} "
            f"({r['k1_true']:.3f}) | {r['roll_deg']:6.3f} {r['pitch_deg']:6.3f} {r['yaw_deg']:6.3f} | "
            f"{t[0]:6.2f} {t[1]:6.2f} {t[2]:6.2f} {'ok' if r['pass'] else 'FAIL'}"
        )
    if args.labels:
        print(
            f"\n{'car':>3} | box IoU vs the truth's camera: calibrated mean / min | nominal mean / min"
        )
        for r in rows:
            c, n = r["boxes"]["calibrated"], r["boxes"]["nominal"]
            print(
                f"{r['car']:>3} | {c['mean_iou']:.4f} / {c['min_iou']:.4f} | "
                f"{n['mean_iou']:.4f} / {n['min_iou']:.4f}"
            )
    ok = all(r["pass"] for r in rows)
    write_json(
        args.out,
        {
            "machine": platform.processor() or platform.machine(),
            "commit": git_commit(),
            "date": time.strftime("%Y-%m-%d"),
            "lines": LINES,
            "cars": rows,
            "all_pass": ok,
        },
    )
    print(f"all pass: {ok} -> {args.out}")


if __name__ == "__main__":
    main()
