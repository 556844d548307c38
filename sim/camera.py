"""The AutoRally forward camera: pinhole model, fast renderer of the simulated world, image messages.

Camera frame: optical (z forward, x right, y down). The camera sits at (0.127, 0, 0.216) m in
base_link, pitched down by ``pitch_deg`` (default 8 degrees) so the ground is visible from about
0.5 m ahead of base_link to the horizon. Intrinsics come from the AutoRally calibration at
1280x1024 (fx 817.5, fy 821.1, cx 621.3, cy 532.6, no distortion), scaled to the chosen size with
the pixel-centre convention (c' = (c + 0.5) * scale - 0.5).

Rendering (world is flat, ground z = 0, base_link 0.095 m above it): the ground of a frame is one
perspective warp of a top-down world texture (a homography image <- world plane), done in row
bands that sample coarser pyramid levels towards the horizon; the sky is a cylindrical panorama
indexed by azimuth and elevation; other cars are boxes (body, top deck, wheels) filled with
cv2.fillConvexPoly after back-face culling and clipping against the near plane, far to near, over a
soft contact shadow. Per-frame Gaussian sensor noise is added from a seeded bank of noise images at
random offsets. Body roll and pitch of the pose are ignored (only x, y, yaw are used).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from twopoint.bags import CAMERA_INFO, COMPRESSED_IMAGE, IMAGE, header, msg
from twopoint.errors import TwopointError
from twopoint.sim.lighting import Lighting
from twopoint.sim.texture import build_ground_texture, build_sky_panorama
from twopoint.sim.track import Track

CAMERA_FRAME_ID = "left_camera"
CAMERA_TOPIC = "/left_camera/image_color/compressed"
RAW_CAMERA_TOPIC = "/left_camera/image_color"
CAMERA_INFO_TOPIC = "/left_camera/camera_info"

BASE_HEIGHT_M = 0.095  # base_link above the ground (wheel-axle height)
CAMERA_MOUNT_M = (0.127, 0.0, 0.216)  # camera in base_link
DEFAULT_PITCH_DEG = 8.0  # downward pitch of the optical axis
AUTORALLY_CALIBRATION = {
    "width": 1280,
    "height": 1024,
    "fx": 817.5,
    "fy": 821.1,
    "cx": 621.3,
    "cy": 532.6,
}
NEAR_M = 0.05  # near clipping plane of the car polygons

# The car's bounding box in its own base_link (1.0 x 0.6 x 0.4 m, sitting on the ground, centred
# between the axles: front axle 0.34 m ahead of base_link, rear axle 0.23 m behind).
CAR_BOX_MIN_BASE = np.array([-0.445, -0.30, -BASE_HEIGHT_M])
CAR_BOX_MAX_BASE = np.array([0.555, 0.30, 0.40 - BASE_HEIGHT_M])


def car_box_corners_base() -> np.ndarray:
    """The 8 corners (8, 3) of the car's 1.0 x 0.6 x 0.4 m bounding box in its base_link."""
    lo, hi = CAR_BOX_MIN_BASE, CAR_BOX_MAX_BASE
    return np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@dataclass(frozen=True, eq=False)
class CameraModel:
    """Pinhole camera: K (3x3, pixels), image size, mount base_T_cam (4x4), distortion D (zero)."""

    K: np.ndarray
    width: int
    height: int
    base_T_cam: np.ndarray
    D: np.ndarray = field(default_factory=lambda: np.zeros(5))
    noise_std: float = 2.5  # per-pixel Gaussian sensor noise, digital numbers (0-255 scale)
    frame_id: str = CAMERA_FRAME_ID

    @classmethod
    def autorally(
        cls, width: int = 640, height: int = 512, pitch_deg: float = DEFAULT_PITCH_DEG
    ) -> CameraModel:
        """The AutoRally calibration scaled to ``width`` x ``height``, at the AutoRally mount."""
        if not (16 <= width <= 4096 and 16 <= height <= 4096):
            raise TwopointError(f"camera size {width}x{height}: width and height must be 16..4096")
        cal = AUTORALLY_CALIBRATION
        sx, sy = width / cal["width"], height / cal["height"]
        K = np.array(
            [
                [cal["fx"] * sx, 0.0, (cal["cx"] + 0.5) * sx - 0.5],
                [0.0, cal["fy"] * sy, (cal["cy"] + 0.5) * sy - 0.5],
                [0.0, 0.0, 1.0],
            ]
        )
        # optical axes in base_link: z_cam = +x_base, x_cam = -y_base, y_cam = -z_base
        optical = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
        base_T_cam = np.eye(4)
        base_T_cam[:3, :3] = _rot_y(np.deg2rad(pitch_deg)) @ optical
        base_T_cam[:3, 3] = CAMERA_MOUNT_M
        return cls(K=K, width=int(width), height=int(height), base_T_cam=base_T_cam)

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])


