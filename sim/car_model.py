"""The simulated AutoRally as the camera draws it: boxes (body, deck, wheels) with decals, as quads.

Coordinates are the car's base_link (m); the ground is at z = -AXLE_HEIGHT_M. The shell is the
car's bounding box of :func:`twopoint.autorally.car_box_corners_base` from 0.10 m above the ground,
so a label box drawn around those corners encloses everything the renderer paints.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twopoint.autorally import (
    AXLE_HEIGHT_M,
    BODY_BOX_MAX_BASE_M,
    BODY_BOX_MIN_BASE_M,
    LF_M,
    LR_M,
    box_corners,
)

NEAR_M = 0.05  # near clipping plane of the car polygons (optical depth, m)

# Box faces by corner index (corner i has bits x=i>>2, y=(i>>1)&1, z=i&1), outward normals.
_FACES = (
    ((0, 1, 3, 2), (-1.0, 0.0, 0.0)),
    ((4, 6, 7, 5), (1.0, 0.0, 0.0)),
    ((0, 4, 5, 1), (0.0, -1.0, 0.0)),
    ((2, 3, 7, 6), (0.0, 1.0, 0.0)),
    ((0, 2, 6, 4), (0.0, 0.0, -1.0)),
    ((1, 5, 7, 3), (0.0, 0.0, 1.0)),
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


def car_parts(body_bgr: tuple[float, float, float]) -> dict[str, list[_Part]]:
    """Boxes of the car in its base_link, grouped by drawing role (wheels, shell, deck)."""
    g = -AXLE_HEIGHT_M  # ground in base_link
    lo, hi = BODY_BOX_MIN_BASE_M, BODY_BOX_MAX_BASE_M
    tyre = np.array([26.0, 26.0, 28.0])
    r = AXLE_HEIGHT_M  # wheel radius
    wheels = [
        _Part(box_corners((xa - r, y0, g), (xa + r, y1, g + 2 * r)), tyre)
        for xa in (LF_M, -LR_M)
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
            box_corners((lo[0], lo[1], z0), (hi[0], hi[1], z1)),
            np.asarray(body_bgr, dtype=float),
            {0: _rear_decals(lo[0], z0, z1), 1: front, **side},
        )
    ]
    deck = [
        _Part(box_corners((-0.30, -0.24, z1), (0.30, 0.24, hi[2])), np.array([45.0, 45.0, 48.0]))
    ]
    return {"wheels": wheels, "shell": shell, "deck": deck}


@dataclass(frozen=True, eq=False)
class CarMesh:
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
    def build(cls, parts: dict[str, list[_Part]]) -> CarMesh:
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


def clip_near(poly: np.ndarray, near: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a polygon (N, 3, optical frame) to z >= near."""
    if len(poly) and float(poly[:, 2].min()) >= near:  # wholly in front: a copy, as clipped
        return np.array(poly, dtype=float)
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
