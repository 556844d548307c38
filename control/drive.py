"""``twopoint drive``: closed-loop driving of the simulated car; metrics, bag and plots.

``twopoint drive mode=centerline controller=tpvdcm laps=5 speed=4.0 track=paper_oval
centerline=<surveyed.csv> seed=0 out=<dir>`` writes ``<dir>/metrics.json``, ``<dir>/run.bag`` (every
sensor message, the commands, /pose_estimate), ``<dir>/trace.csv`` (per-tick log),
``<dir>/trajectory.png`` and ``<dir>/signals.png``.

The features come from the SURVEYED centerline (``centerline=``, from ``twopoint survey``), as on the
real track; the true track only scores the run. ``centerline=`` empty: a survey lap is simulated and
surveyed first (into ``<dir>/survey/``); ``centerline=truth`` uses the true track (debugging only,
like ``pose_source=ground_truth``).
"""

from __future__ import annotations

import csv
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twopoint.app import hydra_command
from twopoint.atomic import atomic_path, write_json
from twopoint.control.loop import LoopConfig, LoopResult, run_loop
from twopoint.control.metrics import RunMetrics, score_run
from twopoint.control.plots import plot_signals, plot_trajectory
from twopoint.errors import TwopointError
from twopoint.localization.config import EstimatorConfig, SensorsConfig
from twopoint.sim.sensors import SensorConfig
from twopoint.sim.track import Track, load_track
from twopoint.sim.vehicle import VehicleParams

MODES = ("centerline",)


@dataclass
class DriveConfig(LoopConfig):
    """``twopoint drive`` (see module docstring): the loop settings plus the world it runs in."""

    mode: str = "centerline"
    track: str = "paper_oval"  # the TRUE track (built-in name or CSV): scores the run
    centerline: str = ""  # surveyed CSV the features use; "" = survey first; "truth" = debug
    seed: int = 0
    out: str = "drive_out"
    write_bag: bool = True
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    localizer: SensorsConfig = field(default_factory=SensorsConfig)
    estimator: EstimatorConfig = field(default_factory=lambda: EstimatorConfig(progress=False))


def check_drive_config(cfg: DriveConfig) -> None:
    """Reject settings the loop cannot run, naming the field."""
    if cfg.mode not in MODES:
        raise TwopointError(
            f"mode={cfg.mode}: drive supports {', '.join(MODES)} (cost-map and detection features "
            "need the trained networks of models/)"
        )
    if cfg.laps < 1 and cfg.duration_s <= 0:
        raise TwopointError(f"laps={cfg.laps}: must be >= 1 (or set duration_s)")
    if not (cfg.speed > 0 and math.isfinite(cfg.speed)):
        raise TwopointError(f"speed={cfg.speed}: must be a positive speed in m/s")


def resolve_centerline(cfg: DriveConfig, true_track: Track, out: Path) -> tuple[Track, str]:
    """The centerline the features use and where it came from."""
    if cfg.centerline.lower() in ("truth", "true"):
        return true_track, "true track (debug)"
    if cfg.centerline:
        return load_track(cfg.centerline), cfg.centerline
    from twopoint.control.surveying import survey_track

    csv_path = survey_track(cfg.track, cfg.seed, out / "survey", progress=cfg.progress)
    return load_track(str(csv_path)), str(csv_path)


@dataclass
class DriveOutcome:
    metrics: RunMetrics
    result: LoopResult
    centerline_source: str
    out: Path
    files: dict[str, str]


def score(result: LoopResult, true_track: Track) -> tuple[RunMetrics, np.ndarray]:
    """Metrics over the ticks the controller was driving; also the boolean mask used."""
    tr = result.trace
    drv = tr.array("driving") > 0
    if not drv.any():
        raise TwopointError("drive: the localizer never initialised; no tick was driven")
    m = score_run(
        true_track,
        tr.array("t_s")[drv],
        tr.array("x_m")[drv],
        tr.array("y_m")[drv],
        tr.array("yaw_rad")[drv],
        tr.array("vx_mps")[drv],
    )
    return m, drv


def _write_trace(path: Path, result: LoopResult) -> None:
    with atomic_path(path) as tmp, tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(result.trace.columns)
        for r in result.trace.rows:
            w.writerow([f"{v:.6g}" for v in r])


