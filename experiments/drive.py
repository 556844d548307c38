"""Closed-loop driving of the simulated car by the car-side stack; metrics, bag and plots.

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
from omegaconf import MISSING

from twopoint.atomic import atomic_path, write_json
from twopoint.control.controllers import Controller, ControllerConfig
from twopoint.control.stack import CarConfig, CarStack, CenterlineSource, build_controller
from twopoint.errors import TwopointError
from twopoint.experiments.loop import LoopConfig, LoopResult, run_loop
from twopoint.experiments.metrics import RunMetrics, distance_to_recent_path, score_run
from twopoint.experiments.plots import plot_signals, plot_trajectory
from twopoint.localization.config import EstimatorConfig, SensorsConfig
from twopoint.sim.car_identity import TRUTH_FILE
from twopoint.sim.tracks import load_track
from twopoint.sim.world import WorldConfig
from twopoint.track import Track

MODES = ("centerline", "lanecost", "follow")
VISION_MODES = ("lanecost", "follow")
FULL_LOCK = 0.999  # |steering command| at or above this counts as full lock


@dataclass
class DriveConfig(LoopConfig, WorldConfig):
    """``twopoint drive`` (see module docstring): the loop, the car-side stack, and the world
    (the simulated car and sensors: the :class:`WorldConfig` fields, ``world=ideal|field``)."""

    mode: str = "centerline"  # centerline | lanecost | follow (the last two need bundle=)
    bundle: str = ""  # vision modes: the vehicle bundle (twopoint bundle build) the car runs
    threads: int = 1  # vision modes: onnxruntime threads per network
    # vision modes: the detector inline on its rate (repeatable) instead of on a worker thread
    detector_inline: bool = True
    # vision modes: runtime.features.filter for this drive (track | none); "" = the bundle's
    filter: str = ""
    track: str = "paper_oval"  # the TRUE track (built-in name or CSV): scores the run
    centerline: str = ""  # surveyed CSV the features use; "" = survey first; "truth" = debug
    seed: int = 0
    out: str = "drive_out"
    write_bag: bool = True
    fail_on_contact: bool = True  # a run with a boundary contact ends with an error (exit 2)
    label: str = ""  # free text copied into metrics.json (e.g. the swept value of a study)
    controller: ControllerConfig = (
        MISSING  # group configs/controller/: tpvdcm | pure_pursuit | stanley
    )
    car: CarConfig = field(default_factory=CarConfig)  # what the car-side stack is told
    # mode=centerline: the car's calibrated vehicle model (twopoint calibrate vehicle), its keys
    # replacing car.vehicle.*; the vision modes take the bundle's (bundle build vehicle_file=)
    vehicle_file: str = ""
    localizer: SensorsConfig = field(default_factory=SensorsConfig)  # the car's sensor set
    estimator: EstimatorConfig = field(default_factory=lambda: EstimatorConfig(progress=False))


def check_drive_config(cfg: DriveConfig) -> None:
    """Reject settings the loop cannot run, naming the field."""
    if cfg.mode not in MODES:
        raise TwopointError(f"mode={cfg.mode}: expected one of {', '.join(MODES)}")
    if cfg.mode in VISION_MODES and not cfg.bundle:
        raise TwopointError(f"mode={cfg.mode} needs bundle=<dir> (twopoint bundle build)")
    if cfg.mode in VISION_MODES and (cfg.perturb.noise_deg > 0 or cfg.perturb.drop_fraction > 0):
        raise TwopointError(f"perturb.*: applies to mode=centerline only, not mode={cfg.mode}")
    if cfg.mode not in VISION_MODES and cfg.perturb.frame_drop_fraction > 0:
        raise TwopointError("perturb.frame_drop_fraction: applies to mode=lanecost|follow only")
    if cfg.vehicle_file and cfg.mode in VISION_MODES:
        raise TwopointError(
            f"vehicle_file=: mode={cfg.mode} drives the bundle's vehicle model; give the file to "
            "twopoint bundle build vehicle_file="
        )
    if cfg.filter and cfg.mode not in VISION_MODES:
        raise TwopointError(f"filter={cfg.filter}: applies to mode=lanecost|follow only")
    if not isinstance(cfg.controller, ControllerConfig):
        raise TwopointError("controller=: choose one of tpvdcm, pure_pursuit, stanley")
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
    from twopoint.experiments.surveying import survey_track

    csv_path = survey_track(cfg.track, cfg.seed, out / "survey", cfg.progress, world=cfg)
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


def follow_metrics(result: LoopResult, true_track: Track, drv: np.ndarray) -> dict[str, Any]:
    """Following: the leading car's own lateral error, the follower's from the leading car's path
    (the path the lead drove in the 5 s before), and the gap between them (m)."""
    tr = result.trace
    t = tr.array("t_s")
    lead = np.c_[tr.array("lead_x_m"), tr.array("lead_y_m")]
    ego = np.c_[tr.array("x_m"), tr.array("y_m")]
    lead_abs = np.abs(true_track.project(lead[drv]).lateral_m)
    from_path = distance_to_recent_path(t[drv], ego[drv], t, lead, 5.0)
    gap = np.hypot(*(lead - ego)[drv].T)
    ok = np.isfinite(from_path)
    return {
        "lead_mean_abs_lateral_error_m": float(lead_abs.mean()),
        "lead_std_abs_lateral_error_m": float(lead_abs.std()),
        "mean_abs_error_from_lead_path_m": float(from_path[ok].mean()) if ok.any() else math.nan,
        "std_abs_error_from_lead_path_m": float(from_path[ok].std()) if ok.any() else math.nan,
        "gap_mean_m": float(gap.mean()),
        "gap_min_m": float(gap.min()),
        "gap_max_m": float(gap.max()),
    }


def _write_trace(path: Path, result: LoopResult) -> None:
    with atomic_path(path) as tmp, tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(result.trace.columns)
        for r in result.trace.rows:
            w.writerow([f"{v:.6g}" for v in r])


def drive_controller(cfg: DriveConfig) -> Controller:
    """The controller of ``cfg.controller`` (its ``_target_``) with the car's own vehicle model."""
    return build_controller(cfg.controller, cfg.car, cfg.speed)


