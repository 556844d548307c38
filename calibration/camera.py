"""Camera calibration from a checkerboard recording: intrinsics (OpenCV) and the mount (the board
laid on the ground at a taped position).

Intrinsics: the views of the held board (every view outside the ground placements' times),
``cv2.calibrateCameraExtended`` with the plumb-bob model (k1, k2, p1, p2; k3 fixed at 0, as ROS's
camera_calibration does for a standard lens), started from the bag's CameraInfo. A view whose
reprojection RMS is over ``3 x`` the median is dropped and the fit redone, once.

Mount: each ground placement's views give cam_T_board (``cv2.solvePnP`` with those intrinsics);
the tape gives base_T_board (the pattern's centre on the ground, z down, x along the long side at
the noted yaw), so base_T_cam = base_T_board cam_T_board^-1. A checkerboard's corner order is
ambiguous by a half turn, and so is "the long side's direction": of the two, the one nearer the
nominal mount is taken. Placements are averaged (rotations by ``Rotation.mean``); their spread is
reported. The tape's yaw error passes one to one into the camera's yaw (and, times the board's
distance, into its lateral position): docs/calibration.md.

Frames: the optical frame (z forward, x right, y down); the mount is written in the
``configs/camera/autorally.yaml`` convention (camera body frame in base_link, tf2 rpy in deg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from twopoint.bags import read_messages
from twopoint.camera import camera_from_bag, mount_rpy_deg
from twopoint.checkerboard import Board, on_ground
from twopoint.errors import TwopointError
from twopoint.images import decode_image

OUTLIER_FACTOR = 3.0  # a view's RMS over this times the median is dropped


@dataclass(frozen=True)
class View:
    """The board's corners (N, 2) float32, in pixels, in one frame at ``t_s`` from the bag start."""

    index: int
    t_s: float
    corners: np.ndarray


@dataclass(frozen=True)
class Placement:
    """The board on the ground as noted: when (s from the bag start), where (m), which way (deg)."""

    t_s: tuple[float, float]
    center_m: tuple[float, float]
    yaw_deg: float

    def base_T_board(self) -> np.ndarray:
        """The board frame in base_link: centre on the ground, x along the long side, z down."""
        return on_ground(self.center_m[0], self.center_m[1], math.radians(self.yaw_deg))