def drive(cfg: DriveConfig) -> DriveOutcome:
    """Run the drive and write its outputs; returns the metrics and the trace."""
    check_drive_config(cfg)
    out = Path(cfg.out)
    if out.exists() and not out.is_dir():
        raise TwopointError(f"out={out}: exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    true_track = load_track(cfg.track)
    centerline, source = resolve_centerline(cfg, true_track, out)

    def make_estimator() -> Any:
        from twopoint.localization.online import OnlineEstimator

        return OnlineEstimator(cfg.localizer, cfg.estimator)

    bag_path = out / "run.bag"
    if cfg.write_bag:
        from twopoint.bags import AtomicBagWriter

        with AtomicBagWriter(bag_path, overwrite=True) as writer:
            result = run_loop(
                true_track,
                centerline,
                cfg,
                cfg.seed,
                cfg.vehicle,
                cfg.sensors,
                make_estimator,
                writer.write,
            )
    else:
        result = run_loop(
            true_track, centerline, cfg, cfg.seed, cfg.vehicle, cfg.sensors, make_estimator
        )
    metrics, drv = score(result, true_track)
    tr = result.trace
    t = tr.array("t_s")[drv]
    lat = true_track.project(np.c_[tr.array("x_m")[drv], tr.array("y_m")[drv]]).lateral_m
    title = f"{cfg.controller}, {cfg.mode} mode, {cfg.track}: mean |e| {metrics.mean_abs_lateral_error_m:.3f} m"
    plot_trajectory(
        out / "trajectory.png",
        true_track,
        tr.array("x_m")[drv],
        tr.array("y_m")[drv],
        surveyed=centerline if centerline is not true_track else None,
        title=title,
    )
    plot_signals(
        out / "signals.png",
        t,
        tr.array("theta_near_rad")[drv],
        tr.array("theta_far_rad")[drv],
        tr.array("steering")[drv],
        lat,
    )
    _write_trace(out / "trace.csv", result)
    files = {
        "metrics": str(out / "metrics.json"),
        "trace": str(out / "trace.csv"),
        "trajectory_png": str(out / "trajectory.png"),
        "signals_png": str(out / "signals.png"),
    }
    if cfg.write_bag:
        files["bag"] = str(bag_path)
    est_err = tr.array("pose_err_m")[drv]  # estimate vs truth at the estimate's stamp
    yaw_err = tr.array("yaw_err_rad")[drv]
    report = {
        "controller": cfg.controller,
        "mode": cfg.mode,
        "track": cfg.track,
        "centerline": source,
        "pose_source": cfg.pose_source,
        "seed": cfg.seed,
        "speed_target_mps": cfg.speed,
        "rate_hz": cfg.timing.rate_hz,
        "steering_gain_rad_per_torque": result.gain_rad_per_torque,
        "steering_gain_scale": cfg.steering.gain_scale,
        "pose_available_at_s": result.estimator_init_s,
        "pose_error_rms_m": float(np.sqrt(np.mean(est_err**2))),
        "yaw_error_rms_deg": float(np.degrees(np.sqrt(np.mean(yaw_err**2)))),
        "yaw_error_max_deg": float(np.degrees(np.max(np.abs(yaw_err)))),
        **result.stats,
        "wall_s": result.wall_s,
        "perturb": asdict(cfg.perturb),
        **metrics.to_dict(),
        "files": files,
    }
    write_json(out / "metrics.json", report)
    return DriveOutcome(metrics, result, source, out, files)


@hydra_command("drive", DriveConfig)
def main(cfg: DriveConfig) -> None:
    o = drive(cfg)
    m = o.metrics
    print(
        f"drive {cfg.controller}: {m.laps_completed} laps, mean |lateral error| "
        f"{m.mean_abs_lateral_error_m:.4f} m (std {m.std_abs_lateral_error_m:.4f}, max "
        f"{m.max_abs_lateral_error_m:.3f}), boundary contacts {m.boundary_contacts}, "
        f"lap times {', '.join(f'{v:.2f}' for v in m.lap_times_s)} s -> {o.out}/metrics.json"
    )


if __name__ == "__main__":
    main()
