"""The demo's first stages: the lab's calibration of its car (issue 19, docs/calibration.md).

``calibrate camera``: ``twopoint simulate scenario=calibration`` (the parked car's camera sees a
checkerboard held in ``calibration_poses`` poses, then laid on the ground and taped) and
``twopoint calibrate camera``. ``calibrate vehicle``: a human drive of ``calibration_drive_s``
at speeds varied on purpose, on a flat lot beside the track, camera off (``twopoint simulate
scenario=solo``), and ``twopoint calibrate vehicle``. Their files, under ``<out>/calibration/``,
are what the rest of the demo is given: the corpus's labels (``intrinsics=``, ``extrinsics=``),
the bundle (``camera_info=``, ``extrinsics=``, ``vehicle_file=``, ``trained_on=self``: the nets
learn this car's frames) and the centerline drives (``vehicle_file=``).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twopoint.errors import TwopointError
from twopoint.experiments.cli_runs import run_or_raise

CALIBRATION_STAGES = ("calibrate camera", "calibrate vehicle")
TRUTH = "truth.json"  # the simulator's truth: read for the report's comparison, never passed on
BOARD = ("9x6", 0.08)  # the printed board: inner corners, square (m); the scene's default
# the steering calibration drive: a human who varies the speed (2.4-5.2 m/s: the understeer needs
# the spread of v^2, docs/calibration.md), on a level, even lot (SAE J266-style steady turns)
VARIED_SPEED = ["driver.human_speed_mps=3.8", "driver.human_speed_sigma_mps=1.2"]
FLAT_LOT = ["terrain.undulation_m=0", "terrain.bump_m=0", "surface.friction_variation=0"]
CALIBRATION_DRIVE = [*FLAT_LOT, *VARIED_SPEED]


def calibrates(cfg: Any) -> bool:
    """Whether a demo runs the calibration stages (its ``calibrate=auto|true|false``; auto: for
    a drawn car only, docs/calibration.md)."""
    v = str(cfg.calibrate).strip().lower()
    if v == "auto":
        from twopoint.sim.car_identity import parse_car_id

        return parse_car_id(cfg.car_id) is not None
    if v in ("true", "false"):
        return v == "true"
    raise TwopointError(f"calibrate={cfg.calibrate}: expected auto, true or false")


@dataclass(frozen=True)
class CarCalibration:
    """The calibration files of the demo's car (empty strings: not calibrated, the nominal car)."""

    camera_info: str = ""
    extrinsics: str = ""
    vehicle: str = ""


def run_calibration_stages(cfg: Any, out: Path, runner: Any, log: Path) -> CarCalibration:
    """Append the calibration stages to ``runner``; the files the later stages take."""
    d = out / "calibration"
    world = [f"world={cfg.world_name}", f"car_id={cfg.car_id}", f"seed={cfg.seed}"]
    prog = "true" if cfg.progress else "false"

    def camera() -> dict[str, Any]:
        sim = d / "camera_sim"
        shutil.rmtree(sim, ignore_errors=True)  # a rerun of the stage starts over
        run_or_raise(
            [
                "simulate",
                "scenario=calibration",
                *world,
                f"calibration.board={BOARD[0]}",
                f"calibration.square_m={BOARD[1]}",
                f"calibration.poses={cfg.calibration_poses}",
                f"out={sim}",
                f"progress={prog}",
            ],
            log,
        )
        cal = d / "camera"
        run_or_raise(
            [
                "calibrate",
                "camera",
                f"bag={sim / 'calibration.bag'}",
                f"board={BOARD[0]}",
                f"square_m={BOARD[1]}",
                f"ground_board={sim / 'board_on_ground.yaml'}",
                f"out={cal}",
                f"progress={prog}",
                "overwrite=true",
            ],
            log,
        )
        rep = json.loads((cal / "calibration.json").read_text())
        truth = json.loads((sim / TRUTH).read_text())["camera"]  # for the report only
        return {
            "camera_info": str(cal / "camera_info.yaml"),
            "extrinsics": str(cal / "extrinsics.yaml"),
            "views": len(rep["views_used"]),
            "rms_px": rep["reprojection_rms_px"],
            "fit": {k: rep[k] for k in ("K", "D", "rpy_deg", "translation_m")},
            "truth": {k: truth[k] for k in ("K", "D", "rpy_deg", "translation_m")},
        }

    def vehicle() -> dict[str, Any]:
        sim = d / "vehicle_drive"
        shutil.rmtree(sim, ignore_errors=True)
        run_or_raise(
            [
                "simulate",
                "scenario=solo",
                *world,
                f"duration_s={cfg.calibration_drive_s}",
                "camera.enabled=false",
                *CALIBRATION_DRIVE,
                f"out={sim}",
                f"progress={prog}",
            ],
            log,
        )
        path = d / "vehicle.yaml"
        run_or_raise(
            ["calibrate", "vehicle", f"bag={sim / 'solo.bag'}", f"out={path}", "overwrite=true"],
            log,
        )
        fit = json.loads(path.with_suffix(".json").read_text())
        truth = json.loads((sim / TRUTH).read_text())["vehicle"]  # for the report only
        keys = ("steering_offset_rad", "steering_gain", "understeer_gradient_rad_per_mps2")
        return {
            "vehicle": str(path),
            "fit": {k: fit["fit"][k] for k in keys}
            | {k: fit[k] for k in ("actuation_delay_s", "servo_tau_s")},
            "truth": {
                k: truth.get(k, float("nan")) for k in (*keys, "actuation_delay_s", "servo_tau_s")
            },
        }

    runner.run("calibrate camera", camera)
    runner.run("calibrate vehicle", vehicle)
    cam, veh = runner.get("calibrate camera"), runner.get("calibrate vehicle")
    return CarCalibration(
        camera_info=cam.get("camera_info", ""),
        extrinsics=cam.get("extrinsics", ""),
        vehicle=veh.get("vehicle", ""),
    )


