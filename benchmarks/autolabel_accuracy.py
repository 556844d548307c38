"""The autolabel issue's accuracy figures on 5-lap field-world following runs.

``python benchmarks/autolabel_accuracy.py [--seeds 4,6] [--laps 5] [--work DIR]`` per seed:
simulates a following run and a survey lap (``twopoint simulate``, field world), localizes both
cars' bags in batch mode and surveys the centerline (``twopoint localize``, ``twopoint survey``),
then labels the run four ways with ``twopoint autolabel``:
- from the estimated poses (what a lab gets) and from the ground-truth poses (same surveyed
  centerline, same true calibration), compared with ``autolabel compare``: cost-map row minima
  within 1 px on rows 0-60 from the bottom, the lane's shift across itself there (defined
  where the lane runs along the rows, unlike a row's minimum), box IoU, boxes in one labelling only;
- from the ground truth with an extrinsics file 1 degree off in pitch, and 2 cm off in the
  mount's height: what such calibration errors cost in box IoU;
and reports the distance of the surveyed centerline from the true one. Table + JSON
(``benchmarks/results/autolabel_accuracy.json``).

A drawn car (issue 19): ``--car-id N --calibration <calibrate camera out dir>`` simulates car N
(``car_id=N``) and labels the estimated poses twice, with the calibration's camera and with the
nominal one (the bag's CameraInfo and the packaged mount), against labels of the ground truth
through the truth's camera (``truth.json``, read here only).
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
from pathlib import Path

import numpy as np

from twopoint.atomic import write_json
from twopoint.autolabel.compare import CompareConfig, compare_runs
from twopoint.experiments.cli_runs import run_or_raise
from twopoint.poses import read_ground_truth, write_tum
from twopoint.sim.tracks import load_track
from twopoint.track import Track

CALIBRATION_ERRORS = {
    "pitch_plus_1deg": "translation_m: [0.127, 0.0, 0.216]\nrpy_deg: [0.0, 9.0, 0.0]\n",
    "mount_z_plus_2cm": "translation_m: [0.127, 0.0, 0.236]\nrpy_deg: [0.0, 8.0, 0.0]\n",
}


def one_seed(
    work: Path, seed: int, laps: float, track: str, car_id: str = "", calibration: str = ""
) -> dict:
    d = work / (f"car{car_id}_seed{seed}" if car_id else f"seed{seed}")
    car = [f"car_id={car_id}"] if car_id else []
    log = d / "log.txt"
    d.mkdir(parents=True, exist_ok=True)
    run, survey = d / "run", d / "survey"
    if not (run / "follow.bag").is_file():
        run_or_raise(
            [
                "simulate",
                "scenario=follow",
                *car,
                f"laps={laps}",
                f"seed={seed}",
                f"track={track}",
                f"out={run}",
                "progress=false",
            ],
            log,
        )
    if not (survey / "survey.bag").is_file():
        run_or_raise(
            [
                "simulate",
                "scenario=survey",
                *car,
                f"seed={seed + 100}",
                f"track={track}",
                f"out={survey}",
                "progress=false",
            ],
            log,
        )
    centerline = survey / "centerline.csv"
    if not centerline.is_file():
        run_or_raise(["survey", f"bag={survey / 'survey.bag'}", f"out={centerline}"], log)
    for b in ("follow", "follow_lead"):
        if not (run / f"{b}_poses.tum").is_file():
            run_or_raise(
                [
                    "localize",
                    f"bag={run / (b + '.bag')}",
                    f"out={run / (b + '_poses')}",
                    "mode=batch",
                    "estimator.progress=false",
                ],
                log,
            )
        if not (run / f"{b}_gt.tum").is_file():
            write_tum(run / f"{b}_gt.tum", read_ground_truth(run / f"{b}.bag"))

    def label(name: str, kind: str, *extra: str) -> Path:
        out = d / "data" / name
        run_or_raise(
            [
                "autolabel",
                f"bag={run / 'follow.bag'}",
                f"poses={run / f'follow_{kind}.tum'}",
                f"lead_bag={run / 'follow_lead.bag'}",
                f"lead_poses={run / f'follow_lead_{kind}.tum'}",
                f"centerline={centerline}",
                f"out={out}",
                "progress=false",
                "force=true",
                *extra,
            ],
            log,
        )
        return out

    if car_id:
        from bench_calibrate_camera import _truth_files

        truth = json.loads((run / "truth.json").read_text())["camera"]
        t_info, t_ext = _truth_files(truth, d)
        gt = label("ground_truth", "gt", f"intrinsics={t_info}", f"extrinsics={t_ext}")
        res: dict = {}
        if calibration:
            cal = Path(calibration)
            est = label(
                "estimated",
                "poses",
                f"intrinsics={cal / 'camera_info.yaml'}",
                f"extrinsics={cal / 'extrinsics.yaml'}",
            )
            res["estimated_vs_ground_truth"] = compare_runs(CompareConfig(a=str(est), b=str(gt)))
        nominal = label("estimated_nominal_camera", "poses")
        res["nominal_camera_vs_ground_truth"] = compare_runs(
            CompareConfig(a=str(nominal), b=str(gt))
        )
    else:
        est, gt = label("estimated", "poses"), label("ground_truth", "gt")
        res = {"estimated_vs_ground_truth": compare_runs(CompareConfig(a=str(est), b=str(gt)))}
        for name, text in CALIBRATION_ERRORS.items():
            ext = d / f"{name}.yaml"
            ext.write_text(text)
            off = label(name, "gt", f"extrinsics={ext}")
            res[name] = compare_runs(CompareConfig(a=str(off), b=str(gt)))["boxes"]
        res["lead_height_alignment"] = json.loads((est / "manifest.json").read_text()).get(
            "lead_height_alignment"
        )
    true, surveyed = load_track(track), Track.from_csv(centerline)
    dist = np.abs(true.project(surveyed.xy_m).lateral_m)
    res["surveyed_centerline_from_true_m"] = {"mean": float(dist.mean()), "max": float(dist.max())}
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="4,6")
    ap.add_argument("--laps", type=float, default=5.0)
    ap.add_argument("--track", default="paper_oval")
    ap.add_argument("--work", default="")
    ap.add_argument("--car-id", default="", help="a drawn car (issue 19); default the nominal")
    ap.add_argument("--calibration", default="", help="its twopoint calibrate camera out dir")
    ap.add_argument("--results", default="benchmarks/results/autolabel_accuracy.json")
    a = ap.parse_args()
    work = Path(a.work or tempfile.mkdtemp(prefix="autolabel_accuracy_"))
    rows = {
        int(s): one_seed(work, int(s), a.laps, a.track, a.car_id, a.calibration)
        for s in a.seeds.split(",")
    }
    if a.car_id:
        print(f"car {a.car_id}, {a.track}: estimated poses, calibrated / nominal camera vs truth")
        print(
            f"{'seed':>4} {'rows<=1px %':>11} {'shift<=1px %':>12} {'IoU cal':>8} {'min':>6} "
            f"{'IoU nominal':>11}"
        )
        for s, r in rows.items():
            e = r.get("estimated_vs_ground_truth")
            n = r["nominal_camera_vs_ground_truth"]
            cm = (e or n)["costmap"]
            print(
                f"{s:>4} {100 * cm['fraction_within_tolerance']:>11.2f} "
                f"{100 * cm['lane_shift_fraction_within_tolerance']:>12.2f} "
                f"{e['boxes']['mean_iou'] if e else float('nan'):>8.4f} "
                f"{e['boxes']['min_iou'] if e else float('nan'):>6.3f} "
                f"{n['boxes']['mean_iou']:>11.4f}"
            )
        write_json(
            a.results,
            {
                "machine": platform.processor() or platform.machine(),
                "laps": a.laps,
                "track": a.track,
                "car_id": a.car_id,
                "calibration": a.calibration,
                "seeds": rows,
            },
        )
        print(f"-> {a.results}")
        return
    print(
        f"{'seed':>4} {'rows<=1px %':>11} {'shift<=1px %':>12} {'mean px':>7} {'IoU est':>8} "
        f"{'min':>6} {'one only':>8} {'IoU +1deg':>9} {'IoU +2cm':>8} {'survey mean m':>13}"
    )
    for s, r in rows.items():
        e = r["estimated_vs_ground_truth"]
        print(
            f"{s:>4} {100 * e['costmap']['fraction_within_tolerance']:>11.2f} "
            f"{100 * e['costmap']['lane_shift_fraction_within_tolerance']:>12.2f} "
            f"{e['costmap']['row_min_col_diff_mean_px']:>7.3f} {e['boxes']['mean_iou']:>8.4f} "
            f"{e['boxes']['min_iou']:>6.3f} {e['boxes']['frames_with_one_only_away_from_border']:>8} "
            f"{r['pitch_plus_1deg']['mean_iou']:>9.4f} {r['mount_z_plus_2cm']['mean_iou']:>8.4f} "
            f"{r['surveyed_centerline_from_true_m']['mean']:>13.4f}"
        )
    write_json(
        a.results,
        {
            "machine": platform.processor() or platform.machine(),
            "laps": a.laps,
            "track": a.track,
            "seeds": rows,
        },
    )
    print(f"-> {a.results}")


if __name__ == "__main__":
    main()
