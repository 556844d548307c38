"""``twopoint calibrate camera bag=<bag> board=<cols>x<rows> square_m=<m>
ground_board=<board_on_ground.yaml> out=<dir>``: camera_info.yaml, extrinsics.yaml, a JSON report
and a PNG of the detected corners (calibration/camera.py)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from twopoint.app import hydra_command
from twopoint.atomic import atomic_paths
from twopoint.autorally import FRAME_CAMERA, TOPIC_CAMERA_INFO, TOPIC_IMAGE_COMPRESSED
from twopoint.calibration import camera as cc
from twopoint.camera import load_extrinsics, mount_rpy_deg
from twopoint.checkerboard import Board
from twopoint.errors import TwopointError
from twopoint.provenance import git_commit

OUTPUTS = ("camera_info.yaml", "extrinsics.yaml", "calibration.json", "corners.png")


@dataclass
class CalibrateCameraConfig:
    """A checkerboard recording in, the camera's intrinsics and mount out.

    ``ground_board``: the board laid on the ground, as noted (sim: ``board_on_ground.yaml`` of
    ``twopoint simulate scenario=calibration``). ``nominal_extrinsics``: the mount to choose the
    board's half turn by ('' = the packaged AutoRally mount). One frame is tried at most every
    ``min_interval_s``.
    """

    bag: str = "???"
    board: str = "9x6"
    square_m: float = 0.08
    ground_board: str = "???"
    out: str = "???"
    topic: str = TOPIC_IMAGE_COMPRESSED
    info_topic: str = TOPIC_CAMERA_INFO
    nominal_extrinsics: str = ""
    camera_name: str = FRAME_CAMERA
    min_interval_s: float = 0.25
    min_views: int = 15
    overwrite: bool = False
    progress: bool = True


def calibrate_camera(cfg: CalibrateCameraConfig) -> dict:
    """Run the calibration and write its four files together; returns the report."""
    for key in ("bag", "ground_board", "out"):
        if getattr(cfg, key) in ("", "???"):
            raise TwopointError(f"{key}= is required")
    board = Board.parse(cfg.board, cfg.square_m)
    placements = cc.load_ground_board(cfg.ground_board, board)
    if not Path(cfg.bag).is_file():
        raise TwopointError(f"{cfg.bag}: bag not found")
    out = Path(cfg.out)
    if out.exists() and not out.is_dir():
        raise TwopointError(f"out={out}: exists and is not a directory")
    existing = [n for n in OUTPUTS if (out / n).exists()]
    if existing and not cfg.overwrite:
        raise TwopointError(f"{out / existing[0]}: exists; overwrite=true to replace")
    nominal = load_extrinsics(cfg.nominal_extrinsics or None)
    views, size, frames = cc.detect_views(
        cfg.bag, cfg.topic, board, cfg.min_interval_s, cfg.progress
    )
    on_ground = [any(p.t_s[0] <= v.t_s <= p.t_s[1] for p in placements) for v in views]
    held = [v for v, g in zip(views, on_ground, strict=True) if not g]
    intr = cc.calibrate_intrinsics(
        held, board, size, cc.nominal_intrinsics(cfg.bag, cfg.info_topic), cfg.min_views
    )
    base_T_cam, per_placement = cc.ground_mount(views, placements, intr, board, nominal)
    report = {
        "bag": str(cfg.bag),
        "board": f"{board.cols}x{board.rows}",
        "square_m": board.square_m,
        "image_size": list(size),
        "frames_with_board": len(views),
        "held_views": len(held),
        "views_used": [held[i].index for i in intr.used],
        "views_dropped": [held[i].index for i in intr.dropped],
        "reprojection_rms_px": intr.rms_px,
        "view_rms_px": {str(held[i].index): e for i, e in intr.view_rms_px.items()},
        "K": intr.K.tolist(),
        "D": intr.D.tolist(),
        "std": dict(
            zip(
                ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"),
                intr.std.tolist(),
                strict=True,
            )
        ),
        "translation_m": base_T_cam[:3, 3].tolist(),
        "rpy_deg": mount_rpy_deg(base_T_cam),
        "placements": per_placement,
        "placement_spread": cc.mount_spread(per_placement),
        "commit": git_commit(),
    }
    sheet = cc.corners_sheet(frames, views, board)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_paths([out / n for n in OUTPUTS]) as (info_p, ext_p, json_p, png_p):
        info_p.write_text(cc.camera_info_yaml(intr, size, cfg.camera_name))
        ext_p.write_text(cc.extrinsics_yaml(base_T_cam, cfg.camera_name))
        json_p.write_text(json.dumps(report, indent=2) + "\n")
        ok, buf = cv2.imencode(".png", sheet)
        if not ok:
            raise TwopointError(f"{png_p}: PNG encoding failed")
        png_p.write_bytes(buf.tobytes())
    return report


@hydra_command("calibrate_camera", CalibrateCameraConfig)
def calibrate_camera_main(cfg: CalibrateCameraConfig) -> None:
    """Print the figures and the files."""
    r = calibrate_camera(cfg)
    K = np.asarray(r["K"])
    print(
        f"{len(r['views_used'])} views, reprojection RMS {r['reprojection_rms_px']:.3f} px; "
        f"fx {K[0, 0]:.2f} fy {K[1, 1]:.2f} cx {K[0, 2]:.2f} cy {K[1, 2]:.2f} "
        f"k1 {r['D'][0]:.4f} k2 {r['D'][1]:.4f}; mount {np.round(r['translation_m'], 4).tolist()} m "
        f"rpy {np.round(r['rpy_deg'], 3).tolist()} deg -> {cfg.out}"
    )
