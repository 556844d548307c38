"""Experiment 1 of the paper end to end, on embedded defaults (``twopoint demo``).

Stages (each through the public command it stands for, so the demo exercises what a user runs):

1. ``twopoint simulate scenario=survey`` - a slow survey lap of the simulated track;
2. ``twopoint simulate scenario=solo`` - a human-driven run (for the localizer's accuracy);
3. ``twopoint localize`` + ``twopoint localize evaluate`` on the solo run (batch GTSAM, ATE);
4. ``twopoint survey`` - the survey lap's localised centerline, as a track CSV;
5. ``twopoint drive`` - 5 CCW laps at 4 m/s, TPVDCM (Table I) in centerline mode on the SURVEYED
   centerline, with the online localizer in the loop; pure pursuit and Stanley on the same loop.

Writes ``<out>/report.md`` (the paper's figure beside ours, the plots) and prints a one-line
summary; exits non-zero if a stage failed. The simulated camera is off throughout: centerline mode
does not need images, and rendering them would dominate the run time.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twopoint.atomic import write_text
from twopoint.errors import TwopointError
from twopoint.experiments.cli_runs import run_or_raise
from twopoint.experiments.demo_calibration import (
    CALIBRATION_STAGES,
    CarCalibration,
    calibrates,
    calibration_report,
    run_calibration_stages,
)
from twopoint.sim.appearance import check_families
from twopoint.sim.world import WorldConfig

PAPER_MEAN_M = 0.2429
PAPER_STD_M = 0.1532
# the paper's experiments 2 and 3: mean absolute lateral error from the centerline (std), m
PAPER_VISION_M = {"lanecost": (0.3905, 0.2840), "follow": (0.4048, 0.2475)}
PAPER_LANE_SCORE = 0.97
PAPER_DETECTOR = {"iou": 0.50, "recall": 0.97, "precision": 0.92}


@dataclass
class DemoConfig(WorldConfig):
    """``twopoint demo`` (all defaults embedded; ``out=`` is the one most people change).

    ``world=field|ideal`` picks the world of every stage (the stages get ``world=<world_name>``;
    other world overrides stay with the demo's own config)."""

    out: str = "demo_out"
    track: str = "paper_oval"
    seed: int = 0
    survey_laps: float = 5.0  # averaged by `twopoint survey` (a person's wander: 1/sqrt(laps))
    solo_laps: float = 1.0
    laps: int = 5
    speed: float = 4.0
    baselines: list[str] = field(default_factory=lambda: ["pure_pursuit", "stanley"])
    progress: bool = True
    # the lab's calibration first (issue 19; experiments/demo_calibration.py): the car's camera
    # from a checkerboard, its steering from a human drive at varied speed; the labels, the bundle
    # and every drive take the files. auto: for a drawn car (car_id=<n>) only; the nominal
    # AutoRally is the car the configs describe, and its actuation (delay, trim) is drawn per run,
    # so a calibration drive's would not be the next run's. true | false: always | never
    calibrate: str = "auto"
    calibration_poses: int = 40  # the checkerboard's held poses (40-80 in practice)
    calibration_drive_s: float = 90.0  # the steering calibration's human drive
    # experiments 2 and 3: the labelled corpus, the two networks, the bundle, the vision drives
    vision: bool = True  # false: experiment 1 only (the stages above)
    corpus_seeds: list[int] = field(default_factory=lambda: [1, 2])
    corpus_val_seeds: list[int] = field(default_factory=lambda: [3])
    corpus_laps: float = 2.0
    # the corpus's runs: a human driver alone (lane labels) and behind a leading car (lane labels
    # and the boxes the detector learns); ``follow`` is needed, ``solo`` may be left out
    corpus_scenarios: list[str] = field(default_factory=lambda: ["solo", "follow"])
    # the corpus's appearance families (configs/appearance/; training families only)
    corpus_appearances: list[str] = field(default_factory=lambda: ["clean"])
    lanecost_steps: int = 3000  # sized for 2 CPU cores (the paper's recipe: experiment=paper_*)
    yolov2_steps: int = 800
    yolov2_size: list[int] = field(default_factory=lambda: [160, 128])  # width, height
    yolov2_cfg: str = "yolov2-tiny-voc"  # the detector's Darknet cfg: a shipped name or a path
    threads: int = 2  # torch threads of the training stages
    drive_overrides: list[str] = field(default_factory=list)  # more overrides of the vision drives
    # rerun only these stages (names as in report.md); the others' earlier results are reused
    stages: list[str] = field(default_factory=list)


@dataclass
class Stage:
    name: str
    ok: bool = False
    seconds: float = 0.0
    detail: str = ""
    data: dict[str, Any] = field(default_factory=dict)


class Runner:
    """Runs the stages in order; a stage is skipped when one it needs has failed.

    ``only``: run just these stages; any other is taken from its earlier result (``<out>/stages/
    <name>.json``, written when a stage passes) or, without one, counts as not run."""

    def __init__(self, log: Path, only: list[str] | None = None) -> None:
        self.stages: list[Stage] = []
        self.log = log
        self.only = list(only or [])
        self.saved = log.parent / "stages"

    def _saved(self, name: str) -> Path:
        return self.saved / f"{name.replace(' ', '_')}.json"

    def run(self, name: str, fn: Any, needs: tuple[str, ...] = ()) -> Stage:
        st = Stage(name)
        self.stages.append(st)
        if self.only and name not in self.only:
            prev = self._saved(name)
            if prev.is_file():
                saved = json.loads(prev.read_text())
                st.ok, st.data, st.seconds = True, saved["data"], saved["seconds"]
                st.detail = "reused"
            else:
                st.detail = "skipped: not in stages= and no earlier result"
            return st
        failed = [n for n in needs if not self.ok(n)]
        if failed:
            st.detail = f"skipped: needs {', '.join(failed)}"
            return st
        print(f"[demo] {name} ...", flush=True)
        t0 = time.perf_counter()
        try:
            st.data = fn() or {}
            st.ok = True
        except (TwopointError, OSError, RuntimeError, ValueError) as exc:
            st.detail = f"{type(exc).__name__}: {exc}".splitlines()[0]
        st.seconds = time.perf_counter() - t0
        if st.ok:
            self.saved.mkdir(parents=True, exist_ok=True)
            write_text(self._saved(name), json.dumps({"data": st.data, "seconds": st.seconds}))
        print(
            f"[demo] {name}: {'ok' if st.ok else 'FAILED ' + st.detail} ({st.seconds:.1f} s)",
            flush=True,
        )
        return st

    def ok(self, name: str) -> bool:
        return any(s.name == name and s.ok for s in self.stages)

    def get(self, name: str) -> dict[str, Any]:
        for s in self.stages:
            if s.name == name:
                return s.data
        return {}


def _centerline_deviation(surveyed_csv: Path, track: str) -> dict[str, float]:
    """How far the surveyed centerline lies from the true one (m)."""
    from twopoint.sim.tracks import load_track

    true, sv = load_track(track), load_track(str(surveyed_csv))
    d = np.abs(true.project(sv.xy_m).lateral_m)
    return {
        "survey_mean_abs_offset_m": float(d.mean()),
        "survey_max_abs_offset_m": float(d.max()),
        "survey_length_m": sv.length_m,
        "true_length_m": true.length_m,
    }


def _drive(
    cfg: DemoConfig, controller: str, centerline: Path, out: Path, log: Path, vehicle_file: str
) -> dict[str, Any]:
    """``twopoint drive`` of one controller on the surveyed centerline (the car's calibrated
    vehicle model ``vehicle_file``, if any); its metrics.json."""
    run_or_raise(
        [
            "drive",
            f"car_id={cfg.car_id}",
            *([f"vehicle_file={vehicle_file}"] if vehicle_file else []),
            f"controller={controller}",
            f"laps={cfg.laps}",
            f"speed={cfg.speed}",
            f"track={cfg.track}",
            f"centerline={centerline}",
            f"seed={cfg.seed}",
            f"out={out}",
            f"world={cfg.world_name}",
            f"progress={'true' if cfg.progress else 'false'}",
        ],
        log,
    )
    return json.loads((out / "metrics.json").read_text()) | {"dir": str(out)}


def _fmt(v: Any, nd: int = 4) -> str:
    if isinstance(v, float):
        return "n/a" if not math.isfinite(v) else f"{v:.{nd}f}"
    return str(v)


def write_report(cfg: DemoConfig, out: Path, runner: Runner) -> Path:
    """``<out>/report.md``: the paper's figure beside ours, the stages, the plots."""
    title = "the paper's three experiments" if cfg.vision else "experiment 1 of the paper"
    L: list[str] = [f"# twopoint demo: {title}", "", "## Experiment 1: centerline following", ""]
    d = runner.get("drive tpvdcm")
    L += [
        f"World `{cfg.world_name}` (configs/world/{cfg.world_name}.yaml), track `{cfg.track}`, {cfg.laps} laps "
        f"counter-clockwise at {cfg.speed} m/s, seed {cfg.seed}. "
        "TPVDCM with Table I (T_N 0.12 s, T_P 0.06 s, K_a 30, K_c 10, T_L 2.8 s, T_I 0.18 s), "
        "features from the *surveyed* centerline (l_n = 1 m, l_f = 3 m) and the online GTSAM pose, "
        "scored against the true track. The simulated camera is off in experiment 1: centerline "
        "mode does not use images.",
        "",
        "### Result",
        "",
        "The paper measured the error from its surveyed centerline (its ground truth); we report it "
        "from the surveyed centerline and from the true one (the simulator's): a person's survey lap "
        "lies off the true line by its wander.",
        "",
        "| | mean abs lateral error from the surveyed centerline [m] | from the true centerline [m] "
        "| std (true) [m] | max (true) [m] | boundary contacts | full lock |",
        "|---|---|---|---|---|---|---|",
        f"| paper (real AutoRally, ground-truth features) | {PAPER_MEAN_M} (std {PAPER_STD_M}) | n/a "
        "| n/a | n/a | 0 | n/a |",
    ]
    rows = [("ours (simulated AutoRally, TPVDCM)", d)]
    rows += [(f"ours, baseline {b}", runner.get(f"drive {b}")) for b in cfg.baselines]
    for name, m in rows:
        if m:
            L.append(
                f"| {name} | {_fmt(m.get('mean_abs_lateral_error_surveyed_m', float('nan')))} | "
                f"{_fmt(m['mean_abs_lateral_error_m'])} | {_fmt(m['std_abs_lateral_error_m'])} | "
                f"{_fmt(m['max_abs_lateral_error_m'], 3)} | {m['boundary_contacts']} | "
                f"{100 * m.get('full_lock_fraction', float('nan')):.1f} % |"
            )
    if d:
        L += [
            "",
            "How it steers: wheel angle = G x torque, with G = "
            f"{d['steering_gain_scale']:.2f} x the gain that gives a steady circle its steering "
            f"angle (kinematic angle x understeer factor {d['understeer_factor']:.3f}); the loop "
            "runs the model's lead-lag with a first-order hold, pre-compensates the servo lag, and "
            f"predicts the pose {d['predict_s']:.4f} s ahead through the commanded steering "
            "(actuation, half the 40 Hz period, the chassis yaw lag), so that the only delay in the "
            "loop the "
            "driver model sees is its own T_P. See docs/steering.md.",
            "",
            f"Actuation delay: drawn {1000 * d['actuation_delay_s']:.0f} ms, estimated online "
            f"{1000 * d['estimated_actuation_delay_s']:.0f} ms (the car is not told the drawn one).",
            "",
            f"Lap times [s]: {', '.join(f'{v:.2f}' for v in d['lap_times_s'])}; mean speed "
            f"{d['mean_speed_mps']:.2f} m/s; min clearance of the body to the edge "
            f"{d['min_clearance_m']:.2f} m. Steering gain {d['steering_gain_rad_per_torque']:.5f} rad "
            "per unit torque (docs/steering.md explains the derivation and its stability factor). "
            f"Online pose error during the drive: {d['pose_error_rms_m']:.3f} m RMS, heading "
            f"{d['yaw_error_rms_deg']:.2f} deg RMS.",
            "",
            "![trajectory](drive_tpvdcm/trajectory.png)",
            "",
            "![signals](drive_tpvdcm/signals.png)",
        ]
    L += calibration_report(runner)
    if cfg.vision:
        L += vision_report(runner)
    L += sim_to_real_report(cfg, runner)
    loc = runner.get("localize solo")
    sv = runner.get("survey")
    L += ["", "## Stages", "", "| stage | status | seconds | notes |", "|---|---|---|---|"]
    for s in runner.stages:
        note = s.detail
        if s.name == "localize solo" and loc:
            note = (
                f"batch ATE {loc.get('position_rmse_m', float('nan')):.4f} m RMSE (max "
                f"{loc.get('position_max_m', float('nan')):.4f}), heading "
                f"{loc.get('heading_rmse_deg', float('nan')):.2f} deg RMSE"
            )
        if s.name == "survey" and sv:
            note = (
                f"surveyed centerline vs true: mean {sv['survey_mean_abs_offset_m']:.3f} m, "
                f"max {sv['survey_max_abs_offset_m']:.3f} m"
            )
        status = "ok" if s.ok else ("skipped" if s.detail.startswith("skipped") else "FAILED")
        if s.ok and s.detail == "reused":
            status, note = "reused", "the result of an earlier run (not in stages=)"
        L.append(f"| {s.name} | {status} | {s.seconds:.1f} | {note} |")
    L.append("")
    path = out / "report.md"
    write_text(path, "\n".join(L) + "\n")
    return path


def sim_to_real_report(cfg: DemoConfig, runner: Runner) -> list[str]:
    """What of the field world's sim-to-real gap (docs/field_world.md) each drive met."""
    L = [
        "",
        "## The sim-to-real gap these runs met",
        "",
        f"World `{cfg.world_name}`: the car-side stack is told none of it (docs/field_world.md has "
        "the full table: terrain, RTK errors and latency, camera frames delivered 30-50 ms after "
        "exposure, a hand-driven survey lap, an unknown actuation delay and steering trim).",
        "",
        "| drive | actuation delay drawn / estimated [ms] | steering trim [deg] | servo tau [ms] |",
        "|---|---|---|---|",
    ]
    names = ["drive tpvdcm", *(f"drive {b}" for b in cfg.baselines)]
    if cfg.vision:
        names += ["drive lanecost", "drive follow"]
    for name in names:
        d = runner.get(name)
        if d and "actuation_delay_s" in d:
            L.append(
                f"| {name} | {1000 * d['actuation_delay_s']:.0f} / "
                f"{1000 * d.get('estimated_actuation_delay_s', float('nan')):.0f} | "
                f"{_fmt(d.get('steering_trim_deg', float('nan')), 2)} | "
                f"{1000 * d.get('servo_tau_s', float('nan')):.0f} |"
            )
    sv = runner.get("survey")
    if sv:
        L += [
            "",
            f"The surveyed centerline lies {sv['survey_mean_abs_offset_m']:.3f} m (mean) from the "
            "true one: the lane net learns the surveyed line, so a vision drive's error from the "
            "true centerline carries the survey's offset; from the surveyed one it does not.",
        ]
    return L


def vision_report(runner: Runner) -> list[str]:
    """The report's section on experiments 2 and 3 (the vision in the loop)."""
    L = ["", "## Experiments 2 and 3: the networks and the vision in the loop", ""]
    lane, det = runner.get("train lanecost"), runner.get("train yolov2")
    corpus = runner.get("corpus")
    if corpus:
        L += [
            f"Corpus: {len(corpus['runs'])} labelled runs ({', '.join(corpus['runs'])}), "
            f"{corpus['frames']} frames (`data/`). The networks are trained on 2 CPU cores for a "
            "few minutes (the demo's sizes; `experiment=paper_lanecost|paper_yolov2` hold the "
            "paper's recipes for a GPU) and scored on the validation runs.",
            "",
        ]
    L += ["| network | figure | paper | ours (validation runs) |", "|---|---|---|---|"]
    if lane:
        m = lane["metrics"]
        L.append(
            f"| lane net | score 1 - L1 | {PAPER_LANE_SCORE} | {_fmt(m.get('val/score', float('nan')))} |"
        )
        L.append(
            "| lane net | median theta_far error [deg] | n/a | "
            f"{_fmt(m.get('val/theta_far_deg_median', float('nan')), 2)} |"
        )
    if det:
        m = det["metrics"]
        for k in ("iou", "recall", "precision"):
            L.append(
                f"| YOLOv2-tiny | {k} | {PAPER_DETECTOR[k]} | {_fmt(m.get(f'val/{k}', float('nan')), 3)} |"
            )
    L += [
        "",
        "| mode | paper mean (std) [m] | ours from the surveyed centerline [m] | ours from the true "
        "centerline, mean (std) [m] | boundary contacts | notes |",
        "|---|---|---|---|---|---|",
    ]
    for mode in ("lanecost", "follow"):
        d = runner.get(f"drive {mode}")
        pm, ps = PAPER_VISION_M[mode]
        if not d:
            L.append(f"| {mode} | {pm} ({ps}) | not run | not run | | |")
            continue
        note = f"far point from the detector {100 * d.get('far_from_detector_fraction', 0):.0f} %"
        if mode == "follow" and "lead_mean_abs_lateral_error_m" in d:
            note += (
                f"; leading car's own error {_fmt(d['lead_mean_abs_lateral_error_m'], 3)} m; "
                f"from the leading car's path {_fmt(d['mean_abs_error_from_lead_path_m'], 3)} m; "
                f"gap {_fmt(d['gap_min_m'], 2)}-{_fmt(d['gap_max_m'], 2)} m"
            )
        lat = d.get("latency", {})
        if lat:
            note += f"; frame-to-command p99 {_fmt(lat.get('latency_ms_p99', float('nan')), 1)} ms"
        L.append(
            f"| {mode} | {pm} ({ps}) | {_fmt(d.get('mean_abs_lateral_error_surveyed_m', float('nan')))} "
            f"| {_fmt(d['mean_abs_lateral_error_m'])} ({_fmt(d['std_abs_lateral_error_m'])}) | "
            f"{d['boundary_contacts']} | {note} |"
        )
    for mode in ("lanecost", "follow"):
        if runner.get(f"drive {mode}"):
            L += ["", f"![{mode} trajectory](drive_{mode}/trajectory.png)", ""]
            L += [f"![{mode} signals](drive_{mode}/signals.png)"]
    return L


def run_demo(cfg: DemoConfig) -> tuple[Runner, Path]:
    out = Path(cfg.out)
    scen = list(cfg.corpus_scenarios)
    if cfg.vision and ("follow" not in scen or not set(scen) <= {"solo", "follow"}):
        raise TwopointError(
            f"corpus_scenarios={scen}: follow and optionally solo (the detector learns the "
            "leading car of the follow runs)"
        )
    if cfg.vision:  # the nets learn the training families only
        check_families("corpus_appearances", list(cfg.corpus_appearances), training=True)
    if out.exists() and not out.is_dir():
        raise TwopointError(f"out={out}: exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    log = out / "demo.log"
    if not cfg.stages or not log.exists():
        log.write_text("")
    unknown = [n for n in cfg.stages if n not in stage_names(cfg)]
    if unknown:
        raise TwopointError(
            f"stages={unknown}: unknown stage(s); the demo's are: {', '.join(stage_names(cfg))}"
        )
    runner = Runner(log, cfg.stages)
    sim = out / "sim"
    prog = "true" if cfg.progress else "false"
    cal, drive_needs = CarCalibration(), ("survey",)
    if calibrates(cfg):
        cal = run_calibration_stages(cfg, out, runner, log)
        drive_needs = ("survey", "calibrate vehicle")

    def simulate(scenario: str, laps: float) -> dict[str, Any]:
        bag = sim / f"{scenario}.bag"
        if bag.exists():
            bag.unlink()
        run_or_raise(
            [
                "simulate",
                f"scenario={scenario}",
                f"laps={laps}",
                f"seed={cfg.seed}",
                f"track={cfg.track}",
                f"out={sim}",
                f"world={cfg.world_name}",
                f"car_id={cfg.car_id}",
                "camera.enabled=false",
                f"progress={prog}",
            ],
            log,
        )
        return {"bag": str(bag)}

    runner.run("simulate survey", lambda: simulate("survey", cfg.survey_laps))
    runner.run("simulate solo", lambda: simulate("solo", cfg.solo_laps))

    def localize() -> dict[str, Any]:
        stem = out / "localize" / "solo"
        stem.parent.mkdir(parents=True, exist_ok=True)
        run_or_raise(["localize", f"bag={sim / 'solo.bag'}", f"out={stem}"], log)
        ev = out / "localize" / "solo_eval.json"
        run_or_raise(
            ["localize", "evaluate", f"est={stem}.tum", f"gt={sim / 'solo.bag'}", f"json_out={ev}"],
            log,
        )
        data = json.loads(ev.read_text())
        return {k: float(v) for k, v in data.items() if isinstance(v, (int, float))}

    runner.run("localize solo", localize, needs=("simulate solo",))
    centerline = out / "survey" / "centerline.csv"

    def survey() -> dict[str, Any]:
        centerline.parent.mkdir(parents=True, exist_ok=True)
        run_or_raise(["survey", f"bag={sim / 'survey.bag'}", f"out={centerline}"], log)
        return _centerline_deviation(centerline, cfg.track)

    runner.run("survey", survey, needs=("simulate survey",))
    runner.run(
        "drive tpvdcm",
        lambda: _drive(cfg, "tpvdcm", centerline, out / "drive_tpvdcm", log, cal.vehicle),
        needs=drive_needs,
    )
    for b in cfg.baselines:
        runner.run(
            f"drive {b}",
            lambda b=b: _drive(cfg, b, centerline, out / f"drive_{b}", log, cal.vehicle),
            needs=drive_needs,
        )
    if cfg.vision:
        from twopoint.experiments.demo_vision import run_vision_stages

        run_vision_stages(cfg, out, runner, centerline, log, cal)
    return runner, write_report(cfg, out, runner)


def stage_names(cfg: DemoConfig) -> list[str]:
    """Every stage of the demo, in order."""
    names = list(CALIBRATION_STAGES) if calibrates(cfg) else []
    names += ["simulate survey", "simulate solo", "localize solo", "survey", "drive tpvdcm"]
    names += [f"drive {b}" for b in cfg.baselines]
    if cfg.vision:
        from twopoint.experiments.demo_vision import VISION_STAGES

        names += list(VISION_STAGES)
    return names
