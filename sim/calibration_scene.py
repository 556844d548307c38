"""``twopoint simulate scenario=calibration``: the parked car's camera sees a person calibrate it.

The car stands on a level floor (the start of the track, no terrain). A person holds a
checkerboard (``calibration.board`` inner corners, ``square_m``) still in ``poses`` poses across
the view, each for ``hold_s``: the board's centre on a ray through a point drawn uniformly over the
image, at a drawn depth, tilted towards the camera by up to ``tilt_deg`` about its two axes and
turned in its plane. Then they lay it flat on the ground in front of the car, ``placements``
times at drawn positions, each for ``ground_hold_s``, and note each with a tape: the pattern's
centre (x, y of base_link's point on the ground) and the yaw of its long side, written to
``<out>/board_on_ground.yaml`` as noted (Gaussian ``tape_sigma_m`` per axis and
``tape_sigma_deg``, clipped at +-1 cm and +-1 deg: what a tape and a protractor give).

Frames are rendered through the car's true camera (``car_id``: sim/car_identity.py, through the
lens of sim/lens.py), the board drawn on the pinhole canvas as a homography of its texture before
the lens; sensor noise is drawn per frame after the lens. The bag has the camera's topics only:
the JPEG frames and the CameraInfo a driver publishes (the nominal calibration).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from twopoint.atomic import write_text
from twopoint.autorally import TOPIC_CAMERA_INFO, TOPIC_IMAGE_COMPRESSED
from twopoint.bags import AtomicBagWriter
from twopoint.camera import (
    CameraModel,
    camera_info_message,
    pixels_of_normalized,
    undistort_pixels,
)
from twopoint.checkerboard import Board, on_ground
from twopoint.errors import TwopointError
from twopoint.images import encode_compressed
from twopoint.poses import planar_matrix
from twopoint.sim.car_identity import DrawnCar
from twopoint.sim.lens import LensWarp
from twopoint.sim.lighting import Lighting
from twopoint.sim.render import CameraRenderer
from twopoint.sim.sensors import T0_NS
from twopoint.track import Track

BOARD_FILE = "board_on_ground.yaml"
PX_PER_SQUARE = 48  # the board's texture
EDGE_MARGIN_PX = 12  # every corner of a held board this far inside the image


@dataclass
class CalibrationSceneConfig:
    """The person, the board and the tape of ``scenario=calibration`` (see module docstring)."""

    board: str = "9x6"  # inner corners, cols x rows (OpenCV's pattern size)
    square_m: float = 0.08
    poses: int = 80  # held poses, 40-80 in practice
    hold_s: float = 0.5
    depth_m: list[float] = field(default_factory=lambda: [1.0, 2.6])  # of the board's centre
    tilt_deg: float = 40.0  # about the board's two in-plane axes, towards the camera, +-
    turn_deg: float = 20.0  # in the board's plane, +-
    placements: int = 5  # the board laid on the ground, each noted with a tape
    ground_x_m: list[float] = field(default_factory=lambda: [0.9, 1.15])
    ground_y_m: float = 0.15  # +-
    ground_yaw_deg: float = 8.0  # +- about the long side across the car (90 deg)
    ground_hold_s: float = 1.0
    tape_sigma_m: float = 0.005  # per axis, clipped at 1 cm
    tape_sigma_deg: float = 0.33  # clipped at 1 deg


def _board_texture(cols: int, rows: int) -> tuple[np.ndarray, float]:
    """The printed board (grey uint8) with a one-square white margin, and its pixels per square;
    the texture's pixel (0, 0) is the board frame's (-(cols+1)/2 - 1, -(rows+1)/2 - 1) squares."""
    nx, ny = cols + 1 + 2, rows + 1 + 2
    tex = np.full((ny * PX_PER_SQUARE, nx * PX_PER_SQUARE), 235, np.uint8)
    for a in range(cols + 1):
        for b in range(rows + 1):
            if (a + b) % 2 == 0:
                y0, x0 = (b + 1) * PX_PER_SQUARE, (a + 1) * PX_PER_SQUARE
                tex[y0 : y0 + PX_PER_SQUARE, x0 : x0 + PX_PER_SQUARE] = 25
    return tex, float(PX_PER_SQUARE)


def _rot(axis: str, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


class _BoardDrawer:
    """Draws the board at cam_T_board on the pinhole canvas (a homography of its texture)."""

    def __init__(self, canvas: CameraModel, cols: int, rows: int, square_m: float) -> None:
        self.canvas = canvas
        tex, pps = _board_texture(cols, rows)
        self.texture = tex
        # board metres -> texture pixels
        ox, oy = (0.5 * (cols + 1) + 1) * square_m, (0.5 * (rows + 1) + 1) * square_m
        s = pps / square_m
        self.tex_T_board = np.array([[s, 0, s * ox], [0, s, s * oy], [0, 0, 1.0]])

    def draw(self, img: np.ndarray, cam_T_board: np.ndarray, shade: float) -> None:
        R, t = cam_T_board[:3, :3], cam_T_board[:3, 3]
        H_img_board = self.canvas.K @ np.c_[R[:, 0], R[:, 1], t]
        H = H_img_board @ np.linalg.inv(self.tex_T_board)
        size = (self.canvas.width, self.canvas.height)
        board = cv2.warpPerspective(self.texture, H, size, flags=cv2.INTER_AREA)
        mask = cv2.warpPerspective(np.full_like(self.texture, 255), H, size, flags=cv2.INTER_AREA)
        a = mask.astype(np.float32)[..., None] / 255.0
        lit = board.astype(np.float32)[..., None] * shade
        img[:] = np.clip(img * (1.0 - a) + lit * a, 0, 255).astype(np.uint8)


def _corners_px(camera: CameraModel, cam_T_board: np.ndarray, obj: np.ndarray) -> np.ndarray:
    pc = obj @ cam_T_board[:3, :3].T + cam_T_board[:3, 3]
    return pixels_of_normalized(camera, pc[:, :2] / pc[:, 2:3])


def _held_pose(
    cfg: CalibrationSceneConfig,
    camera: CameraModel,
    outline: np.ndarray,
    rng: np.random.Generator,
) -> np.ndarray:
    """cam_T_board of one held pose whose board stays inside the image (drawn until it does)."""
    for _ in range(1000):
        uv = rng.uniform(
            [0.1 * camera.width, 0.1 * camera.height], [0.9 * camera.width, 0.9 * camera.height]
        )
        xy = undistort_pixels(camera, uv[None])[0]
        depth = float(rng.uniform(*cfg.depth_m))
        t = np.array([xy[0], xy[1], 1.0]) * depth
        tilt = math.radians(cfg.tilt_deg)
        R = (
            _rot("x", float(rng.uniform(-tilt, tilt)))
            @ _rot("y", float(rng.uniform(-tilt, tilt)))
            @ _rot("z", math.radians(float(rng.uniform(-cfg.turn_deg, cfg.turn_deg))))
        )
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        pc = outline @ R.T + t
        if np.any(pc[:, 2] < 0.3):
            continue
        px = _corners_px(camera, T, _edge_points(outline))
        inside = (px >= EDGE_MARGIN_PX).all() and (px[:, 0] < camera.width - EDGE_MARGIN_PX).all()
        if inside and (px[:, 1] < camera.height - EDGE_MARGIN_PX).all():
            return T
    raise TwopointError("calibration: no held board pose fits the image; check calibration.depth_m")


def _edge_points(outline: np.ndarray, n: int = 8) -> np.ndarray:
    """Points along the printed board's edge (its corners and between): the lens bends edges."""
    a, b = outline, np.roll(outline, -1, axis=0)
    w = np.linspace(0.0, 1.0, n, endpoint=False)[:, None, None]
    return (a[None] * (1 - w) + b[None] * w).reshape(-1, 3)