def flat_pose(world_T_base: np.ndarray) -> np.ndarray:
    """The planar part of a pose: x, y and yaw kept, base_link put BASE_HEIGHT_M above the ground."""
    T = np.asarray(world_T_base, dtype=float)
    if T.shape != (4, 4):
        raise TwopointError(f"world_T_base: expected a 4x4 matrix, got shape {T.shape}")
    yaw = np.arctan2(T[1, 0], T[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array(
        [
            [c, -s, 0.0, T[0, 3]],
            [s, c, 0.0, T[1, 3]],
            [0.0, 0.0, 1.0, BASE_HEIGHT_M],
            [0, 0, 0, 1.0],
        ]
    )


def cam_T_world(camera: CameraModel, world_T_base: np.ndarray) -> np.ndarray:
    """4x4 transform from world to the optical frame, for the planar part of ``world_T_base``."""
    return np.linalg.inv(flat_pose(world_T_base) @ camera.base_T_cam)


def project_world_points(
    camera: CameraModel, world_T_base: np.ndarray, points_world: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (N, 2) and optical depth z (N,) of world points (N, 3) seen from a pose.

    Pixels are meaningless where z <= 0 (behind the camera); callers check z.
    """
    P = np.atleast_2d(np.asarray(points_world, dtype=float))
    T = cam_T_world(camera, world_T_base)
    pc = P @ T[:3, :3].T + T[:3, 3]
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (pc @ camera.K.T)[:, :2] / z[:, None]
    return uv, z


# ----- car geometry ---------------------------------------------------------------------------------
# Box faces by corner index (corner i has bits x=i>>2, y=(i>>1)&1, z=i&1), outward normals.
_FACES = (
    ((0, 1, 3, 2), (-1.0, 0.0, 0.0)),
    ((4, 6, 7, 5), (1.0, 0.0, 0.0)),
    ((0, 4, 5, 1), (0.0, -1.0, 0.0)),
    ((2, 3, 7, 6), (0.0, 1.0, 0.0)),
    ((0, 2, 6, 4), (0.0, 0.0, -1.0)),
    ((1, 5, 7, 3), (0.0, 0.0, 1.0)),
)


def _box_corners(lo: Sequence[float], hi: Sequence[float]) -> np.ndarray:
    return np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )


@dataclass(frozen=True, eq=False)
class _Part:
    """One box of the car model: corners (8, 3) in base_link, BGR colour, decals per face index."""

    corners: np.ndarray
    bgr: np.ndarray
    decals: dict[int, list[tuple[np.ndarray, np.ndarray]]] = field(default_factory=dict)


def _rear_decals(x: float, z0: float, z1: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Tail lights and a dark bumper band on the rear face x = ``x`` (quads slightly outside)."""
    xo = x - 0.003

    def quad(y0: float, y1: float, za: float, zb: float) -> np.ndarray:
        return np.array([[xo, y0, za], [xo, y1, za], [xo, y1, zb], [xo, y0, zb]])

    return [
        (quad(-0.30, 0.30, z0, z0 + 0.05), np.array([35.0, 35.0, 38.0])),
        (quad(0.17, 0.27, z1 - 0.07, z1 - 0.03), np.array([40.0, 40.0, 235.0])),
        (quad(-0.27, -0.17, z1 - 0.07, z1 - 0.03), np.array([40.0, 40.0, 235.0])),
    ]


def _car_parts(body_bgr: tuple[float, float, float]) -> dict[str, list[_Part]]:
    """Boxes of the car in its base_link, grouped by drawing role (wheels, shell, deck)."""
    g = -BASE_HEIGHT_M  # ground in base_link
    lo, hi = CAR_BOX_MIN_BASE, CAR_BOX_MAX_BASE
    tyre = np.array([26.0, 26.0, 28.0])
    wheels = [
        _Part(_box_corners((xa - 0.095, y0, g), (xa + 0.095, y1, g + 0.19)), tyre)
        for xa in (0.34, -0.23)
        for y0, y1 in ((0.19, 0.295), (-0.295, -0.19))
    ]
    z0, z1 = g + 0.10, g + 0.31
    white = np.array([235.0, 235.0, 235.0])
    side = {
        sgn: [
            (
                np.array(
                    [
                        [-0.30, y, z0 + 0.09],
                        [0.40, y, z0 + 0.09],
                        [0.40, y, z0 + 0.13],
                        [-0.30, y, z0 + 0.13],
                    ]
                ),
                white,
            )
        ]
        for sgn, y in ((2, lo[1] - 0.003), (3, hi[1] + 0.003))
    }
    front = [
        (
            np.array(
                [
                    [hi[0] + 0.003, lo[1], z0],
                    [hi[0] + 0.003, hi[1], z0],
                    [hi[0] + 0.003, hi[1], z0 + 0.06],
                    [hi[0] + 0.003, lo[1], z0 + 0.06],
                ]
            ),
            np.array([35.0, 35.0, 38.0]),
        )
    ]
    shell = [
        _Part(
            _box_corners((lo[0], lo[1], z0), (hi[0], hi[1], z1)),
            np.asarray(body_bgr, dtype=float),
            {0: _rear_decals(lo[0], z0, z1), 1: front, **side},
        )
    ]
    deck = [
        _Part(_box_corners((-0.30, -0.24, z1), (0.30, 0.24, hi[2])), np.array([45.0, 45.0, 48.0]))
    ]
    return {"wheels": wheels, "shell": shell, "deck": deck}


@dataclass(frozen=True, eq=False)
class _CarMesh:
    """The car model flattened into quads for vectorised culling, shading and projection.

    quads (Q, 4, 3) in base_link, normals (Q, 3), bgr (Q, 3); group (Q,): 0-3 the wheels,
    4 the shell and its decals (faces before decals), 5 the deck.
    """

    quads: np.ndarray
    normals: np.ndarray
    bgr: np.ndarray
    group: np.ndarray
    wheel_centres: np.ndarray  # (4, 3)
    shell_top: float

    @classmethod
    def build(cls, parts: dict[str, list[_Part]]) -> _CarMesh:
        quads, normals, bgr, group = [], [], [], []
        ordered = [(i, p) for i, p in enumerate(parts["wheels"])]
        ordered += [(4, p) for p in parts["shell"]] + [(5, p) for p in parts["deck"]]
        for g, part in ordered:
            decals = []
            for k, (idx, n) in enumerate(_FACES):
                quads.append(part.corners[list(idx)])
                normals.append(n)
                bgr.append(part.bgr)
                group.append(g)
                decals += [(q, c, n) for q, c in part.decals.get(k, [])]
            for q, c, n in decals:
                quads.append(q)
                normals.append(n)
                bgr.append(c)
                group.append(g)
        return cls(
            np.array(quads, dtype=float),
            np.array(normals, dtype=float),
            np.array(bgr, dtype=float),
            np.array(group),
            np.array([p.corners.mean(axis=0) for p in parts["wheels"]]),
            float(parts["shell"][0].corners[:, 2].max()),
        )


def _clip_near(poly: np.ndarray, near: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a polygon (N, 3, optical frame) to z >= near."""
    out = []
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            t = (near - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out) if out else np.zeros((0, 3))


# ----- renderer -------------------------------------------------------------------------------------
class CameraRenderer:
    """Renders the forward camera view of ``track`` under ``lighting``; textures fixed by ``seed``.

    ``render(world_T_base, others, rng)`` returns a uint8 BGR (height, width, 3) frame; ``others``
    are world_T_base poses of other cars (drawn as boxes), ``rng`` draws the sensor noise.
    """

    NOISE_BANK = 4
    NOISE_PAD = 32
    SKY_PHASES = 4

    def __init__(
        self,
        track: Track,
        camera: CameraModel,
        lighting: Lighting | None = None,
        seed: int = 0,
        texture_ppm: float = 50.0,
        car_bgr: tuple[float, float, float] = (30.0, 60.0, 200.0),
    ) -> None:
        self.track = track
        self.camera = camera
        self.lighting = lighting if lighting is not None else Lighting()
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)
        W, H = camera.width, camera.height
        self._out = np.empty((H, W, 3), np.uint8)
        self.ground = build_ground_texture(track, self.lighting, self.seed, ppm=texture_ppm)
        self._far = self.ground.far_bgr

        # horizon row for the fixed mount: rays with zero vertical component in the world
        R = camera.base_T_cam[:3, :3]
        Kinv = np.linalg.inv(camera.K)
        # vertical (world z) component of the ray through pixel (u, v): a*u + b*v + c
        a, b, c = R[2] @ Kinv
        if abs(b) < 1e-9:
            raise TwopointError("camera: optical axis rolled; horizon is not a row")
        u_mid = (W - 1) / 2.0
        v_h = -(a * u_mid + c) / b  # sky above (smaller v) when b < 0
        self.horizon_row = float(v_h)
        self.ground_row0 = int(np.clip(np.floor(v_h) + 1, 0, H))
        self._bands = self._ground_bands(R, Kinv)
        self._build_sky(R, Kinv)
        self._build_noise()
        self._mesh = _CarMesh.build(_car_parts(car_bgr))

    # ----- precomputation ---------------------------------------------------------------------
    def _ground_bands(self, R: np.ndarray, Kinv: np.ndarray) -> list[tuple[int, int, int, int]]:
        """Row bands (r0, r1, pyramid level, reduction) of the ground, coarser towards the horizon.

        Also fills ``self._band_T``: per band the texel <- world map of its level and the
        full-image <- band-pixel map of its reduction.
        """
        cam = self.camera
        h_cam = BASE_HEIGHT_M + cam.base_T_cam[2, 3]
        u = (cam.width - 1) / 2.0
        rows = np.arange(self.ground_row0, cam.height, dtype=float)
        if len(rows) == 0:
            return []

        def ground_xy(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            """Ground point (relative to the camera, base_link axes) and slant range of rows v."""
            rays = (R @ Kinv @ np.stack([np.full_like(v, u), v, np.ones_like(v)])).T
            t = -h_cam / np.minimum(rays[:, 2], -1e-9)
            return rays[:, :2] * t[:, None], np.linalg.norm(rays, axis=1) * t

        p0, _ = ground_xy(rows - 0.5)
        p1, _ = ground_xy(rows + 0.5)
        _, dist = ground_xy(rows)
        along = np.linalg.norm(p1 - p0, axis=1) * self.ground.ppm  # texels per pixel, depth
        across = dist / cam.fx * self.ground.ppm  # texels per pixel, sideways
        geo = np.sqrt(np.maximum(along, 1e-9) * np.maximum(across, 1e-9))
        n_levels = len(self.ground.levels)
        level = np.clip(np.floor(np.log2(np.maximum(geo, 1.0)) + 0.3), 0, n_levels - 1).astype(int)
        level[~np.isfinite(geo)] = n_levels - 1
        # near rows magnify the texture: render them at 1/2 or 1/4 resolution and upsample
        scale = np.ones(len(rows), dtype=int)
        if cam.width % 4 == 0:
            scale[geo < 0.4] = 2
            scale[geo < 0.2] = 4
        key = level * 8 + scale
        bands: list[list[int]] = []
        r0 = 0
        for i in range(1, len(rows) + 1):
            if i == len(rows) or key[i] != key[r0]:
                bands.append([int(rows[r0]), int(rows[i - 1]) + 1, int(level[r0]), int(scale[r0])])
                r0 = i
        # a reduced band holds a whole number of reduced rows: hand spare rows to the band above
        # (bottom up, so a band that receives rows is trimmed after it received them)
        for k in range(len(bands) - 1, 0, -1):
            extra = (bands[k][1] - bands[k][0]) % bands[k][3]
            bands[k][0] += extra
            bands[k - 1][1] += extra
        bands = [b for b in bands if b[1] > b[0]]
        if bands and (bands[0][1] - bands[0][0]) % bands[0][3]:
            bands[0][3] = 1
        self._band_T = []
        for r0, _, lev, sc in bands:
            off = (sc - 1) / 2.0
            full_T_small = np.array([[sc, 0.0, off], [0.0, sc, off + r0], [0.0, 0.0, 1.0]])
            self._band_T.append((self.ground.texture_T_world(lev), full_T_small))
        return [tuple(b) for b in bands]

    def _build_sky(self, R: np.ndarray, Kinv: np.ndarray) -> None:
        cam = self.camera
        n_sky = self.ground_row0
        if n_sky == 0:
            self._sky = None
            return
        # large frames render the (smooth) sky at half resolution and upsample it
        sc = 2 if cam.width >= 1000 and cam.width % 2 == 0 else 1
        self._sky_scale = sc
        self._sky_rows = min(int(np.ceil(n_sky / sc)) * sc, cam.height)
        vs, us = np.mgrid[0 : int(np.ceil(n_sky / sc)), 0 : cam.width // sc].astype(np.float64)
        uu, vv = sc * us + (sc - 1) / 2.0, sc * vs + (sc - 1) / 2.0
        rays = np.stack([uu, vv, np.ones_like(uu)], axis=-1) @ (R @ Kinv).T  # base_link directions
        az = np.arctan2(rays[..., 1], rays[..., 0])  # left positive
        el = np.arctan2(rays[..., 2], np.hypot(rays[..., 0], rays[..., 1]))
        ppr = max(cam.fx, cam.fy) / sc
        top = float(el.max()) + 0.02
        bottom = min(float(el.min()), 0.0) - 0.02
        pano = build_sky_panorama(
            self.lighting, self.seed, ppr, top, bottom, float(np.abs(az).max()) + 0.02
        )
        self._sky = pano
        # fixed-point remap tables for SKY_PHASES sub-pixel yaw offsets; a frame picks one and
        # shifts the panorama by whole columns, which keeps the per-frame work to one remap
        mx = (az * ppr + pano.pad).astype(np.float32)
        my = ((top - el) * ppr).astype(np.float32)
        self._sky_maps = [
            cv2.convertMaps(mx + np.float32(p / self.SKY_PHASES), my, cv2.CV_16SC2)
            for p in range(self.SKY_PHASES)
        ]

    def _build_noise(self) -> None:
        cam = self.camera
        rng = np.random.default_rng(self.seed + 104729)
        shape = (cam.height + self.NOISE_PAD, cam.width + self.NOISE_PAD, 3)
        self._noise: list[tuple[np.ndarray, np.ndarray]] = []
        if cam.noise_std <= 0:
            return
        for _ in range(self.NOISE_BANK):
            n = np.rint(rng.normal(0.0, cam.noise_std, shape)).astype(np.int16)
            pos = np.clip(n, 0, 255).astype(np.uint8)
            neg = np.clip(-n, 0, 255).astype(np.uint8)
            self._noise.append((pos, neg))

    # ----- per frame --------------------------------------------------------------------------
    def render(
        self,
        world_T_base: np.ndarray,
        others: Sequence[np.ndarray] | None = (),
        rng: np.random.Generator | None = None,
    ) -> np.ndarray:
        """The camera frame (uint8 BGR, H x W x 3) at ``world_T_base`` with cars at ``others``.

        The returned array is new for each call.
        """
        rng = self._rng if rng is None else rng
        out = self._out
        T = flat_pose(world_T_base)
        c_T_w = np.linalg.inv(T @ self.camera.base_T_cam)
        self._draw_sky(out, T)
        self._draw_ground(out, c_T_w)
        if others is not None and len(others):
            self._draw_cars(out, c_T_w, others)
        if self._noise:
            pos, neg = self._noise[int(rng.integers(len(self._noise)))]
            dy, dx = (int(k) for k in rng.integers(0, self.NOISE_PAD, 2))
            H, W = self.camera.height, self.camera.width
            cv2.add(out, pos[dy : dy + H, dx : dx + W], dst=out)
            cv2.subtract(out, neg[dy : dy + H, dx : dx + W], dst=out)
        return out.copy()

    def _draw_sky(self, out: np.ndarray, T: np.ndarray) -> None:
        if self._sky is None:
            return
        yaw = float(np.arctan2(T[1, 0], T[0, 0])) % (2.0 * np.pi)
        offset = yaw * self._sky.px_per_rad
        col = int(np.floor(offset))
        phase = int(round((offset - col) * self.SKY_PHASES))
        if phase == self.SKY_PHASES:
            col, phase = col + 1, 0
        m1, m2 = self._sky_maps[phase]
        src = self._sky.image[:, col:]
        if self._sky_scale == 1:
            cv2.remap(
                src,
                m1,
                m2,
                cv2.INTER_LINEAR,
                dst=out[: self.ground_row0],
                borderMode=cv2.BORDER_REPLICATE,
            )
            return
        small = cv2.remap(src, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        size = (self.camera.width, small.shape[0] * self._sky_scale)
        if size[1] == self._sky_rows:  # rows below the horizon are overwritten by the ground
            cv2.resize(small, size, dst=out[: self._sky_rows], interpolation=cv2.INTER_LINEAR)
        else:
            out[: self._sky_rows] = cv2.resize(small, size, interpolation=cv2.INTER_LINEAR)[
                : self._sky_rows
            ]

    def _draw_ground(self, out: np.ndarray, c_T_w: np.ndarray) -> None:
        world_T_img = np.linalg.inv(self.camera.K @ c_T_w[:3, [0, 1, 3]])  # image -> world plane
        W = self.camera.width
        for (r0, r1, lev, sc), (tex_T_world, full_T_small) in zip(
            self._bands, self._band_T, strict=True
        ):
            M = tex_T_world @ world_T_img @ full_T_small  # band pixel -> texel
            size = (W // sc, (r1 - r0) // sc)
            flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
            tex = self.ground.levels[lev]
            if sc == 1:
                cv2.warpPerspective(
                    tex,
                    M,
                    size,
                    dst=out[r0:r1],
                    flags=flags,
                    borderMode=cv2.BORDER_CONSTANT,
                    borderValue=self._far,
                )
            else:
                small = cv2.warpPerspective(
                    tex, M, size, flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=self._far
                )
                cv2.resize(small, (W, r1 - r0), dst=out[r0:r1], interpolation=cv2.INTER_LINEAR)

    def _project(self, pts_cam: np.ndarray) -> np.ndarray:
        """Optical-frame points (..., 3) -> pixel coordinates with 4 fractional bits (int32)."""
        K = self.camera.K
        uv = pts_cam[..., :2] / pts_cam[..., 2:3] * (K[0, 0], K[1, 1]) + (K[0, 2], K[1, 2])
        return np.round(uv * 16.0).astype(np.int32)

    def _draw_shadow(self, out: np.ndarray, c_T_car: np.ndarray) -> None:
        """Darken the ground under the car (footprint + 6 cm, soft edge)."""
        lo, hi = CAR_BOX_MIN_BASE - 0.06, CAR_BOX_MAX_BASE + 0.06
        g = -BASE_HEIGHT_M + 0.002
        quad = np.array(
            [[lo[0], lo[1], g], [hi[0], lo[1], g], [hi[0], hi[1], g], [lo[0], hi[1], g]]
        )
        poly = _clip_near(quad @ c_T_car[:3, :3].T + c_T_car[:3, 3], NEAR_M)
        if len(poly) < 3:
            return
        pts = self._project(poly)
        x0, y0 = np.maximum(pts.min(axis=0) // 16 - 4, 0)
        x1, y1 = pts.max(axis=0) // 16 + 5
        x1, y1 = min(x1, out.shape[1]), min(y1, out.shape[0])
        if x1 <= x0 or y1 <= y0:
            return
        mask = np.zeros((y1 - y0, x1 - x0), np.float32)
        cv2.fillConvexPoly(mask, pts - np.array([x0 * 16, y0 * 16], np.int32), 1.0, cv2.LINE_AA, 4)
        if min(mask.shape) > 6:
            mask = cv2.GaussianBlur(mask, (0, 0), 1.5)
        mask[mask < 0.02] = 0.0
        strength = 0.35 + 0.3 * (1.0 - self.lighting.ambient)
        keep = 1.0 - strength * mask  # exactly 1 outside the shadow: those pixels stay untouched
        roi = out[y0:y1, x0:x1]
        out[y0:y1, x0:x1] = (roi * keep[..., None]).astype(np.uint8)

    def _draw_car(self, out: np.ndarray, c_T_car: np.ndarray, w_R_c: np.ndarray) -> None:
        """Fill the camera-facing quads of one car, clipped to the near plane, in painter's order."""
        mesh = self._mesh
        R, t = c_T_car[:3, :3], c_T_car[:3, 3]
        pc = mesh.quads @ R.T + t  # (Q, 4, 3) optical frame
        n_cam = mesh.normals @ R.T
        visible = np.einsum("qj,qj->q", n_cam, pc[:, 0]) < 0.0
        # Lambert shading with an ambient term, under the run's light
        lt = self.lighting
        n_w = n_cam @ w_R_c.T
        k = lt.ambient * (0.75 + 0.25 * n_w[:, 2]) + (1.0 - lt.ambient) * np.maximum(
            n_w @ lt.sun_direction_world, 0.0
        )
        bgr = np.clip(mesh.bgr * (0.35 + 0.9 * k)[:, None] * lt.channel_gain, 0.0, 255.0)
        in_front = bool(pc[..., 2].min() >= NEAR_M)
        uv = self._project(pc) if in_front else None
        # wheels first (far to near), then shell and deck: the deck goes first when the camera is
        # below the shell's top (then the shell can hide the deck's lower part, never the reverse)
        cam_in_car = -R.T @ t
        wd = np.linalg.norm(mesh.wheel_centres - cam_in_car, axis=1)
        order = [int(i) for i in np.argsort(-wd)]
        order += [4, 5] if cam_in_car[2] > mesh.shell_top else [5, 4]
        for g in order:
            for q in np.flatnonzero(visible & (mesh.group == g)):
                if in_front:
                    pts = uv[q]
                else:
                    poly = _clip_near(pc[q], NEAR_M)
                    if len(poly) < 3:
                        continue
                    pts = self._project(poly)
                c = bgr[q]
                cv2.fillConvexPoly(
                    out, pts, (float(c[0]), float(c[1]), float(c[2])), cv2.LINE_AA, 4
                )

    def _draw_cars(self, out: np.ndarray, c_T_w: np.ndarray, others: Sequence[np.ndarray]) -> None:
        w_R_c = c_T_w[:3, :3].T
        corners = car_box_corners_base()
        W, H = self.camera.width, self.camera.height
        cars = []
        for pose in others:
            c_T_car = c_T_w @ flat_pose(pose)
            pc = corners @ c_T_car[:3, :3].T + c_T_car[:3, 3]
            if pc[:, 2].max() < NEAR_M:  # entirely behind the near plane
                continue
            if pc[:, 2].min() >= NEAR_M:  # entirely in front: skip it if it projects off the image
                uv = self._project(pc) / 16.0
                if (
                    uv[:, 0].max() < -8
                    or uv[:, 0].min() > W + 8
                    or uv[:, 1].max() < -8
                    or uv[:, 1].min() > H + 8
                ):
                    continue
            cars.append((float(np.linalg.norm(pc.mean(axis=0))), c_T_car))
        cars.sort(key=lambda c: -c[0])
        for _, c_T_car in cars:
            self._draw_shadow(out, c_T_car)
        for _, c_T_car in cars:
            self._draw_car(out, c_T_car, w_R_c)


# ----- messages -------------------------------------------------------------------------------------
def camera_info_msg(camera: CameraModel, t_ns: int) -> Any:
    """sensor_msgs/CameraInfo of ``camera`` stamped ``t_ns`` (plumb_bob, zero distortion)."""
    K = np.asarray(camera.K, dtype=float)
    P = np.hstack([K, np.zeros((3, 1))])
    roi = msg(
        "sensor_msgs/msg/RegionOfInterest",
        x_offset=0,
        y_offset=0,
        height=0,
        width=0,
        do_rectify=False,
    )
    return msg(
        CAMERA_INFO,
        header=header(t_ns, camera.frame_id),
        height=camera.height,
        width=camera.width,
        distortion_model="plumb_bob",
        D=np.asarray(camera.D, dtype=np.float64).copy(),
        K=K.reshape(-1).copy(),
        R=np.eye(3).reshape(-1),
        P=P.reshape(-1),
        binning_x=0,
        binning_y=0,
        roi=roi,
    )


def encode_compressed(
    img: np.ndarray, t_ns: int, quality: int = 90, frame_id: str = CAMERA_FRAME_ID
) -> Any:
    """sensor_msgs/CompressedImage (JPEG, format "bgr8; jpeg compressed bgr8") of a BGR frame."""
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise TwopointError(f"JPEG encoding failed for an image of shape {img.shape}")
    return msg(
        COMPRESSED_IMAGE,
        header=header(t_ns, frame_id),
        format="bgr8; jpeg compressed bgr8",
        data=buf.reshape(-1),
    )


def encode_raw(img: np.ndarray, t_ns: int, frame_id: str = CAMERA_FRAME_ID) -> Any:
    """sensor_msgs/Image, encoding bgr8, of a BGR frame."""
    img = np.ascontiguousarray(img, dtype=np.uint8)
    if img.ndim != 3 or img.shape[2] != 3:
        raise TwopointError(f"raw image: expected H x W x 3 BGR, got shape {img.shape}")
    h, w = img.shape[:2]
    return msg(
        IMAGE,
        header=header(t_ns, frame_id),
        height=h,
        width=w,
        encoding="bgr8",
        is_bigendian=0,
        step=w * 3,
        data=img.reshape(-1),
    )


_RAW_CHANNELS = {"bgr8": 3, "rgb8": 3, "bgra8": 4, "rgba8": 4, "mono8": 1, "8UC3": 3, "8UC1": 1}


def decode_image(message: Any) -> np.ndarray:
    """BGR uint8 (H, W, 3) frame of a sensor_msgs/CompressedImage or sensor_msgs/Image message.

    Raw encodings: bgr8, rgb8, bgra8, rgba8, mono8 (and 8UC3 as bgr8, 8UC1 as mono8).
    """
    if hasattr(message, "format"):  # CompressedImage
        img = cv2.imdecode(np.frombuffer(bytes(message.data), np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise TwopointError(f"CompressedImage: cannot decode data of format '{message.format}'")
        return img
    enc = str(message.encoding)
    if enc not in _RAW_CHANNELS:
        raise TwopointError(
            f"Image: unsupported encoding '{enc}' (use one of {', '.join(_RAW_CHANNELS)})"
        )
    ch = _RAW_CHANNELS[enc]
    h, w, step = int(message.height), int(message.width), int(message.step)
    data = np.frombuffer(
        bytes(message.data) if not isinstance(message.data, np.ndarray) else message.data, np.uint8
    )
    if step < w * ch or len(data) < step * h:
        raise TwopointError(f"Image: {len(data)} bytes do not hold {h}x{w} {enc} with step {step}")
    img = data[: step * h].reshape(h, step)[:, : w * ch].reshape(h, w, ch)
    if enc in ("rgb8",):
        return cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    if enc == "rgba8":
        return cv2.cvtColor(img, cv2.COLOR_RGBA2BGR)
    if enc == "bgra8":
        return cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    if ch == 1:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    return img.copy()
