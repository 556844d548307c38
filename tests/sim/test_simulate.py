"""`twopoint simulate`: determinism, the follow scenario, the camera, and bad input through the CLI."""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

import numpy as np
from cli_helpers import twopoint
from rosbags.highlevel import AnyReader

from twopoint import autorally as ar
from twopoint.bags import read_messages, typestore
from twopoint.images import decode_image
from twopoint.poses import planar_matrix as pose_matrix
from twopoint.sim import sensors as S
from twopoint.sim.scenario import build_cars
from twopoint.sim.simulate import simulate
from twopoint.sim.tracks import load_track


def payloads(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    with AnyReader([path], default_typestore=typestore()) as reader:
        for c, t, raw in reader.messages():
            out.setdefault(c.topic, []).append((t, bytes(raw)))
    return out


def test_same_seed_same_messages_other_seed_different(tmp_path: Path, sim_bag, sim_config) -> None:
    a = sim_bag("solo", 3.0, 7)  # camera on (the default)
    b = simulate(sim_config("solo", 3.0, 7, tmp_path / "again"))[-1]
    c = simulate(sim_config("solo", 3.0, 8, tmp_path / "other"))[-1]
    pa, pb, pc = payloads(a), payloads(b), payloads(c)
    assert ar.TOPIC_IMAGE_COMPRESSED in pa and len(pa[ar.TOPIC_IMAGE_COMPRESSED]) == 120
    assert pa == pb
    assert pa.keys() == pc.keys()
    for topic in (ar.TOPIC_IMU, ar.TOPIC_GPS, ar.TOPIC_WHEELS, ar.TOPIC_IMAGE_COMPRESSED):
        assert pa[topic] != pc[topic], topic
        assert [t for t, _ in pa[topic]] == [t for t, _ in pc[topic]]


def test_camera_frames_and_info(sim_bag) -> None:
    path = sim_bag("solo", 3.0, 7)
    frames = list(read_messages(path, [ar.TOPIC_IMAGE_COMPRESSED, ar.TOPIC_CAMERA_INFO]))
    imgs = [m for m in frames if m.topic == ar.TOPIC_IMAGE_COMPRESSED]
    infos = [m for m in frames if m.topic == ar.TOPIC_CAMERA_INFO]
    assert [m.t_ns for m in imgs] == [m.t_ns for m in infos]
    assert np.allclose(np.diff([m.t_ns for m in imgs]), 25_000_000)
    img = decode_image(imgs[-1].msg)
    assert img.shape == (512, 640, 3)
    assert infos[0].msg.width == 640 and infos[0].msg.height == 512
    assert img.std() > 10.0  # a rendered scene, not a blank frame


def _gt(path: Path) -> np.ndarray:
    rows = []
    for m in read_messages(path, [ar.TOPIC_GROUND_TRUTH]):
        q = m.msg.pose.pose.orientation
        p = m.msg.pose.pose.position
        rows.append((m.t_ns, p.x, p.y, 2 * math.atan2(q.z, q.w)))
    return np.array(rows)


def test_follow_keeps_the_lead_a_few_metres_ahead_in_view(sim_bag) -> None:
    ego_path = sim_bag("follow", 25.0, 1, camera__enabled=False)
    lead_path = ego_path.with_name("follow_lead.bag")
    ego, lead = _gt(ego_path), _gt(lead_path)
    assert np.array_equal(ego[:, 0], lead[:, 0])  # one clock
    track = load_track("paper_oval")
    assert track.inside(ego[:, 1:3], 0.3).all() and track.inside(lead[:, 1:3], 0.3).all()
    t = (ego[:, 0] - S.T0_NS) * 1e-9
    later = t > 4.0
    gap = (track.project(lead[:, 1:3]).s_m - track.project(ego[:, 1:3]).s_m) % track.length_m
    assert 2.0 < gap[later].min() and gap[later].max() < 5.0
    rel = lead[:, 1:3] - ego[:, 1:3]
    bearing = np.arctan2(rel[:, 1], rel[:, 0]) - ego[:, 3]
    bearing = np.degrees(np.arctan2(np.sin(bearing), np.cos(bearing)))
    assert np.abs(bearing[later]).max() < 35.0  # inside the camera's +-38 deg
    lead_topics = {
        m.topic for m in read_messages(lead_path, [ar.TOPIC_IMU, ar.TOPIC_GPS, ar.TOPIC_WHEELS])
    }
    assert lead_topics == {ar.TOPIC_IMU, ar.TOPIC_GPS, ar.TOPIC_WHEELS}


def test_follow_camera_sees_the_lead_car_at_its_true_pose(sim_bag, sim_config) -> None:
    """The recorded frame matches a re-render with the lead at its ground-truth pose, not without."""
    path = sim_bag("follow", 6.0, 2)
    frame = list(read_messages(path, [ar.TOPIC_IMAGE_COMPRESSED]))[-1]
    poses = {}
    for name, p in (("ego", path), ("lead", path.with_name("follow_lead.bag"))):
        m = next(m.msg for m in read_messages(p, [ar.TOPIC_GROUND_TRUTH]) if m.t_ns == frame.t_ns)
        q = m.pose.pose.orientation
        poses[name] = pose_matrix(
            m.pose.pose.position.x, m.pose.pose.position.y, 2 * math.atan2(q.z, q.w)
        )
    cfg = sim_config("follow", 6.0, 2, path.parent / "unused")
    track = load_track(cfg.track)
    cars = build_cars(cfg.scenario, track, cfg, cfg.seed)
    renderer = cars[-1].rig.camera.renderer  # the same textures and lighting as in the bag
    with_lead = renderer.render(poses["ego"], [poses["lead"]], np.random.default_rng(0)).astype(
        float
    )
    without = renderer.render(poses["ego"], [], np.random.default_rng(0)).astype(float)
    car = np.abs(with_lead - without).max(axis=2) > 40
    assert car.mean() > 0.01  # the lead covers a visible part of the view
    img = decode_image(frame.msg).astype(float)
    err_with = np.abs(img - with_lead)[car].mean()
    err_without = np.abs(img - without)[car].mean()
    assert err_with < 7.0  # a lead pose one frame (10 cm) off gives about 10
    assert err_without > 20.0


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return twopoint(None, "simulate", *args)


def _one_line_error(proc: subprocess.CompletedProcess[str], needle: str) -> None:
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("twopoint simulate: error:"), proc.stderr
    assert needle in lines[0]


def test_survey_through_the_cli_and_bad_input(tmp_path: Path) -> None:
    out = tmp_path / "run"
    ok = _cli(
        "world=ideal",  # the survey lap on the true centerline (the field world's wanders)
        "scenario=survey",
        "duration_s=6",
        "camera.enabled=false",
        f"out={out}",
        "progress=false",
    )
    assert ok.returncode == 0, ok.stderr
    gt = _gt(out / "survey.bag")
    track = load_track("paper_oval")
    t = (gt[:, 0] - S.T0_NS) * 1e-9
    assert np.abs(track.lateral_offset(gt[t > 4.0, 1:3])).max() < 0.1  # on the centerline
    assert sorted(p.name for p in out.iterdir()) == ["survey.bag", "truth.json"]

    # output exists: the existing bag is untouched
    before = (out / "survey.bag").stat().st_mtime_ns
    _one_line_error(_cli("scenario=survey", "duration_s=1", f"out={out}"), "output exists")
    assert (out / "survey.bag").stat().st_mtime_ns == before

    bad = tmp_path / "bad"
    _one_line_error(_cli("scenario=drift", f"out={bad}"), "scenario=drift")
    _one_line_error(_cli(f"track={tmp_path / 'missing.csv'}", f"out={bad}"), "missing.csv")
    malformed = tmp_path / "malformed.csv"
    malformed.write_text("x_m,y_m\n0,0\n1,oops\n")
    _one_line_error(_cli(f"track={malformed}", "scenario=follow", f"out={bad}"), "malformed.csv")
    assert not bad.exists() or not any(bad.iterdir())


def test_a_run_failing_midway_leaves_neither_follow_bag(tmp_path: Path) -> None:
    out = tmp_path / "stalled"  # a lead that never drives off: the run stops after 20 s
    proc = _cli(
        "scenario=follow",
        "laps=1",
        "driver.human_speed_mps=0",
        "camera.enabled=false",
        f"out={out}",
        "progress=false",
    )
    _one_line_error(proc, "stalled")
    # both bags were open: no bag, no partial, no lock; the directory the run made goes with them
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_run_by_laps_shows_its_bar_without_a_tqdm_warning(tmp_path: Path, sim_config) -> None:
    """The last tick passes the lap goal: the bar was updated past its total (TqdmWarning:
    clamping frac to range [0, 1], printed by every run)."""
    import warnings

    from tqdm import TqdmWarning

    cfg = sim_config("solo", None, 0, tmp_path / "laps", laps=0.03, camera__enabled=False)
    cfg.progress = True
    with warnings.catch_warnings():
        warnings.simplefilter("error", TqdmWarning)
        (bag,) = simulate(cfg)
    assert bag.is_file()
