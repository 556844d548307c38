"""Localise a bag and write its outputs (``twopoint localize bag=<in.bag> out=<stem> mode=<batch|online|dead_reckoning>``).

``mode=dead_reckoning`` (:mod:`twopoint.localization.dead_reckoning`) ignores GPS and writes the
same three outputs; its poses are in the no-GPS frame of :func:`online.output_frame`.

Writes ``<stem>.tum`` (base_link in ENU, IMU rate), ``<stem>.json`` (origin, counts, outages, run
time) and ``<stem>.bag`` (/pose_estimate nav_msgs/Odometry). Without GPS the poses are in the frame
the JSON states (``frame``, ``frame_description``: origin at the first pose) and
``enu_origin_lla`` is null. The three files appear together or not at all
(``twopoint.atomic.atomic_paths``); ``out=`` is checked before the fusion.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path
from typing import Any

import numpy as np

from twopoint.atomic import atomic_paths
from twopoint.errors import TwopointError
from twopoint.localization.config import LocalizeConfig
from twopoint.localization.dead_reckoning import dead_reckon
from twopoint.localization.io import write_json, write_pose_bag
from twopoint.localization.mounting import resolve_mounting
from twopoint.localization.online import output_frame
from twopoint.localization.pipeline import (
    LocalizationResult,
    localize_samples,
    read_samples,
    withheld_fix_errors,
)
from twopoint.outputs import OutputLock, check_parent_writable
from twopoint.poses import write_tum


def _latency_ms(lat_ns: list[int]) -> dict[str, float] | None:
    """Median and max of a receiver's latency: a fix's record (arrival) time minus its stamp."""
    if not lat_ns:
        return None
    a = np.asarray(lat_ns, dtype=float) * 1e-6
    return {"median": float(np.median(a)), "max": float(a.max())}


def report(res: LocalizationResult, bag: str, lever_m: list[float] | None = None) -> dict[str, Any]:
    """The JSON summary of a run."""
    lat = np.array(res.update_latency_s) * 1e3
    out: dict[str, Any] = {
        "bag": str(bag),
        "mode": res.mode,
        "enu_origin_lla": list(res.origin_lla) if res.origin_lla is not None else None,
        "frame": res.frame[0],
        "frame_description": res.frame[1],
        "poses": len(res.trajectory),
        "states": res.states,
        "gps_fixes_used": res.gps_used,
        "gps_fixes_rejected": res.gps_rejected,
        "gps_fixes_no_fix": res.gps_no_fix,
        "gps_fixes_by_status": {str(k): v for k, v in sorted(res.gps_by_status.items())},
        "gps_fixes_not_rtk_fixed": sum(v for k, v in res.gps_by_status.items() if k < 2),
        "gps_latency_ms": _latency_ms(res.gps_latency_ns),
        "gps_fixes_before_first_state": res.gps_before_first_state,
        "gps_fixes_withheld": res.gps_withheld,
        "out_of_order_stamps": res.out_of_order,
        "outages_s": [[round(a, 3), round(b, 3)] for a, b in res.outages],
        "t_start_ns": res.t_start_ns,
        "run_time_s": round(res.run_time_s, 3),
    }
    wh = withheld_fix_errors(res, np.asarray(lever_m or [0.0, 0.0, 0.0]))
    if wh is not None:
        out["withheld_fix_error_horizontal"] = wh
    if len(lat):
        out["update_latency_ms"] = {
            "median": float(np.median(lat)),
            "p99": float(np.percentile(lat, 99)),
        }
    if res.mounting is not None:
        out["imu_mounting"] = res.mounting.report()
    out["sigmas"] = res.sigmas
    out["residuals"] = res.residuals
    out["warnings"] = res.warnings
    return out


def _dead_reckoning(cfg: LocalizeConfig) -> tuple[Any, dict[str, Any]]:
    """The dead-reckoned trajectory of ``cfg.bag`` and its JSON report (GPS ignored)."""
    t_start = time.perf_counter()
    sensors = copy.deepcopy(cfg.sensors)
    sensors.topics.gps = None
    samples, parser = read_samples(cfg.bag, sensors, cfg.estimator.progress)
    sensors, mounting = resolve_mounting(samples, sensors)
    dr = dead_reckon(samples, sensors, mounting)
    frame = output_frame(sensors)
    rep: dict[str, Any] = {
        "bag": str(cfg.bag),
        "mode": "dead_reckoning",
        "enu_origin_lla": None,
        "frame": frame[0],
        "frame_description": frame[1],
        "poses": len(dr.trajectory),
        "attitude_source": dr.attitude_source,
        "gyro_bias_rps": dr.gyro_bias_rps,
        "gyro_bias_from_rest": dr.gyro_bias_from_rest,
        "distance_m": round(dr.distance_m, 3),
        "imu_mounting": mounting.report(),
        "imu_messages": parser.stats.imu,
        "wheel_messages": parser.stats.wheel,
        "out_of_order_stamps": dict(parser.stats.out_of_order),
        "t_start_ns": int(dr.trajectory.t_ns[0]),
        "run_time_s": round(time.perf_counter() - t_start, 3),
    }
    return dr.trajectory, rep


def check_outputs(outputs: list[Path], overwrite: bool) -> None:
    """TwopointError unless each output can be written: its directory is one (or can be made), it
    is not a directory, and it does not exist (or ``overwrite``)."""
    for p in outputs:
        check_parent_writable(p)
        if p.is_dir():
            raise TwopointError(f"{p}: is a directory; choose another out= stem")
        if p.exists() and not overwrite:
            raise TwopointError(f"{p}: exists; pass overwrite=true")


def run(cfg: LocalizeConfig) -> dict[str, Any]:
    """Localise ``cfg.bag`` and write the three outputs; returns the JSON report."""
    if cfg.out in ("", "???"):
        raise TwopointError("out=<stem> is required")
    if cfg.mode not in ("batch", "online", "dead_reckoning"):
        raise TwopointError(f"mode={cfg.mode}: expected batch, online or dead_reckoning")
    stem = Path(cfg.out)
    pose_bag = stem.with_name(stem.name + ".bag")
    if pose_bag.exists() and pose_bag.resolve() == Path(cfg.bag).resolve():
        raise TwopointError(
            f"out={cfg.out} would write {pose_bag} over the input bag; choose another out= stem"
        )
    outputs = [stem.with_name(stem.name + suffix) for suffix in (".tum", ".json", ".bag")]
    check_outputs(outputs, cfg.overwrite)  # before the fusion, not after it
    with OutputLock(stem):
        if cfg.mode == "dead_reckoning":
            tr, rep = _dead_reckoning(cfg)
        else:
            samples, parser = read_samples(cfg.bag, cfg.sensors, cfg.estimator.progress)
            res = localize_samples(
                samples,
                parser,
                cfg.sensors,
                cfg.estimator,
                cfg.mode,
                cfg.withhold_gps_after_s,
                timing=True,
            )
            tr = res.trajectory
            rep = report(res, cfg.bag, cfg.sensors.gps.base_p_antenna_m)
        if len(tr) == 0:
            raise TwopointError(f"{cfg.bag}: no poses estimated")
        check_outputs(outputs, cfg.overwrite)
        # the three files appear together or not at all
        with atomic_paths(outputs) as (tum, js, bag):
            write_tum(tum, tr)
            write_pose_bag(bag, tr.t_ns, tr.world_T_base, tr.velocity_world)
            write_json(js, rep)
    return rep