def build_stack(cfg: DriveConfig, centerline: Track) -> CarStack:
    """The car-side stack of a drive: controller, centerline features, the online localizer."""
    if cfg.pose_source == "ground_truth":
        from twopoint.experiments.loop import GroundTruthEstimator

        estimator: object = GroundTruthEstimator()
    else:
        from twopoint.localization.online import OnlineEstimator

        estimator = OnlineEstimator(cfg.localizer, cfg.estimator)
    source = CenterlineSource(centerline, cfg.car.features)
    return CarStack(cfg.car, drive_controller(cfg), source, estimator)  # type: ignore[arg-type]


def drive(cfg: DriveConfig, remote: Any = None, scene: str = "") -> DriveOutcome:
    """Run the drive and write its outputs; returns the metrics and the trace.

    The output directory is created only once the inputs are accepted, and a run that leaves
    the track (a boundary contact) ends with TwopointError after its outputs are written.
    ``remote``: a stand-in for the car-side stack that drives from elsewhere (the ROS link of
    ``twopoint ros sim``), with the camera scene ``scene``; its caller checks ``cfg``.
    """
    if remote is None:
        check_drive_config(cfg)
    if cfg.vehicle_file:
        from twopoint.control.vehicle_model import load_vehicle_overrides

        cfg.car.vehicle = load_vehicle_overrides(cfg.vehicle_file, cfg.car.vehicle)
    out = Path(cfg.out)
    if out.exists() and not out.is_dir():
        raise TwopointError(f"out={out}: exists and is not a directory")
    true_track = load_track(cfg.track)
    created = not out.exists()
    try:
        outcome = _drive(cfg, out, true_track, remote, scene)
    except BaseException:
        if created and out.is_dir() and not any(out.iterdir()):
            out.rmdir()
        raise
    m = outcome.metrics
    if m.boundary_contacts and cfg.fail_on_contact:
        raise TwopointError(
            f"drive {outcome.result.stats.get('controller', cfg.controller.name)}: the car left the track: {m.boundary_contacts} boundary "
            f"contact(s), min clearance {m.min_clearance_m:.2f} m (outputs in {out})"
        )
    return outcome