def _ground_pose(
    cfg: CalibrationSceneConfig,
    camera: CameraModel,
    cam_T_base: np.ndarray,
    outline: np.ndarray,
    rng: np.random.Generator,
) -> tuple[float, float, float, np.ndarray]:
    """(x m, y m, yaw rad, base_T_board) of a board laid on the ground wholly in view."""
    for _ in range(1000):
        x = float(rng.uniform(*cfg.ground_x_m))
        y = float(rng.uniform(-cfg.ground_y_m, cfg.ground_y_m))
        yaw = math.radians(90.0 + float(rng.uniform(-cfg.ground_yaw_deg, cfg.ground_yaw_deg)))
        base_T_board = on_ground(x, y, yaw)
        px = _corners_px(camera, cam_T_base @ base_T_board, _edge_points(outline))
        lo, hi = EDGE_MARGIN_PX, np.array([camera.width, camera.height]) - EDGE_MARGIN_PX
        if (px >= lo).all() and (px < hi).all():
            return x, y, yaw, base_T_board
    raise TwopointError("calibration: no ground placement in view; check calibration.ground_x_m")


def _clipped(rng: np.random.Generator, sigma: float, limit: float) -> float:
    return float(np.clip(sigma * rng.standard_normal(), -limit, limit))


def simulate_calibration(
    cfg: CalibrationSceneConfig,
    car: DrawnCar,
    track: Track,
    seed: int,
    width: int,
    height: int,
    rate_hz: float,
    jpeg_quality: int,
    out: Path,
    progress: bool,
) -> list[Path]:
    """Write ``<out>/calibration.bag`` and ``<out>/board_on_ground.yaml``; returns the bag."""
    board = Board.parse(cfg.board, cfg.square_m)
    cols, rows = board.cols, board.rows
    if not 1 <= cfg.poses <= 400 or cfg.placements < 1:
        raise TwopointError(
            f"calibration.poses={cfg.poses}, placements={cfg.placements}: out of range"
        )
    nominal = CameraModel.autorally(width, height)
    camera = car.camera if car.camera is not None else nominal
    lens = LensWarp(camera) if np.any(camera.D) else None
    canvas = lens.canvas if lens is not None else camera
    g_light, g_render, g_board, g_ground, g_tape, g_noise = np.random.default_rng(seed).spawn(6)
    renderer = CameraRenderer(
        track, canvas, Lighting.random(g_light), int(g_render.integers(2**31)), noise_std=0.0
    )
    outline = board.outline()
    drawer = _BoardDrawer(canvas, cols, rows, cfg.square_m)
    x0, y0 = (float(v) for v in track.position(0.0).reshape(-1)[:2])
    world_T_base = planar_matrix(x0, y0, float(track.heading(0.0)))
    background = renderer.render(world_T_base)
    cam_T_base = np.linalg.inv(camera.base_T_cam)

    scenes: list[tuple[np.ndarray, float]] = []  # (cam_T_board, hold s)
    for _ in range(cfg.poses):
        scenes.append((_held_pose(cfg, camera, outline, g_board), cfg.hold_s))
    notes = []
    t_s = cfg.poses * cfg.hold_s
    for _ in range(cfg.placements):
        x, y, yaw, base_T_board = _ground_pose(cfg, camera, cam_T_base, outline, g_ground)
        scenes.append((cam_T_base @ base_T_board, cfg.ground_hold_s))
        notes.append(
            {
                "t_s": [round(t_s, 3), round(t_s + cfg.ground_hold_s, 3)],
                "center_m": [
                    round(x + _clipped(g_tape, cfg.tape_sigma_m, 0.01), 3),
                    round(y + _clipped(g_tape, cfg.tape_sigma_m, 0.01), 3),
                ],
                "yaw_deg": round(math.degrees(yaw) + _clipped(g_tape, cfg.tape_sigma_deg, 1.0), 1),
            }
        )
        t_s += cfg.ground_hold_s

    bag = out / "calibration.bag"
    period_ns = round(1e9 / rate_hz)
    n_frames = sum(round(h * rate_hz) for _, h in scenes)
    info = camera_info_message(nominal, T0_NS)
    with (
        AtomicBagWriter(bag) as w,
        tqdm(
            total=n_frames, desc="simulate calibration", unit="frame", disable=not progress
        ) as bar,
    ):
        k = 0
        for cam_T_board, hold in scenes:
            img = background.copy()
            drawer.draw(img, cam_T_board, shade=float(renderer.lighting.gain) * 0.95)
            clean = lens.apply(img) if lens is not None else img
            for _ in range(round(hold * rate_hz)):
                t_ns = T0_NS + k * period_ns
                noisy = cv2.add(clean, g_noise.normal(0.0, 2.0, clean.shape), dtype=cv2.CV_8U)
                w.write(TOPIC_IMAGE_COMPRESSED, t_ns, encode_compressed(noisy, t_ns, jpeg_quality))
                w.write(TOPIC_CAMERA_INFO, t_ns, _restamped(info, t_ns))
                k += 1
                bar.update(1)
    write_text(out / BOARD_FILE, board_yaml(cfg, notes))
    return [bag]


def _restamped(info: object, t_ns: int) -> object:
    from dataclasses import replace

    from twopoint.bags import header

    return replace(info, header=header(t_ns, info.header.frame_id))  # type: ignore[attr-defined]


def board_yaml(cfg: CalibrationSceneConfig, notes: list[dict]) -> str:
    """``board_on_ground.yaml`` as the person notes it (see module docstring)."""
    lines = [
        "# The checkerboard laid flat on the ground in front of the car, noted with a tape:",
        "# center_m: the pattern's centre (the middle of the inner corners), x forward and y left",
        "# of base_link's point on the ground; yaw_deg: the long side (along a row of inner",
        "# corners) against base_link's x, counter-clockwise; t_s: when it lay there (s from the",
        "# bag's first message). About 1 cm and 1 deg.",
        f"board: {cfg.board}",
        f"square_m: {cfg.square_m}",
        "placements:",
    ]
    for n in notes:
        lines.append(
            f"  - {{t_s: [{n['t_s'][0]}, {n['t_s'][1]}], center_m: [{n['center_m'][0]}, "
            f"{n['center_m'][1]}], yaw_deg: {n['yaw_deg']}}}"
        )
    return "\n".join(lines) + "\n"
