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
from twopoint.sim.world import WorldConfig

PAPER_MEAN_M = 0.2429
PAPER_STD_M = 0.1532


@dataclass
class DemoConfig(WorldConfig):
    """``twopoint demo`` (all defaults embedded; ``out=`` is the one most people change).

    ``world=field|ideal`` picks the world of every stage (the stages get ``world=<world_name>``;
    other world overrides stay with the demo's own config)."""

    out: str = "demo_out"
    track: str = "paper_oval"
    seed: int = 0
    survey_laps: float = 1.0
    solo_laps: float = 1.0
    laps: int = 5
    speed: float = 4.0
    baselines: list[str] = field(default_factory=lambda: ["pure_pursuit", "stanley"])
    progress: bool = True


@dataclass
class Stage:
    name: str
    ok: bool = False
    seconds: float = 0.0
    detail: str = ""
    data: dict[str, Any] = field(default_factory=dict)


class Runner:
    """Runs the stages in order; a stage is skipped when one it needs has failed."""

    def __init__(self, log: Path) -> None:
        self.stages: list[Stage] = []
        self.log = log

    def run(self, name: str, fn: Any, needs: tuple[str, ...] = ()) -> Stage:
        st = Stage(name)
        self.stages.append(st)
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
    cfg: DemoConfig, controller: str, centerline: Path, out: Path, log: Path
) -> dict[str, Any]:
    """``twopoint drive`` of one controller on the surveyed centerline; its metrics.json."""
    run_or_raise(
        [
            "drive",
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
    L: list[str] = ["# twopoint demo: experiment 1 of the paper (centerline following)", ""]
    d = runner.get("drive tpvdcm")
    L += [
        f"World `{cfg.world_name}` (configs/world/{cfg.world_name}.yaml), track `{cfg.track}`, {cfg.laps} laps "
        f"counter-clockwise at {cfg.speed} m/s, seed {cfg.seed}. "
        "TPVDCM with Table I (T_N 0.12 s, T_P 0.06 s, K_a 30, K_c 10, T_L 2.8 s, T_I 0.18 s), "
        "features from the *surveyed* centerline (l_n = 1 m, l_f = 3 m) and the online GTSAM pose, "
        "scored against the true track. The simulated camera is off in this demo: centerline mode "
        "does not use images.",
        "",
        "## Result",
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
        L.append(f"| {s.name} | {status} | {s.seconds:.1f} | {note} |")
    L.append("")
    path = out / "report.md"
    write_text(path, "\n".join(L) + "\n")
    return path


def run_demo(cfg: DemoConfig) -> tuple[Runner, Path]:
    out = Path(cfg.out)
    if out.exists() and not out.is_dir():
        raise TwopointError(f"out={out}: exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    log = out / "demo.log"
    log.write_text("")
    runner = Runner(log)
    sim = out / "sim"
    prog = "true" if cfg.progress else "false"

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
        lambda: _drive(cfg, "tpvdcm", centerline, out / "drive_tpvdcm", log),
        needs=("survey",),
    )
    for b in cfg.baselines:
        runner.run(
            f"drive {b}",
            lambda b=b: _drive(cfg, b, centerline, out / f"drive_{b}", log),
            needs=("survey",),
        )
    return runner, write_report(cfg, out, runner)