def _drive(
    cfg: DriveConfig, out: Path, true_track: Track, remote: Any = None, scene: str = ""
) -> DriveOutcome:
    vision = cfg.mode in VISION_MODES and remote is None
    if (vision or remote is not None) and not cfg.centerline:
        centerline, source = true_track, ""  # the car needs none; the paper's measure is skipped
    else:
        centerline, source = resolve_centerline(cfg, true_track, out)
    if remote is not None:
        stack: Any = remote
        cfg.camera.enabled = bool(scene)
    elif vision:
        from twopoint.deploy.vehicle import runtime_from_bundle

        stack = runtime_from_bundle(
            cfg.bundle,
            cfg.mode,
            cfg.speed,
            cfg.threads,
            cfg.detector_inline,
            feature_filter=cfg.filter,
        )
        cfg.camera.enabled = True
        scene = "follow" if cfg.mode == "follow" else "solo"
    else:
        stack = build_stack(cfg, centerline)
    out.mkdir(parents=True, exist_ok=True)
    bag_path = out / "run.bag"
    try:
        if cfg.write_bag:
            from twopoint.bags import AtomicBagWriter

            with AtomicBagWriter(bag_path, overwrite=True) as writer:
                result = run_loop(true_track, stack, cfg, cfg, cfg.seed, writer.write, scene)
        else:
            result = run_loop(true_track, stack, cfg, cfg, cfg.seed, scene=scene)
    finally:
        if vision or remote is not None:
            stack.close()
    metrics, drv = score(result, true_track)
    tr = result.trace
    t = tr.array("t_s")[drv]
    lat = true_track.project(np.c_[tr.array("x_m")[drv], tr.array("y_m")[drv]]).lateral_m
    name = stack.controller.name
    title = (
        f"{name}, {cfg.mode} mode, {cfg.track}: mean |e| {metrics.mean_abs_lateral_error_m:.3f} m"
    )
    lead_xy = np.c_[tr.array("lead_x_m"), tr.array("lead_y_m")]
    has_lead = bool(np.isfinite(lead_xy[:, 0]).any())
    plot_trajectory(
        out / "trajectory.png",
        true_track,
        tr.array("x_m")[drv],
        tr.array("y_m")[drv],
        surveyed=centerline if centerline is not true_track else None,
        title=title,
        lead=lead_xy[drv] if has_lead else None,
    )
    frame_angles = None
    if vision and stack.stack.t0_ns is not None:  # each frame's own angles and the tracks'
        rows = stack.source.done
        ft = np.array([(r.stamp_ns - stack.stack.t0_ns) * 1e-9 for r in rows])
        keep = ft >= t[0]

        def col(name: str) -> np.ndarray:
            return np.array([getattr(r, name) for r in rows], dtype=float)[keep]

        frame_angles = {
            "t_s": ft[keep],
            "raw": (col("theta_near_raw_rad"), col("theta_far_raw_rad")),
            "track": (col("theta_near_track_rad"), col("theta_far_track_rad")),
        }
    plot_signals(
        out / "signals.png",
        t,
        tr.array("theta_near_rad")[drv],
        tr.array("theta_far_rad")[drv],
        tr.array("steering")[drv],
        lat,
        frame_angles,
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
    extra: dict[str, Any] = {}
    if vision:
        from twopoint.deploy.replay import write_frames_csv
        from twopoint.deploy.runtime import frame_summary

        write_frames_csv(out / "frames.csv", stack.source.done)
        files["frames"] = str(out / "frames.csv")
        extra.update(frame_summary(stack.source.done))
    if has_lead:
        extra.update(follow_metrics(result, true_track, drv))
    # the paper's measure: lateral error of the car from the SURVEYED centerline (its ground truth
    # there was the surveyed track); beside it the error from the true one (the run's score)
    xy = np.c_[tr.array("x_m")[drv], tr.array("y_m")[drv]]
    surveyed_abs = np.abs(centerline.project(xy).lateral_m) if source else np.full(1, np.nan)
    steer = np.abs(tr.array("steering")[drv])
    rate = np.diff(tr.array("steering")[drv]) * cfg.car.rate_hz  # command units per second
    est_err = tr.array("pose_err_m")[drv]  # estimate vs truth at the estimate's stamp
    yaw_err = tr.array("yaw_err_rad")[drv]
    report = {
        "mode": cfg.mode,
        "bundle": cfg.bundle,
        "track": cfg.track,
        "centerline": source,
        "pose_source": cfg.pose_source,
        "seed": cfg.seed,
        "speed_target_mps": cfg.speed,
        "rate_hz": cfg.car.rate_hz,
        "world": cfg.world_name,
        "label": cfg.label,
        "delay_estimation": cfg.car.delay_estimation.enabled,
        "vehicle_file": cfg.vehicle_file,
        "assumed_actuation_delay_s": cfg.car.vehicle.actuation_delay_s,
        "pose_available_at_s": result.estimator_init_s,
        "pose_error_rms_m": float(np.sqrt(np.mean(est_err**2))),
        "yaw_error_rms_deg": float(np.degrees(np.sqrt(np.mean(yaw_err**2)))),
        "yaw_error_max_deg": float(np.degrees(np.max(np.abs(yaw_err)))),
        **result.stats,
        "wall_s": result.wall_s,
        "perturb": asdict(cfg.perturb),
        **metrics.to_dict(),
        "mean_abs_lateral_error_surveyed_m": float(surveyed_abs.mean()),
        "std_abs_lateral_error_surveyed_m": float(surveyed_abs.std()),
        "max_abs_lateral_error_surveyed_m": float(surveyed_abs.max()),
        "full_lock_fraction": float(np.mean(steer >= FULL_LOCK)),
        "steering_rate_rms_per_s": float(np.sqrt(np.mean(rate**2))) if rate.size else math.nan,
        "steering_mean_abs_change": float(np.mean(np.abs(rate))) / cfg.car.rate_hz
        if rate.size
        else math.nan,
        "features_filter": stack.cfg.features.filter if vision else "",
        **extra,
        "files": files,
    }
    write_json(out / TRUTH_FILE, result.truth)  # for evaluation only: the car side never reads it
    files["truth"] = str(out / TRUTH_FILE)
    write_json(out / "metrics.json", report)
    return DriveOutcome(metrics, result, source, out, files)
