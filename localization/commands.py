"""The localization commands: ``twopoint localize``, ``localize evaluate``, ``survey`` (thin mains)."""

from __future__ import annotations

import sys

from twopoint.app import hydra_command
from twopoint.errors import TwopointError
from twopoint.localization import evaluate
from twopoint.localization.config import EvaluateConfig, LocalizeConfig, SurveyConfig
from twopoint.localization.localize import run
from twopoint.localization.survey import survey_centerline


@hydra_command("localize", LocalizeConfig)
def localize_main(cfg: LocalizeConfig) -> None:
    """Localise a bag; print the counts and where the outputs went."""
    rep = run(cfg)
    if rep["mode"] == "dead_reckoning":
        print(
            f"dead_reckoning: {rep['poses']} poses, {rep['distance_m']} m, attitude from "
            f"{rep['attitude_source']}, {rep['run_time_s']} s -> {cfg.out}.tum/.json/.bag"
        )
        print(f"no GPS: poses in frame {rep['frame']} ({rep['frame_description']})")
        _mounting_note(rep)
        return
    print(
        f"{rep['mode']}: {rep['poses']} poses, {rep['states']} states, GPS used {rep['gps_fixes_used']}, "
        f"rejected {rep['gps_fixes_rejected']}, no-fix {rep['gps_fixes_no_fix']}, "
        f"outages {rep['outages_s']}, {rep['run_time_s']} s -> {cfg.out}.tum/.json/.bag"
    )
    if rep["frame"] != "enu":
        print(f"no GPS: poses in frame {rep['frame']} ({rep['frame_description']})")
    if "withheld_fix_error_horizontal" in rep:
        w = rep["withheld_fix_error_horizontal"]
        print(
            f"withheld fixes: final error {w['final_m']:.2f} m, RMS {w['rms_m']:.2f} m, max {w['max_m']:.2f} m"
        )
    if rep["out_of_order_stamps"]:
        print(f"out-of-order stamps dropped: {rep['out_of_order_stamps']}")
    _mounting_note(rep)
    for line in rep.get("warnings", []):
        print(f"twopoint localize: warning: {line}", file=sys.stderr)


def _mounting_note(rep: dict) -> None:
    """One line when the IMU mounting was estimated rather than given."""
    m = rep.get("imu_mounting")
    if m and m["source"] == "estimated":
        rest = "at rest" if m["gravity_window_at_rest"] else "NOT at rest (no still second found)"
        yaw = "from motion" if m["yaw_from"] == "motion" else "assumed 0 (too little motion)"
        print(
            f"IMU mounting not given (sensors.imu.base_rpy_imu_rad=null): estimated roll, pitch "
            f"from gravity {rest}, yaw {yaw}: rpy {m['base_rpy_imu_rad']} rad",
            file=sys.stderr,
        )


@hydra_command("survey", SurveyConfig)
def survey_main(cfg: SurveyConfig) -> None:
    """Localise a survey lap and write its centerline CSV."""
    if cfg.out in ("", "???"):
        raise TwopointError("out=<centerline.csv> is required")
    track = survey_centerline(cfg.bag, cfg)
    track.to_csv(cfg.out, step_m=cfg.spacing_m)
    print(f"{track!r} -> {cfg.out}")


@hydra_command("localize_evaluate", EvaluateConfig)
def evaluate_main(cfg: EvaluateConfig) -> None:
    """Errors of an estimated trajectory against ground truth; refuses a low coverage."""
    res = evaluate.run(cfg)
    print(evaluate.table(res))
    evaluate.check_coverage(res, cfg.min_coverage)
