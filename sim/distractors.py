"""Distractors beside the track (issue 20): parked vehicles, traffic cones, people, barrels.

Things a one-class "AutoRally" detector must not fire on. The settings are
``camera.appearance.distractors`` (:class:`DistractorsConfig`); :func:`place` puts them down once
per run, off the driving surface, from the camera sensor's own stream (spawned after every other,
so with them off every frame is byte for byte as before); :class:`DistractorScene` turns them
into convex solids (boxes, prisms, frusta: faces padded to ``MAX_VERTS`` vertices) that the
renderer (sim/render.py) culls against the view frustum and fills with ``cv2.fillConvexPoly``
after back-face culling, far to near together with the other cars, over a soft contact shadow.
They are static, so their faces are shaded once, at build, under the run's light.

Frames: positions are world ENU metres on the ground (z = 0); an object's frame has x along its
yaw, y to its left, z up, origin at the middle of its footprint on the ground. ``truth.json``
lists them (:meth:`Distractor.truth`) for evaluation only.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from twopoint.errors import TwopointError
from twopoint.sim.lighting import Lighting
from twopoint.track import Track

KINDS = ("vehicle", "cone", "person", "barrel")
VEHICLE_STYLES = ("sedan", "van", "pickup")
MAX_VERTS = 12  # vertices per face after padding (a barrel's 12-gon top)
_SKIN_RGB = ("#f1c27d", "#c68642", "#8d5524", "#e0ac69")
_GLASS_BGR = (62.0, 52.0, 44.0)
_TYRE_BGR = (26.0, 26.0, 28.0)


@dataclass
class DistractorKindConfig:
    """One kind's share of the mix and its size and colour ranges. ``length_m`` is along the
    object's yaw (a cone's base or a barrel's diameter; for a person the body's depth),
    ``width_m`` across it (ignored for cones and barrels; a person's shoulders); one colour of
    ``colours_rgb`` (hex ``#rrggbb``) is drawn per object, brightness jittered +-15 % (a person:
    one for the shirt, one for the trousers)."""

    weight: float = 1.0
    length_m: list[float] = field(default_factory=lambda: [1.0, 1.0])
    width_m: list[float] = field(default_factory=lambda: [1.0, 1.0])
    height_m: list[float] = field(default_factory=lambda: [1.0, 1.0])
    colours_rgb: list[str] = field(default_factory=lambda: ["#808080"])


def _kind(
    length: list[float], width: list[float], height: list[float], colours: list[str]
) -> DistractorKindConfig:
    return DistractorKindConfig(1.0, length, width, height, colours)


@dataclass
class DistractorsConfig:
    """Static things beside the track, ``per_100m`` of track (0: none), the nearest point of each
    footprint ``distance_m`` [lo, hi] beyond the edge of the driving surface (of any part of the
    track), not drawn beyond ``max_range_m`` from the camera."""

    per_100m: float = 0.0
    distance_m: list[float] = field(default_factory=lambda: [0.5, 6.0])
    max_range_m: float = 80.0
    vehicle: DistractorKindConfig = field(
        default_factory=lambda: _kind(
            [3.6, 5.2],
            [1.6, 2.0],
            [1.4, 2.3],
            ["#e8e8e8", "#1e2a44", "#7a7f85", "#2f5d3a", "#c9b27c", "#101010", "#3b6fb6"],
        )
    )
    cone: DistractorKindConfig = field(
        default_factory=lambda: _kind([0.28, 0.4], [0.28, 0.4], [0.45, 0.75], ["#ff6a00"])
    )
    person: DistractorKindConfig = field(
        default_factory=lambda: _kind(
            [0.22, 0.3],
            [0.42, 0.52],
            [1.55, 1.9],
            ["#22304a", "#5a5a5a", "#b03030", "#e0e0e0", "#355e3b", "#c8a050", "#1a1a1a"],
        )
    )
    barrel: DistractorKindConfig = field(
        default_factory=lambda: _kind(
            [0.55, 0.62], [0.55, 0.62], [0.85, 0.95], ["#1f4fa0", "#2e7d32", "#f2c200", "#8a8a8a"]
        )
    )


def check(cfg: DistractorsConfig, pre: str = "camera.appearance.distractors") -> None:
    """One-line refusals of settings that cannot be drawn, naming the key."""

    def span(name: str, v: list[float], lo: float) -> None:
        if len(v) != 2 or not lo <= float(v[0]) <= float(v[1]):
            raise TwopointError(f"{pre}.{name}={list(v)}: expected [lo, hi] with {lo} <= lo <= hi")

    if cfg.per_100m < 0.0:
        raise TwopointError(f"{pre}.per_100m={cfg.per_100m}: must be >= 0")
    span("distance_m", cfg.distance_m, 0.0)
    if not cfg.max_range_m > 0.0:
        raise TwopointError(f"{pre}.max_range_m={cfg.max_range_m}: must be > 0")
    total = 0.0
    for k in KINDS:
        kc: DistractorKindConfig = getattr(cfg, k)
        if kc.weight < 0.0:
            raise TwopointError(f"{pre}.{k}.weight={kc.weight}: must be >= 0")
        total += kc.weight
        for name in ("length_m", "width_m", "height_m"):
            span(f"{k}.{name}", getattr(kc, name), 0.01)
        if not kc.colours_rgb:
            raise TwopointError(f"{pre}.{k}.colours_rgb=[]: name at least one #rrggbb colour")
        for c in kc.colours_rgb:
            try:
                _bgr(c)
            except ValueError:
                raise TwopointError(f"{pre}.{k}.colours_rgb: {c!r} is not #rrggbb") from None
    if cfg.per_100m > 0.0 and total <= 0.0:
        raise TwopointError(f"{pre}: every kind's weight is 0 (set vehicle.weight, ...)")


def _bgr(hex_rgb: str) -> tuple[float, float, float]:
    s = str(hex_rgb).strip()
    if len(s) != 7 or s[0] != "#":
        raise ValueError(hex_rgb)
    r, g, b = (int(s[i : i + 2], 16) for i in (1, 3, 5))
    return float(b), float(g), float(r)


def _hex(bgr: tuple[float, float, float]) -> str:
    b, g, r = (int(round(min(max(c, 0.0), 255.0))) for c in bgr)
    return f"#{r:02x}{g:02x}{b:02x}"


@dataclass(frozen=True)
class Distractor:
    """One placed object: ``kind`` (and ``style``: a vehicle's sedan, van or pickup), the middle
    of its footprint ``x_m, y_m`` (world, on the ground), ``yaw_rad``, its size and colours
    (``#rrggbb``; a person: shirt, trousers, skin)."""

    kind: str
    x_m: float
    y_m: float
    yaw_rad: float
    length_m: float
    width_m: float
    height_m: float
    colours_rgb: tuple[str, ...]
    style: str = ""

    def truth(self) -> dict[str, object]:
        """The record of ``truth.json`` (evaluation only)."""
        d = asdict(self)
        d["colours_rgb"] = list(self.colours_rgb)
        return d

    def footprint_xy(self) -> np.ndarray:
        """The footprint's outline (N, 2) in the world: its rectangle, or a round object's
        octagon."""
        if self.kind in ("cone", "barrel"):
            r = 0.5 * self.length_m * (1.15 if self.kind == "cone" else 1.0)  # a cone's base plate
            a = np.arange(8) * (2.0 * math.pi / 8)
            local = np.c_[r * np.cos(a), r * np.sin(a)] / math.cos(math.pi / 8)
        else:
            hl, hw = 0.5 * self.length_m, 0.5 * self.width_m
            local = np.array([[-hl, -hw], [hl, -hw], [hl, hw], [-hl, hw]])
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return local @ np.array([[c, s], [-s, c]]) + (self.x_m, self.y_m)


def place(track: Track, cfg: DistractorsConfig, rng: np.random.Generator) -> list[Distractor]:
    """``cfg.per_100m`` distractors per 100 m of ``track``, each footprint's nearest point
    ``distance_m`` beyond the driving surface's edge (measured to the whole track, so a bend
    elsewhere cannot bring it onto the surface), apart from the others; a draw that fails 20
    times is dropped."""
    n = int(round(cfg.per_100m * track.length_m / 100.0))
    kinds = [k for k in KINDS if getattr(cfg, k).weight > 0.0]
    if n == 0 or not kinds:
        return []
    p = np.array([getattr(cfg, k).weight for k in kinds], float)
    p /= p.sum()
    lo, hi = (float(v) for v in cfg.distance_m)
    out: list[Distractor] = []
    for _ in range(n):
        kind = kinds[int(rng.choice(len(kinds), p=p))]
        kc: DistractorKindConfig = getattr(cfg, kind)
        length = float(rng.uniform(*kc.length_m))
        width = length if kind in ("cone", "barrel") else float(rng.uniform(*kc.width_m))
        height = float(rng.uniform(*kc.height_m))
        n_col = 2 if kind == "person" else 1
        colours = []
        for _c in range(n_col):
            base = _bgr(kc.colours_rgb[int(rng.integers(len(kc.colours_rgb)))])
            colours.append(_hex(tuple(c * float(rng.uniform(0.85, 1.15)) for c in base)))
        if kind == "person":
            colours.append(_SKIN_RGB[int(rng.integers(len(_SKIN_RGB)))])
        style = VEHICLE_STYLES[int(rng.integers(len(VEHICLE_STYLES)))] if kind == "vehicle" else ""
        for _try in range(20):
            s = float(rng.uniform(0.0, track.length_m))
            side = 1.0 if rng.random() < 0.5 else -1.0
            d = float(rng.uniform(lo, hi))
            heading = float(track.heading(s))
            if kind == "vehicle":  # parked along the track, either way, a little askew
                rel = float(rng.uniform(-0.35, 0.35)) + (math.pi if rng.random() < 0.5 else 0.0)
            else:
                rel = float(rng.uniform(-math.pi, math.pi))
            across = 0.5 * (abs(length * math.sin(rel)) + abs(width * math.cos(rel)))
            half = 0.5 * float(track.width_at(s))
            x, y = track.offset_point(s, side * (half + d + across + 0.02))
            obj = Distractor(
                kind,
                float(x),
                float(y),
                math.remainder(heading + rel, 2.0 * math.pi),
                length,
                width,
                height,
                tuple(colours),
                style,
            )
            if _clear(track, obj, lo, out):
                out.append(obj)
                break
    return out


def edge_gap_m(track: Track, obj: Distractor) -> float:
    """How far the footprint's nearest point lies beyond the driving surface's edge (m)."""
    pr = track.project(obj.footprint_xy())
    return float(np.min(np.abs(pr.lateral_m) - pr.width_m / 2.0))


def _clear(track: Track, obj: Distractor, lo: float, placed: list[Distractor]) -> bool:
    if edge_gap_m(track, obj) < lo - 1e-9:
        return False
    r = 0.5 * math.hypot(obj.length_m, obj.width_m)
    for o in placed:
        if math.hypot(o.x_m - obj.x_m, o.y_m - obj.y_m) < r + 0.5 * math.hypot(
            o.length_m, o.width_m
        ):
            return False
    return True


# ----- geometry -------------------------------------------------------------------------------
def _pad(poly: np.ndarray) -> np.ndarray:
    """A face's vertices (k, 3) padded to MAX_VERTS by repeating the last (fillConvexPoly draws
    the same polygon)."""
    return np.vstack([poly, np.repeat(poly[-1:], MAX_VERTS - len(poly), axis=0)])


def _box(
    x: tuple[float, float],
    y: tuple[float, float],
    z: tuple[float, float],
    bgr: tuple[float, float, float],
    top_bgr: tuple[float, float, float] | None = None,
    side_bgr: tuple[float, float, float] | None = None,
) -> list[tuple[np.ndarray, np.ndarray, tuple[float, float, float]]]:
    """The six faces (vertices, outward normal, BGR) of an axis-aligned box; ``side_bgr`` for
    the four vertical faces, ``top_bgr`` for the top (default ``bgr``)."""
    (x0, x1), (y0, y1), (z0, z1) = x, y, z
    vert = side_bgr if side_bgr is not None else bgr
    f = [
        ([[x0, y0, z0], [x0, y1, z0], [x0, y1, z1], [x0, y0, z1]], (-1, 0, 0), vert),
        ([[x1, y0, z0], [x1, y0, z1], [x1, y1, z1], [x1, y1, z0]], (1, 0, 0), vert),
        ([[x0, y0, z0], [x0, y0, z1], [x1, y0, z1], [x1, y0, z0]], (0, -1, 0), vert),
        ([[x0, y1, z0], [x1, y1, z0], [x1, y1, z1], [x0, y1, z1]], (0, 1, 0), vert),
        ([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0]], (0, 0, -1), bgr),
        ([[x0, y0, z1], [x0, y1, z1], [x1, y1, z1], [x1, y0, z1]], (0, 0, 1), top_bgr or bgr),
    ]
    return [(np.array(v, float), np.array(n, float), c) for v, n, c in f]


def _frustum(
    r0: float,
    r1: float,
    z0: float,
    z1: float,
    sides: int,
    bgr: tuple[float, float, float],
    top: bool,
) -> list[tuple[np.ndarray, np.ndarray, tuple[float, float, float]]]:
    """A regular ``sides``-gon frustum (radius ``r0`` at z0 to ``r1`` at z1, circumscribing the
    circle) about the z axis: its side faces and, with ``top``, its top."""
    a = (np.arange(sides) + 0.5) * (2.0 * math.pi / sides)
    k = 1.0 / math.cos(math.pi / sides)
    ring0 = np.c_[k * r0 * np.cos(a), k * r0 * np.sin(a), np.full(sides, z0)]
    ring1 = np.c_[k * r1 * np.cos(a), k * r1 * np.sin(a), np.full(sides, z1)]
    slope = k * (r0 - r1) / max(z1 - z0, 1e-9)
    faces = []
    for i in range(sides):
        j = (i + 1) % sides
        mid = a[i] + math.pi / sides
        n = np.array([math.cos(mid), math.sin(mid), slope])
        faces.append(
            (np.array([ring0[i], ring0[j], ring1[j], ring1[i]]), n / np.linalg.norm(n), bgr)
        )
    if top:
        faces.append((ring1.copy(), np.array([0.0, 0.0, 1.0]), bgr))
    return faces


Face = tuple[np.ndarray, np.ndarray, tuple[float, float, float]]


def _parts(obj: Distractor) -> list[list[Face]]:
    """The object's convex solids in its own frame, each a list of faces."""
    L, W, H = obj.length_m, obj.width_m, obj.height_m
    cols = [_bgr(c) for c in obj.colours_rgb]
    hl, hw = 0.5 * L, 0.5 * W
    if obj.kind == "vehicle":
        body = cols[0]
        cab = {
            "sedan": (-0.30, 0.15, 0.60),
            "van": (-0.50, 0.30, 0.55),
            "pickup": (-0.05, 0.22, 0.58),
        }
        c0, c1, zc = cab.get(obj.style, cab["sedan"])
        zb = 0.19 * H  # the body's underside: the tyres show below it
        inset = 0.06 * W
        parts = [_box((c0 * L, c1 * L), (-hw + inset, hw - inset), (zc * H, H), _GLASS_BGR, body)]
        parts.append(_box((-hl, hl), (-hw, hw), (zb, zc * H), body))
        r = 0.07 * L  # half a tyre's visible length
        for xa in (-0.32 * L, 0.32 * L):
            for ya in ((-hw + 0.02, -hw + 0.24 * W), (hw - 0.24 * W, hw - 0.02)):
                parts.append(_box((xa - r, xa + r), ya, (0.0, zb), _TYRE_BGR))
        return parts
    if obj.kind == "person":
        shirt, trousers, skin = cols
        d = 0.5 * L
        zl, zt, zh = 0.47 * H, 0.82 * H, 0.86 * H
        hh = 0.065 * H
        return [
            _box((-hh, hh), (-hh, hh), (zh, H), skin),
            _box((-d, d), (-0.36 * W, 0.36 * W), (zl, zt), shirt),
            _box((-0.7 * d, 0.7 * d), (0.37 * W, 0.5 * W), (0.5 * H, 0.81 * H), shirt),
            _box((-0.7 * d, 0.7 * d), (-0.5 * W, -0.37 * W), (0.5 * H, 0.81 * H), shirt),
            _box((-0.8 * d, 0.8 * d), (0.02 * W, 0.33 * W), (0.0, zl), trousers),
            _box((-0.8 * d, 0.8 * d), (-0.33 * W, -0.02 * W), (0.0, zl), trousers),
        ]
    if obj.kind == "cone":
        orange = cols[0]
        white = (235.0, 235.0, 235.0)
        plate = 0.04 * H
        r0, r1 = 0.42 * L, 0.08 * L

        def rad(z: float) -> float:
            return r0 + (r1 - r0) * (z - plate) / (H - plate)

        za, zb2 = plate + 0.42 * (H - plate), plate + 0.6 * (H - plate)
        p = 0.5 * 1.15 * L
        cone = _frustum(r0, rad(za), plate, za, 8, orange, False)
        cone += _frustum(rad(za), rad(zb2), za, zb2, 8, white, False)
        cone += _frustum(rad(zb2), r1, zb2, H, 8, orange, True)
        return [_box((-p, p), (-p, p), (0.0, plate), orange), cone]
    # barrel: a 12-sided prism, the top a shade darker
    top = tuple(0.8 * c for c in cols[0])
    faces = _frustum(hl, hl, 0.0, H, 12, cols[0], False)
    faces += [(f[0], f[1], top) for f in _frustum(hl, hl, 0.0, H, 12, cols[0], True)[-1:]]
    return [faces]


@dataclass(frozen=True, eq=False)
class _Solid:
    """One object's faces in the world, ready to draw: faces (F, MAX_VERTS, 3), and the same
    as indices (F, MAX_VERTS) into its distinct vertices (V, 3) (transformed once a frame); first
    vertices (F, 3) and outward normals (F, 3) for back-face culling, shaded BGR (F, 3), the part
    of each face (F,) and its real vertex count (F,); each part's faces, z span (P, 2) and middle
    (P, 3); the footprint outline (k, 3) at the ground for the shadow; the middle (3,) and
    bounding radius of the whole."""

    faces: np.ndarray
    verts: np.ndarray
    face_idx: np.ndarray
    first: np.ndarray
    normals: np.ndarray
    bgr: np.ndarray
    part: np.ndarray
    n_verts: np.ndarray
    part_faces: tuple[np.ndarray, ...]
    z_span: np.ndarray
    part_mid: np.ndarray
    footprint: np.ndarray
    centre: np.ndarray
    radius: float


class DistractorScene:
    """The placed ``objects`` as world-frame solids shaded under ``lighting``, and the cheap
    culling of them for a frame (:meth:`visible`)."""

    def __init__(self, objects: list[Distractor], lighting: Lighting, max_range_m: float) -> None:
        self.objects = list(objects)
        self.max_range_m = float(max_range_m)
        self.solids = [self._solid(o, lighting) for o in self.objects]
        self.centres = np.array([s.centre for s in self.solids]).reshape(-1, 3)
        self.radii = np.array([s.radius for s in self.solids], float)
        # the same as Python lists, read face by face every frame
        self._part_faces = [[pf.tolist() for pf in s.part_faces] for s in self.solids]
        self.n_verts = [s.n_verts.tolist() for s in self.solids]
        self._z_span = [s.z_span.tolist() for s in self.solids]
        self._part_mid = [s.part_mid.tolist() for s in self.solids]

    @staticmethod
    def _solid(obj: Distractor, lt: Lighting) -> _Solid:
        c, s = math.cos(obj.yaw_rad), math.sin(obj.yaw_rad)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        t = np.array([obj.x_m, obj.y_m, 0.0])
        faces, normals, bgr, part, spans, mids, nv = [], [], [], [], [], [], []
        for i, p in enumerate(_parts(obj)):
            pv = np.vstack([f[0] for f in p])
            spans.append((float(pv[:, 2].min()), float(pv[:, 2].max())))
            mids.append(pv.mean(axis=0) @ R.T + t)
            for v, n, col in p:
                faces.append(_pad(v @ R.T + t))
                nv.append(len(v))
                normals.append(R @ n)
                bgr.append(col)
                part.append(i)
        F = np.array(faces)
        N = np.array(normals)
        # Lambert with an ambient term under the run's light (as the cars: sim/render.py)
        k = lt.ambient * (0.75 + 0.25 * N[:, 2]) + (1.0 - lt.ambient) * np.maximum(
            N @ lt.sun_direction_world, 0.0
        )
        shaded = np.clip(np.array(bgr) * (0.35 + 0.9 * k)[:, None] * lt.channel_gain, 0.0, 255.0)
        fp = obj.footprint_xy()
        grow = 0.06 if obj.kind != "vehicle" else 0.12
        mid_xy = fp.mean(axis=0)
        fp = mid_xy + (fp - mid_xy) * (1.0 + grow / max(0.5 * min(obj.length_m, obj.width_m), 0.05))
        allv = F.reshape(-1, 3)
        verts, inv = np.unique(allv.round(9), axis=0, return_inverse=True)
        centre = 0.5 * (allv.min(axis=0) + allv.max(axis=0))
        return _Solid(
            F,
            verts,
            inv.reshape(F.shape[:2]).astype(np.intp),
            F[:, 0].copy(),
            N,
            shaded,
            np.array(part),
            np.array(nv),
            tuple(np.flatnonzero(np.array(part) == k) for k in range(len(spans))),
            np.array(spans),
            np.array(mids),
            np.c_[fp, np.full(len(fp), 0.002)],
            centre,
            float(np.linalg.norm(allv - centre, axis=1).max()),
        )

    def visible(self, c_T_w: np.ndarray, planes: np.ndarray, near_m: float) -> np.ndarray:
        """Indices of the objects whose bounding sphere reaches into the view frustum (the
        optical frame's ``planes`` (4, 3), unit normals pointing out of it, through the
        camera), in front of ``near_m`` and within ``max_range_m``."""
        if not len(self.solids):
            return np.zeros(0, int)
        pc = self.centres @ c_T_w[:3, :3].T + c_T_w[:3, 3]
        r = self.radii
        keep = (pc[:, 2] > near_m - r) & (np.linalg.norm(pc, axis=1) < self.max_range_m + r)
        keep &= np.all(pc @ planes.T < r[:, None], axis=1)
        return np.flatnonzero(keep)

    def draw_order(self, i: int, cam_w: np.ndarray) -> list[int]:
        """Object ``i``'s parts in painter's order for a camera at ``cam_w`` (world): the parts
        vertically farther from the camera's height first (a head before the torso seen from
        below, a cone's base plate before the cone seen from above), then far to near."""
        cx, cy, cz = (float(v) for v in cam_w)
        keys = []  # (-gap, -distance) per part, in plain floats (a handful of parts)
        for (z0, z1), (mx, my, mz) in zip(self._z_span[i], self._part_mid[i], strict=True):
            dx, dy, dz = mx - cx, my - cy, mz - cz
            gap = max(z0 - cz, 0.0) + max(cz - z1, 0.0)
            keys.append((-gap, -math.sqrt(dx * dx + dy * dy + dz * dz)))
        return sorted(range(len(keys)), key=keys.__getitem__)

    def front_faces(self, i: int, cam_w: np.ndarray) -> list[int]:
        """Object ``i``'s faces that face a camera at ``cam_w`` (world), in painter's order
        (:meth:`draw_order` of their parts, each part's faces in their own order)."""
        s = self.solids[i]
        front = (np.einsum("fj,fj->f", s.normals, s.first - cam_w) < 0.0).tolist()
        pf = self._part_faces[i]
        return [f for p in self.draw_order(i, cam_w) for f in pf[p] if front[f]]