def calibration_report(runner: Any) -> list[str]:
    """The report's section on the calibration: what was measured beside the simulator's truth
    (which no stage after it is told)."""
    cam, veh = runner.get("calibrate camera"), runner.get("calibrate vehicle")
    if not cam and not veh:
        return []
    L = [
        "",
        "## Calibration: the car's camera and steering, measured",
        "",
        "The lab's routine before any data (docs/calibration.md): a checkerboard held before the "
        "parked car and laid on the ground (taped), and a human drive at varied speed on a flat "
        "lot. The corpus's labels, the bundle and every drive take these files; the simulator's "
        "truth (`truth.json`) is shown here for comparison only.",
        "",
        "| figure | measured | truth |",
        "|---|---|---|",
    ]
    if cam:
        f, t = cam["fit"], cam["truth"]
        L.append(f"| reprojection RMS [px] ({cam['views']} views) | {cam['rms_px']:.3f} | |")
        for name, i, j in (("fx", 0, 0), ("fy", 1, 1), ("cx", 0, 2), ("cy", 1, 2)):
            L.append(f"| {name} [px] | {f['K'][i][j]:.2f} | {t['K'][i][j]:.2f} |")
        L.append(f"| k1 | {f['D'][0]:.4f} | {t['D'][0]:.4f} |")
        for n, k in enumerate(("roll", "pitch", "yaw")):
            L.append(f"| mount {k} [deg] | {f['rpy_deg'][n]:.3f} | {t['rpy_deg'][n]:.3f} |")
        fm, tm = f["translation_m"], t["translation_m"]
        L.append(
            f"| mount x, y, z [m] | {fm[0]:.3f}, {fm[1]:.3f}, {fm[2]:.3f} | "
            f"{tm[0]:.3f}, {tm[1]:.3f}, {tm[2]:.3f} |"
        )
    if veh:
        f, t = veh["fit"], veh["truth"]
        L.append(
            f"| steering offset [mrad] | {1e3 * f['steering_offset_rad']:+.2f} | "
            f"{1e3 * t['steering_offset_rad']:+.2f} |"
        )
        L.append(f"| steering gain | {f['steering_gain']:.3f} | {t['steering_gain']:.3f} |")
        L.append(
            "| understeer gradient [mrad/(m/s^2)] | "
            f"{1e3 * f['understeer_gradient_rad_per_mps2']:.3f} | "
            f"{1e3 * t['understeer_gradient_rad_per_mps2']:.3f} |"
        )
        L.append(
            f"| actuation delay [ms] | {1e3 * f['actuation_delay_s']:.0f} | "
            f"{1e3 * t['actuation_delay_s']:.0f} |"
        )
        L.append(
            f"| servo lag [ms] | {1e3 * f['servo_tau_s']:.0f} | {1e3 * t['servo_tau_s']:.0f} |"
        )
    return L