def load_ground_board(path: str | Path, board: Board) -> list[Placement]:
    """Placements of ``board_on_ground.yaml`` (board, square_m and placements of t_s, center_m,
    yaw_deg); one-line errors naming the file and key, and a board that is not ``board``."""
    p = Path(path)
    if not p.is_file():
        raise TwopointError(f"{p}: ground board file not found")
    try:
        data = yaml.safe_load(p.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise TwopointError(f"{p}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise TwopointError(f"{p}: expected a mapping with board, square_m and placements")
    if "board" in data and str(data["board"]).lower() != f"{board.cols}x{board.rows}":
        raise TwopointError(f"{p}: board {data['board']} is not board={board.cols}x{board.rows}")
    if "square_m" in data and not math.isclose(
        float(data["square_m"]), board.square_m, rel_tol=1e-6
    ):
        raise TwopointError(f"{p}: square_m {data['square_m']} is not square_m={board.square_m}")
    rows = data.get("placements")
    if not isinstance(rows, list) or not rows:
        raise TwopointError(f"{p}: placements must be a non-empty list")
    out = []
    for k, row in enumerate(rows):
        try:
            t = tuple(float(v) for v in row["t_s"])
            c = tuple(float(v) for v in row["center_m"])
            yaw = float(row["yaw_deg"])
        except (KeyError, TypeError, ValueError):
            raise TwopointError(
                f"{p}: placements[{k}] needs t_s: [start, end], center_m: [x, y], yaw_deg"
            ) from None
        if (
            len(t) != 2
            or len(c) != 2
            or not t[0] < t[1]
            or not all(map(math.isfinite, (*t, *c, yaw)))
        ):
            raise TwopointError(f"{p}: placements[{k}]: t_s [start < end] and center_m [x, y]")
        out.append(Placement((t[0], t[1]), (c[0], c[1]), yaw))
    return out


# ----- detection ---------------------------------------------------------------------------------
def _find(gray: np.ndarray, board: Board) -> np.ndarray | None:
    """Corners (N, 2) of the board in a grey frame, or None; full size first, then at two and
    three times the size (small or steeply foreshortened boards), then the sector-based detector; refined to
    sub-pixel on the frame itself."""
    size = (board.cols, board.rows)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    ok, c = cv2.findChessboardCorners(gray, size, flags=flags | cv2.CALIB_CB_FAST_CHECK)
    for scale in (2.0, 3.0):
        if ok:
            break
        big = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
        ok, c = cv2.findChessboardCorners(big, size, flags=flags)
        if ok:
            c = (c + 0.5) / scale - 0.5  # pixel centres of the enlarged image
    if not ok:  # the sector-based detector: slower, better on steep views
        ok, c = cv2.findChessboardCornersSB(gray, size, flags=cv2.CALIB_CB_EXHAUSTIVE)
        if not ok:
            return None
    c = c.reshape(-1, 2).astype(np.float32)
    grid = c.reshape(board.rows, board.cols, 2)
    spacing = min(
        float(np.min(np.linalg.norm(np.diff(grid, axis=0), axis=2))),
        float(np.min(np.linalg.norm(np.diff(grid, axis=1), axis=2))),
    )
    win = int(np.clip(0.4 * spacing, 2, 7))
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
    return cv2.cornerSubPix(gray, c.reshape(-1, 1, 2), (win, win), (-1, -1), crit).reshape(-1, 2)


def detect_views(
    bag: str | Path, topic: str, board: Board, min_interval_s: float, progress: bool = True
) -> tuple[list[View], tuple[int, int], dict[int, np.ndarray]]:
    """Board views of the bag's frames, one tried at most every ``min_interval_s``; returns the
    views, the image size (width, height) and the frames of the views (by index) for the PNG."""
    views: list[View] = []
    frames: dict[int, np.ndarray] = {}
    size: tuple[int, int] | None = None
    t0: int | None = None
    last_try = -math.inf
    for k, m in enumerate(
        tqdm(read_messages(bag, [topic]), desc="detect board", unit="frame", disable=not progress)
    ):
        t0 = m.t_ns if t0 is None else t0
        t_s = (m.t_ns - t0) * 1e-9
        if t_s - last_try < min_interval_s:
            continue
        last_try = t_s
        img = decode_image(m.msg)
        h, w = img.shape[:2]
        if size is None:
            size = (w, h)
        elif size != (w, h):
            raise TwopointError(f"{bag}: {topic} changes size at frame {k} ({w}x{h}, was {size})")
        corners = _find(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), board)
        if corners is not None:
            views.append(View(k, t_s, corners))
            frames[k] = img
    if size is None:
        raise TwopointError(f"{bag}: no frames on {topic}")
    return views, size, frames


def nominal_intrinsics(bag: str | Path, info_topic: str) -> tuple[np.ndarray, np.ndarray] | None:
    """K, D of the bag's first CameraInfo (the calibration's starting point), or None."""
    try:
        cam = camera_from_bag(bag, topic=info_topic)
    except TwopointError:
        return None
    return cam.K, cam.D


# ----- intrinsics --------------------------------------------------------------------------------
@dataclass
class Intrinsics:
    """OpenCV's fit: K (3x3), D (k1, k2, p1, p2, k3), RMS (px), 1-sigma of (fx, fy, cx, cy, k1,
    k2, p1, p2, k3), and per view (index into the views given) its RMS and pose (cam_T_board)."""

    K: np.ndarray
    D: np.ndarray
    rms_px: float
    std: np.ndarray
    used: list[int]
    dropped: list[int]
    view_rms_px: dict[int, float]


def calibrate_intrinsics(
    views: list[View],
    board: Board,
    size: tuple[int, int],
    guess: tuple[np.ndarray, np.ndarray] | None,
    min_views: int,
) -> Intrinsics:
    """Intrinsics from ``views`` (see module docstring); at least ``min_views`` after outliers."""
    if len(views) < min_views:
        raise TwopointError(
            f"calibrate camera: {len(views)} board views found, need {min_views} (min_views); "
            "check board= and the recording"
        )
    obj = board.points()
    flags = cv2.CALIB_FIX_K3
    K0 = np.eye(3)
    D0 = np.zeros(5)
    if guess is not None and guess[0][0, 0] > 0:
        K0, flags = guess[0].copy(), flags | cv2.CALIB_USE_INTRINSIC_GUESS
    idx = list(range(len(views)))
    dropped: list[int] = []
    for attempt in range(2):
        rms, K, D, _, _, std, _, per_view = cv2.calibrateCameraExtended(
            [obj] * len(idx),
            [views[i].corners for i in idx],
            size,
            K0.copy(),
            D0.copy(),
            flags=flags,
        )
        per = {i: float(e) for i, e in zip(idx, np.ravel(per_view), strict=True)}
        med = float(np.median(list(per.values())))
        bad = [i for i, e in per.items() if e > OUTLIER_FACTOR * med]
        if attempt == 1 or not bad or len(idx) - len(bad) < min_views:
            break
        dropped = bad
        idx = [i for i in idx if i not in bad]
    s = np.ravel(std)
    return Intrinsics(K, np.ravel(D)[:5], float(rms), s[:9], idx, dropped, per)


# ----- the mount ---------------------------------------------------------------------------------
def _angle_deg(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.degrees(Rotation.from_matrix(A[:3, :3].T @ B[:3, :3]).magnitude()))


def ground_mount(
    views: list[View],
    placements: list[Placement],
    intr: Intrinsics,
    board: Board,
    nominal_base_T_cam: np.ndarray,
) -> tuple[np.ndarray, list[dict[str, Any]]]:
    """base_T_cam (4x4, optical frame) from the views during each placement; per placement a
    record (views, its own mount) for the report."""
    obj = board.points()
    half_turn = np.diag([-1.0, -1.0, 1.0, 1.0])  # the board frame turned about its z
    mounts, records = [], []
    for k, pl in enumerate(placements):
        mine = [v for v in views if pl.t_s[0] <= v.t_s <= pl.t_s[1]]
        if not mine:
            raise TwopointError(
                f"calibrate camera: no board view during placements[{k}] (t_s {list(pl.t_s)}); "
                "check the times in the ground board file"
            )
        per_view = []
        for v in mine:
            ok, rvec, tvec = cv2.solvePnP(
                obj, v.corners, intr.K, intr.D, flags=cv2.SOLVEPNP_ITERATIVE
            )
            if not ok:
                continue
            cam_T_board = np.eye(4)
            cam_T_board[:3, :3], cam_T_board[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.ravel()
            cands = [
                pl.base_T_board() @ flip @ np.linalg.inv(cam_T_board)
                for flip in (np.eye(4), half_turn)
            ]
            per_view.append(min(cands, key=lambda T: _angle_deg(T, nominal_base_T_cam)))
        if not per_view:
            raise TwopointError(
                f"calibrate camera: solvePnP failed on every view of placements[{k}]"
            )
        T = _mean_pose(per_view)
        mounts.append(T)
        records.append(
            {
                "placement": k,
                "views": [v.index for v in mine],
                "translation_m": T[:3, 3].tolist(),
                "rpy_deg": mount_rpy_deg(T),
            }
        )
    return _mean_pose(mounts), records


def _mean_pose(Ts: list[np.ndarray]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_matrix(np.array([t[:3, :3] for t in Ts])).mean().as_matrix()
    T[:3, 3] = np.mean([t[:3, 3] for t in Ts], axis=0)
    return T


def mount_spread(records: list[dict[str, Any]]) -> dict[str, list[float]]:
    """Max - min over placements of translation (m) and rpy (deg): the tape's scatter, seen."""
    tr = np.array([r["translation_m"] for r in records])
    rpy = np.array([r["rpy_deg"] for r in records])
    return {"translation_m": np.ptp(tr, axis=0).tolist(), "rpy_deg": np.ptp(rpy, axis=0).tolist()}


# ----- files -------------------------------------------------------------------------------------
def camera_info_yaml(intr: Intrinsics, size: tuple[int, int], camera_name: str) -> str:
    """The ROS camera_calibration YAML (monocular: R = I, P from the alpha-0 new camera matrix)."""
    w, h = size
    P = np.zeros((3, 4))
    P[:3, :3] = cv2.getOptimalNewCameraMatrix(intr.K, intr.D, size, 0.0)[0]

    def mat(rows: int, cols: int, a: np.ndarray) -> dict[str, Any]:
        return {"rows": rows, "cols": cols, "data": [float(v) for v in np.ravel(a)]}

    data = {
        "image_width": int(w),
        "image_height": int(h),
        "camera_name": camera_name,
        "camera_matrix": mat(3, 3, intr.K),
        "distortion_model": "plumb_bob",
        "distortion_coefficients": mat(1, 5, intr.D),
        "rectification_matrix": mat(3, 3, np.eye(3)),
        "projection_matrix": mat(3, 4, P),
    }
    return yaml.safe_dump(data, sort_keys=False)


def extrinsics_yaml(base_T_cam: np.ndarray, frame_id: str) -> str:
    """``configs/camera/autorally.yaml``'s format: camera body frame in base_link."""
    t = [round(float(v), 5) for v in base_T_cam[:3, 3]]
    rpy = [round(v, 4) for v in mount_rpy_deg(base_T_cam)]
    return (
        "# camera BODY frame (x forward, y left, z up) in base_link: translation m, tf2 rpy deg\n"
        "# (R = Rz(yaw) Ry(pitch) Rx(roll), positive pitch looks down); twopoint calibrate camera\n"
        f"frame_id: {frame_id}\ntranslation_m: {t}\nrpy_deg: {rpy}\n"
    )


def corners_sheet(
    frames: dict[int, np.ndarray], views: list[View], board: Board, n: int = 12
) -> np.ndarray:
    """A contact sheet (BGR) of up to ``n`` views spread over the recording, corners drawn."""
    pick = [views[int(i)] for i in np.linspace(0, len(views) - 1, min(n, len(views)))]
    tiles = []
    for v in pick:
        img = frames[v.index].copy()
        cv2.drawChessboardCorners(img, (board.cols, board.rows), v.corners.reshape(-1, 1, 2), True)
        cv2.putText(img, f"{v.t_s:.1f} s", (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 255, 255), 2)
        tiles.append(cv2.resize(img, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA))
    while len(tiles) % 4:
        tiles.append(np.zeros_like(tiles[0]))
    return np.vstack([np.hstack(tiles[i : i + 4]) for i in range(0, len(tiles), 4)])
