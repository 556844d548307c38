"""Distractors beside the track (issue 20): each one drawn where its geometry projects, in its
colour, in front of or behind the leading car as their distances say, through the lens and the
tilted path; placed off the driving surface, the same for the same seed; off, not a byte moves;
bad settings refused in one line naming the key; truth.json lists them."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from twopoint.camera import CameraModel, project_world_points
from twopoint.errors import TwopointError
from twopoint.poses import planar_matrix
from twopoint.sim.appearance import AppearanceConfig, check, load_family
from twopoint.sim.distractors import (
    Distractor,
    DistractorKindConfig,
    DistractorScene,
    DistractorsConfig,
    edge_gap_m,
    place,
)
from twopoint.sim.lens import LensWarp
from twopoint.sim.lighting import Lighting
from twopoint.sim.render import CameraRenderer
from twopoint.sim.sensors import CameraConfig, CameraSensor
from twopoint.sim.tracks import load_track

TRACK = load_track("paper_oval")
LIGHT = Lighting(sun_azimuth_rad=0.5, sun_elevation_rad=math.radians(35.0), ambient=0.4)
S_CAR = 5.0  # the camera's arc length; the barrel stands 7 m ahead, 1 m beyond the right edge


def _pose(s_m: float, lateral_m: float = 0.0) -> np.ndarray:
    x, y = TRACK.offset_point(s_m, lateral_m)
    return planar_matrix(float(x), float(y), float(TRACK.heading(s_m)))


def _barrel(s_m: float = S_CAR + 7.0, beyond_m: float = 1.0, rgb: str = "#1f4fa0") -> Distractor:
    half = 0.5 * float(TRACK.width_at(s_m))
    x, y = TRACK.offset_point(s_m, -(half + beyond_m + 0.3))
    return Distractor("barrel", float(x), float(y), 0.0, 0.6, 0.6, 0.9, (rgb,))


def _renderer(cam: CameraModel, objs: list[Distractor]) -> CameraRenderer:
    return CameraRenderer(
        TRACK, cam, LIGHT, seed=2, noise_std=0.0, texture_ppm=20.0, distractors=objs
    )


def _mid(obj: Distractor) -> np.ndarray:
    return np.array([[obj.x_m, obj.y_m, 0.5 * obj.height_m]])


def _pixel(cam: CameraModel, pose: np.ndarray, pt: np.ndarray) -> tuple[int, int]:
    """The nearest pixel (u, v) of a world point (1, 3), in the frame."""
    uv, z = project_world_points(cam, pose, pt)
    u, v = (int(round(c)) for c in uv[0])
    assert z[0] > 0 and 0 <= u < cam.width and 0 <= v < cam.height
    return u, v


def _silhouette(cam: CameraModel, pose: np.ndarray, obj: Distractor) -> tuple[np.ndarray, ...]:
    """Pixel box (u0, v0, u1, v1) of the object's solids and its shadow's footprint."""
    s = DistractorScene([obj], LIGHT, 80.0).solids[0]
    pts = np.vstack([s.faces.reshape(-1, 3), s.footprint])
    uv, z = project_world_points(cam, pose, pts)
    assert (z > 0).all()
    return uv.min(axis=0), uv.max(axis=0)


@pytest.mark.parametrize("path", ["pinhole", "tilted"])
def test_a_distractor_shows_at_its_projected_position_in_its_colour_and_nowhere_else(
    path: str,
) -> None:
    cam = CameraModel.autorally(160, 128)
    pose = _pose(S_CAR)
    if path == "tilted":  # roll 3 deg, pitch -2 deg: the renderer's 6-DoF path
        r, p = math.radians(3.0), math.radians(-2.0)
        Rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
        Ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
        pose = pose.copy()
        pose[:3, :3] = pose[:3, :3] @ Rx @ Ry
    obj = _barrel()
    with_it = _renderer(cam, [obj]).render(pose, [], None).astype(int)
    without = _renderer(cam, []).render(pose, [], None).astype(int)
    u, v = _pixel(cam, pose, _mid(obj))
    b, g, r_ = with_it[v, u]
    assert b > r_ + 40 and b > g  # the blue barrel, where it projects
    assert np.abs(with_it[v, u] - without[v, u]).sum() > 60
    lo, hi = _silhouette(cam, pose, obj)
    changed = np.argwhere(np.abs(with_it - without).sum(axis=2) > 0)  # (v, u)
    assert len(changed) > 20
    m = 5  # the contact shadow's soft edge (a Gaussian of 1.5 px) and antialiasing
    assert (changed[:, 1] >= lo[0] - m).all() and (changed[:, 1] <= hi[0] + m).all()
    assert (changed[:, 0] >= lo[1] - m).all() and (changed[:, 0] <= hi[1] + m).all()


def test_a_distractor_shows_through_the_lens_where_plumb_bob_puts_it() -> None:
    cam = replace(CameraModel.autorally(160, 128), D=np.array([-0.28, 0.06, 0.0, 0.0, 0.0]))
    lens = LensWarp(cam)
    pose = _pose(S_CAR)
    obj = _barrel(S_CAR + 5.0, 0.5, "#f2c200")  # yellow, nearer: towards the distorted side
    frame = lens.apply(_renderer(lens.canvas, [obj]).render(pose, [], None)).astype(int)
    bare = lens.apply(_renderer(lens.canvas, []).render(pose, [], None)).astype(int)
    u, v = _pixel(cam, pose, _mid(obj))
    b, g, r = frame[v, u]
    assert r > b + 60 and g > b + 40  # yellow
    assert np.abs(frame[v, u] - bare[v, u]).sum() > 60


def test_the_nearer_of_a_distractor_and_the_leading_car_is_drawn_in_front() -> None:
    cam = CameraModel.autorally(160, 128)
    pose = _pose(S_CAR)
    # a blue van parked beyond the right edge, the leading car between it and the camera
    s_obj = S_CAR + 12.0
    half = 0.5 * float(TRACK.width_at(s_obj))
    x, y = TRACK.offset_point(s_obj, -(half + 1.5 + 0.9))
    van = Distractor(
        "vehicle",
        float(x),
        float(y),
        float(TRACK.heading(s_obj)),
        4.5,
        1.8,
        2.2,
        ("#3b6fb6",),
        "van",
    )
    u, v = _pixel(cam, pose, np.array([[van.x_m, van.y_m, 0.3]]))
    # the lead on the line of sight to the van's lower body, 5 m ahead
    ray = np.array([van.x_m, van.y_m]) - pose[:2, 3]
    lead_xy = pose[:2, 3] + 5.0 * ray / np.linalg.norm(ray)
    lead = planar_matrix(float(lead_xy[0]), float(lead_xy[1]), float(TRACK.heading(S_CAR + 5.0)))
    r = _renderer(cam, [van])
    px = r.render(pose, [lead], None)[v, u].astype(int)
    car_only = _renderer(cam, []).render(pose, [lead], None)[v, u].astype(int)
    assert np.abs(px - car_only).sum() <= 3  # the leading car hides the van there


def test_placement_is_off_the_surface_apart_and_fixed_by_the_seed() -> None:
    cfg = DistractorsConfig(per_100m=80.0, distance_m=[0.4, 2.0])
    for name in ("paper_oval", "tight_peanut"):
        track = load_track(name)
        objs = place(track, cfg, np.random.default_rng(3))
        assert len(objs) >= 0.8 * round(cfg.per_100m * track.length_m / 100.0)
        assert {o.kind for o in objs} == {"vehicle", "cone", "person", "barrel"}
        gaps = [edge_gap_m(track, o) for o in objs]
        assert min(gaps) >= 0.4 - 1e-9  # the footprint: off the driving surface, of any part
        # every face vertex of every solid off the surface too (nothing drawn on it)
        scene = DistractorScene(objs, LIGHT, 80.0)
        verts = np.vstack([s.faces.reshape(-1, 3)[:, :2] for s in scene.solids])
        pr = track.project(verts)
        assert (np.abs(pr.lateral_m) - pr.width_m / 2.0 >= 0.4 - 1e-6).all()
        for i, a in enumerate(objs):  # apart
            for b in objs[i + 1 :]:
                assert math.hypot(a.x_m - b.x_m, a.y_m - b.y_m) > 0.1
        again = place(track, cfg, np.random.default_rng(3))
        assert again == objs
        assert place(track, cfg, np.random.default_rng(4)) != objs
    only_cones = replace(cfg, vehicle=replace(cfg.vehicle, weight=0.0))
    only_cones = replace(
        only_cones,
        person=replace(cfg.person, weight=0.0),
        barrel=replace(cfg.barrel, weight=0.0),
    )
    assert {o.kind for o in place(TRACK, only_cones, np.random.default_rng(0))} == {"cone"}


def test_distractors_out_of_view_or_off_leave_every_byte_and_the_other_streams() -> None:
    cam = CameraModel.autorally(160, 128)
    pose = _pose(S_CAR)
    lead = _pose(S_CAR + 4.0)
    behind = _barrel(S_CAR - 6.0)  # behind the camera: culled
    base = _renderer(cam, []).render(pose, [lead], None)
    assert np.array_equal(_renderer(cam, [behind]).render(pose, [lead], None), base)
    # the camera sensor: its light, ground and noise streams the same with distractors on
    on = AppearanceConfig(distractors=DistractorsConfig(per_100m=30.0))
    sensors = [
        CameraSensor(
            TRACK, CameraConfig(width=160, height=128, appearance=a), np.random.default_rng(5)
        )
        for a in (AppearanceConfig(), on)
    ]
    off, with_on = sensors
    assert off.distractors == [] and len(with_on.distractors) > 5
    assert off.lighting == with_on.lighting
    assert all(
        np.array_equal(a, b)
        for a, b in zip(off.renderer.ground.levels, with_on.renderer.ground.levels, strict=True)
    )
    f_off = off.renderer.render(pose, [lead], off.rng)
    f_on = with_on.renderer.render(pose, [lead], with_on.rng)
    # the same noise drawn: outside the distractors' pixels the same bytes
    outside = np.ones(f_on.shape[:2], bool)
    n_seen = 0
    for obj in with_on.distractors:
        s = DistractorScene([obj], LIGHT, 80.0).solids[0]
        uv, z = project_world_points(cam, pose, np.vstack([s.faces.reshape(-1, 3), s.footprint]))
        if (z <= 0).any():
            continue
        (u0, v0), (u1, v1) = uv.min(axis=0) - 5, uv.max(axis=0) + 5
        if u1 < 0 or v1 < 0 or u0 >= cam.width or v0 >= cam.height:
            continue
        n_seen += 1
        outside[max(int(v0), 0) : max(int(v1) + 1, 0), max(int(u0), 0) : max(int(u1) + 1, 0)] = (
            False
        )
    assert n_seen >= 1 and not np.array_equal(f_off, f_on)
    assert np.array_equal(f_off[outside], f_on[outside])


@pytest.mark.parametrize(
    ("cfg", "key"),
    [
        (DistractorsConfig(per_100m=-1.0), "distractors.per_100m"),
        (DistractorsConfig(distance_m=[3.0, 1.0]), "distractors.distance_m"),
        (DistractorsConfig(max_range_m=0.0), "distractors.max_range_m"),
        (DistractorsConfig(cone=DistractorKindConfig(colours_rgb=["orange"])), "distractors.cone"),
        (
            DistractorsConfig(person=DistractorKindConfig(height_m=[0.0, 1.8])),
            "distractors.person.height_m",
        ),
        (DistractorsConfig(barrel=DistractorKindConfig(weight=-1.0)), "distractors.barrel.weight"),
        (
            DistractorsConfig(
                per_100m=5.0,
                vehicle=DistractorKindConfig(weight=0.0),
                cone=DistractorKindConfig(weight=0.0),
                person=DistractorKindConfig(weight=0.0),
                barrel=DistractorKindConfig(weight=0.0),
            ),
            "distractors: every kind's weight is 0",
        ),
    ],
)
def test_bad_distractor_settings_are_refused_in_one_line_naming_the_key(
    cfg: DistractorsConfig, key: str
) -> None:
    with pytest.raises(TwopointError, match=f"camera.appearance.{key}") as e:
        check(AppearanceConfig(distractors=cfg))
    assert "\n" not in str(e.value)


def test_families_place_distractors_and_truth_json_lists_them(tmp_path: Path) -> None:
    from twopoint.sim.simulate import SimulateConfig, simulate

    train, held = load_family("train_worn"), load_family("heldout_wet_shadows")
    assert train.distractors.per_100m > 0 and held.distractors.per_100m > 0
    assert held.distractors.vehicle.colours_rgb != train.distractors.vehicle.colours_rgb
    crowded = load_family("heldout_crowded")
    cfg = SimulateConfig(scenario="solo", duration_s=0.3, seed=1, out=str(tmp_path), progress=False)
    cfg.camera.width, cfg.camera.height = 160, 128
    cfg.camera.appearance = crowded
    simulate(cfg)
    truth = json.loads((tmp_path / "truth.json").read_text())
    objs = truth["distractors"]
    assert truth["appearance"] == "heldout_crowded"
    assert len(objs) >= 0.8 * round(60.0 * TRACK.length_m / 100.0)
    assert set(objs[0]) >= {"kind", "x_m", "y_m", "yaw_rad", "length_m", "width_m", "height_m"}
    placed = [Distractor(**{**o, "colours_rgb": tuple(o["colours_rgb"])}) for o in objs]
    assert min(edge_gap_m(TRACK, o) for o in placed) >= 0.2 - 1e-9
    # an off family writes no distractors key (truth.json as before)
    cfg2 = replace(
        cfg, out=str(tmp_path / "clean"), camera=replace(cfg.camera, appearance=AppearanceConfig())
    )
    simulate(cfg2)
    assert "distractors" not in json.loads((tmp_path / "clean" / "truth.json").read_text())
