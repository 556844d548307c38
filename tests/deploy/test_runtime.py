"""The on-vehicle runtime (deploy/runtime.py), ``twopoint replay`` and ``twopoint drive`` in the
vision modes.

The lane net and the detector are real onnxruntime sessions of seeded random nets exported by
``export_onnx`` (their outputs are arbitrary: these tests are about the runtime's timing rules, not
the nets' accuracy), except where a test needs a detector that finds the car: there the detector
is the ground-truth labelling of the run (autolabel's projected boxes), looked up by frame.
Frames are those of a real 20 s field-world following run (``field_follow``).
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from autolabel_helpers import FollowRun, label
from cli_helpers import error_line, twopoint
from leak_helpers import reachable_sim_objects
from yolo_helpers import micro_yolo

from twopoint.autorally import (
    AXLE_HEIGHT_M,
    TOPIC_IMAGE_COMPRESSED,
    TOPIC_IMU,
    TOPIC_WHEELS,
)
from twopoint.bags import read_messages, stamp_ns
from twopoint.camera import CameraModel, project_world_points
from twopoint.control.controllers import Controller
from twopoint.control.features import CostMapFeatureConfig
from twopoint.control.stack import build_controller
from twopoint.deploy.bundle import build_bundle
from twopoint.deploy.config import VehicleConfig
from twopoint.deploy.onnx_models import DetectorOnnx, LaneCostOnnx
from twopoint.deploy.runtime import (
    VisionRuntime,
    ground_range_m,
    lane_path,
    lane_points,
    lookahead_angle,
    to_frame,
)
from twopoint.models.common.onnx_export import export_onnx
from twopoint.models.lanecost.module import LaneCostModule
from twopoint.poses import planar_matrix
from twopoint.track import Track

DT_NS = 25_000_000


@pytest.fixture(scope="module")
def nets(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(lane net, detector) ONNX files of seeded random nets, small sizes."""
    d = tmp_path_factory.mktemp("nets")
    torch.manual_seed(0)
    lane = LaneCostModule(net={"channels": 4, "depth": 3}).eval()
    det = micro_yolo(d)
    export_onnx(lane, d / "lanecost.onnx")
    export_onnx(det, d / "detector.onnx")
    return d / "lanecost.onnx", d / "detector.onnx"


@pytest.fixture(scope="module")
def bundle(nets: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("bundle") / "car"
    return build_bundle(out, nets[0], nets[1], VehicleConfig(), CameraModel.autorally())


def _controller(veh: VehicleConfig) -> Controller:
    return build_controller(veh.controller, veh.car, veh.runtime.speed_mps)


def _messages(bag: Path) -> list:
    return list(read_messages(bag, [TOPIC_IMAGE_COMPRESSED, TOPIC_IMU, TOPIC_WHEELS]))


def _drive_over(runtime: VisionRuntime, msgs: list, frames_until_ns: int | None = None) -> list:
    """Feed the messages, ticking at 40 Hz on the bag clock; frames after ``frames_until_ns`` are
    withheld (the camera stops). The runtime's ticks (t_ns, command, last) in order."""
    ticks = []
    t = msgs[0].t_ns
    for m in msgs:
        while t <= m.t_ns:
            cmd = runtime.step(t)
            ticks.append((t, cmd, runtime.last))
            t += DT_NS
        if m.topic == TOPIC_IMAGE_COMPRESSED and frames_until_ns is not None:
            if m.t_ns > frames_until_ns:
                continue
        runtime.receive(m.topic, m.t_ns, m.msg)
    cmd = runtime.step(t)  # the last frames' command
    ticks.append((t, cmd, runtime.last))
    return ticks


# ----- geometry of the features -------------------------------------------------------------------
def test_latency_compensation_sees_what_a_fresh_frame_would() -> None:
    """A cost map drawn for the pose at exposure, carried by the car's motion to a later pose, gives
    the angles of the map drawn at that later pose (to 0.3 deg); uncompensated it does not."""
    from twopoint.autolabel.costmap import CenterlineField

    t = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    circle = Track(np.c_[8.0 * np.cos(t), 8.0 * np.sin(t)], 3.0)  # CCW, radius 8 m
    field = CenterlineField(circle)
    cfg = CostMapFeatureConfig()
    # at exposure: on the circle at angle 0, heading north, 0.3 m left of the centerline
    pose0 = (7.7, 0.0, math.pi / 2)
    # 0.3 s later at 4 m/s: 1.2 m along the lane, turned with it, 0.2 m farther right
    phi = 1.2 / 8.0
    r1 = 7.9
    pose1 = (r1 * math.cos(phi), r1 * math.sin(phi), math.pi / 2 + phi)
    m0 = field.cost(planar_matrix(*pose0))
    m1 = field.cost(planar_matrix(*pose1))
    # pose1 in pose0's frame
    dx, dy = pose1[0] - pose0[0], pose1[1] - pose0[1]
    c, s = math.cos(pose0[2]), math.sin(pose0[2])
    motion = (c * dx + s * dy, -s * dx + c * dy, phi)
    carried = to_frame(lane_path(m0, cfg), motion)
    fresh = lane_path(m1, cfg)
    for ahead in (1.0, 3.0):
        a = lookahead_angle(carried, ahead)
        b = lookahead_angle(fresh, ahead)
        stale = lookahead_angle(lane_path(m0, cfg), ahead)
        assert a.valid and b.valid
        assert abs(math.degrees(a.theta_rad - b.theta_rad)) < 0.3
        assert abs(math.degrees(stale.theta_rad - b.theta_rad)) > 3.0
    # a lane shown only up to 2 m cannot give the 3 m point
    assert not lookahead_angle(fresh[fresh[:, 0] < 2.0], 3.0).valid


def test_lane_path_follows_flat_troughs_and_ignores_other_track_in_view() -> None:
    """A net's flat-bottomed trough (6 px at 0.02) is read at its centre; a deeper trough of
    another stretch of track near the image edge is not taken for the lane."""
    cost = np.ones((128, 160), np.float32)
    for r in range(128):
        c = 70 + (127 - r) // 16  # drifting right as it goes up: 70 at the bottom, 77 at the top
        cost[r, c - 3 : c + 3] = 0.02  # flat bottom, centre c - 0.5
        cost[r, c - 6 : c - 3] = 0.5
        cost[r, c + 3 : c + 6] = 0.5
        cost[r, 8:14] = 0.0  # deeper, far left
    path = lane_path(cost, CostMapFeatureConfig())
    assert len(path) == len(range(3, 100, 3))
    for (x, y), r in zip(path, range(3, 100, 3), strict=True):
        col = 70 + r // 16 - 0.5
        assert x == pytest.approx((r + 0.5) / 15)
        assert y == pytest.approx((79.5 - col) / 15, abs=1e-6)


def test_ground_range_of_a_box_bottom() -> None:
    """The box whose bottom-centre is the image of a ground point 3.5 m ahead gives 3.5 m."""
    cam = CameraModel.autorally()
    uv, _ = project_world_points(cam, np.eye(4), np.array([[3.5, 0.2, -AXLE_HEIGHT_M]]))
    u, v = float(uv[0, 0]), float(uv[0, 1])
    assert ground_range_m((u - 30, v - 40, u + 30, v), cam) == pytest.approx(3.5, abs=1e-6)
    assert math.isnan(ground_range_m((0, 0, 10, 100), cam))  # above the horizon


# ----- the frame's decode --------------------------------------------------------------------------
def test_lane_mode_decodes_each_jpeg_at_the_lane_nets_size(
    nets: tuple[Path, Path], field_follow: FollowRun
) -> None:
    """In lane-cost mode a 640x512 JPEG is decoded at 1/4 (160x128, the lane net's input: libjpeg's
    scaled inverse DCT); the net's input then differs from the full decode's area resize by under
    half a grey level on average and 2 at the 99th percentile; ``runtime.reduced_decode=false``
    decodes whole. Following mode decodes the lane net's frame the same way, and the detector's
    box is the one it finds on the whole frame (a box found on the reduced frame would lie in
    its 160x128 pixels)."""
    from twopoint.images import decode_image
    from twopoint.models.common.onnx_runtime import prepare

    lane = LaneCostOnnx(nets[0])
    assert lane.input_hw == (128, 160)
    veh = VehicleConfig()
    rt = VisionRuntime(veh, _controller(veh), lane, CameraModel.autorally())
    assert rt.source.decode_reduce == 4
    veh_off = VehicleConfig()
    veh_off.runtime.reduced_decode = False
    off = VisionRuntime(veh_off, _controller(veh_off), lane, CameraModel.autorally())
    assert off.source.decode_reduce == 1
    frames = [m.msg for m in _messages(field_follow.bag) if m.topic == TOPIC_IMAGE_COMPRESSED]
    diffs = []
    for msg in frames[::20]:
        small = rt.source.decode(msg)
        assert small.shape == (128, 160, 3)
        full = np.ascontiguousarray(decode_image(msg)[..., ::-1])
        a, b = prepare("lanecost", small, 128, 160), prepare("lanecost", full, 128, 160)
        diffs.append(np.abs(a - b).ravel() * 255.0)
    d = np.concatenate(diffs)
    assert d.mean() < 0.5 and np.percentile(d, 99) <= 2.0 + 1e-3
    veh_f = VehicleConfig()
    veh_f.runtime.mode = "follow"
    veh_f.runtime.detector_async = False
    det = DetectorOnnx(nets[1])
    follow = VisionRuntime(veh_f, _controller(veh_f), lane, CameraModel.autorally(), det)
    src = follow.source
    assert src.decode_reduce == 4
    assert src.decode(frames[0]).shape == (128, 160, 3)
    seen = 0
    for msg in frames[::20]:  # 0.5 s apart: the detector (20 Hz, inline) runs on each
        src.receive(TOPIC_IMAGE_COMPRESSED, stamp_ns(msg.header), msg)
        want = det.best(np.ascontiguousarray(decode_image(msg)[..., ::-1]))
        if want is not None:
            seen += 1
            assert src.seen is not None and src.seen.exposure_ns == stamp_ns(msg.header)
            assert np.allclose(src.seen.box_xyxy_px, want[0]) and max(want[0][0::2]) > 160
    assert seen >= 3  # the lead car is in view: the comparison is not vacuous
    follow.close()


# ----- the watchdog and the fallback ----------------------------------------------------------------
def test_watchdog_brakes_within_one_control_period(
    nets: tuple[Path, Path], field_follow: FollowRun
) -> None:
    veh = VehicleConfig()
    rt = VisionRuntime(veh, _controller(veh), LaneCostOnnx(nets[0]), CameraModel.autorally())
    msgs = _messages(field_follow.bag)
    stop_ns = msgs[0].t_ns + 6_000_000_000  # the camera stops after 6 s; IMU, wheels go on
    ticks = _drive_over(rt, msgs, frames_until_ns=stop_ns)
    newest = max(
        stamp_ns(m.msg.header)
        for m in msgs
        if m.topic == TOPIC_IMAGE_COMPRESSED and m.t_ns <= stop_ns
    )
    rest_end = msgs[0].t_ns + int(veh.car.rest_s * 1e9) + DT_NS
    driving = [(t, c, last) for t, c, last in ticks if rest_end <= t]
    before = [(t, c) for t, c, last in driving if t <= newest + 0.2e9]
    after = [(t, c) for t, c, last in driving if t > newest + 0.2e9]
    assert before and after
    assert all(c.front_brake == 0.0 and c.throttle > 0 for t, c in before[-40:])
    first = after[0]
    assert first[0] - (newest + 0.2e9) <= DT_NS  # within one control period
    assert all(c.front_brake == 1.0 and c.throttle == 0.0 for _, c in after)


@pytest.fixture(scope="module")
def follow_labels(field_follow: FollowRun, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """autolabel's ground-truth labels of the following run (boxes and cost maps)."""
    out = tmp_path_factory.mktemp("labels") / "gt_labels"
    return label(field_follow, out, field_follow.gt, field_follow.lead_gt)


def _oracle_detector(run: FollowRun, d: Path):  # noqa: ANN202
    """Detector from the run's ground-truth labels: the box of the frame with these pixels."""
    coco = json.loads((d / "boxes.json").read_text())
    box_of = {}
    for a in coco["annotations"]:
        x, y, w, h = a["bbox"]
        box_of[a["image_id"]] = (x, y, x + w, y + h)
    by_pixels = {}
    for im in coco["images"]:
        bgr = cv2.imread(str(d / im["file_name"]))
        key = hashlib.sha1(np.ascontiguousarray(bgr[..., ::-1]).tobytes()).hexdigest()
        by_pixels[key] = box_of.get(im["id"])

    class Oracle:
        blind_after: int | None = None  # frames seen after this many: nothing found
        calls = 0

        def best(self, rgb: np.ndarray) -> tuple | None:
            self.calls += 1
            if self.blind_after is not None and self.calls > self.blind_after:
                return None
            box = by_pixels.get(hashlib.sha1(rgb.tobytes()).hexdigest())
            return None if box is None else (box, 0.9)

    return Oracle()


@pytest.mark.parametrize(
    ("feature_filter", "lead", "lane"),
    [("none", "detector", "lanecost"), ("track", "lead_track", "lane_track")],
)
def test_lost_leading_car_falls_back_to_the_lane_net(
    nets: tuple[Path, Path],
    field_follow: FollowRun,
    follow_labels: Path,
    feature_filter: str,
    lead: str,
    lane: str,
) -> None:
    """The newest box (or the lead track) steers until lead_timeout_s after the car was last
    seen, the lane (each frame's, or the lane track) after it."""
    veh = VehicleConfig()
    veh.runtime.features.filter = feature_filter
    veh.runtime.mode, veh.runtime.detector_async = "follow", False
    veh.runtime.detector_rate_hz = 0.0  # every frame: the oracle is asked once per frame
    oracle = _oracle_detector(field_follow, follow_labels)
    rt = VisionRuntime(
        veh, _controller(veh), LaneCostOnnx(nets[0]), CameraModel.autorally(), oracle
    )
    msgs = _messages(field_follow.bag)
    frames = [m for m in msgs if m.topic == TOPIC_IMAGE_COMPRESSED]
    blind_at = 400  # frames: the car is in view then (the run starts with it 3.5 m ahead)
    oracle.blind_after = blind_at
    last_seen = stamp_ns(frames[blind_at - 1].msg.header)
    ticks = _drive_over(rt, msgs)
    srcs = [(t, last.far_source) for t, _, last in ticks if last.tick.driving]
    seen_phase = [s for t, s in srcs if last_seen - 3e9 < t <= last_seen]
    assert seen_phase.count(lead) >= 0.95 * len(seen_phase)
    # within the 0.5 s timeout the last box (the track) still steers; after it the lane's far point
    hold = [s for t, s in srcs if last_seen + 0.1e9 < t <= last_seen + 0.45e9]
    lost = [s for t, s in srcs if t > last_seen + 0.55e9]
    assert hold and set(hold) == {lead}
    assert lost and set(lost) == {lane}
    rows = rt.source.done
    assert len(rows) == len(frames)
    assert all(r.box is None for r in rows if r.stamp_ns > last_seen + 0.6e9)


def test_lane_track_predicts_the_next_frame_of_a_field_run(
    field_follow: FollowRun, follow_labels: Path
) -> None:
    """Over a field-world run (its IMU and wheel speeds as the car's node receives them; its
    cost-map labels as the frames' maps) the lane track, carried by the car's dead reckoning,
    predicts each next frame's angles to within 1 deg at 1 m and 0.5 deg at 3 m (median; the
    localizer's labels and the odometry differ by about a centimetre) and refuses none of them;
    without the motion the prediction is off by several degrees in the curves."""
    from twopoint.autolabel.costmap import decode_png16
    from twopoint.deploy.tracking import FeatureFilterConfig, FeatureTracks

    cfg = CostMapFeatureConfig()
    errors: dict[bool, list] = {True: [], False: []}
    for moving in (True, False):
        tr = FeatureTracks(FeatureFilterConfig(), CameraModel.autorally(), 0.5)
        if not moving:
            tr.odom.motion = lambda a, b: (0.0, 0.0, 0.0)  # type: ignore[method-assign]
        for m in _messages(field_follow.bag):
            if m.topic != TOPIC_IMAGE_COMPRESSED:
                tr.receive(m.topic, m.t_ns, m.msg)
                continue
            ex = stamp_ns(m.msg.header)
            png = follow_labels / "costmaps" / f"{ex}.png"
            if not png.is_file():
                continue
            meas = lane_points(decode_png16(png.read_bytes()), cfg)
            if tr.lane.initialised and tr.lane_t_ns is not None:
                pred = to_frame(tr.lane.path(), tr.odom.motion(tr.lane_t_ns, ex))
                errors[moving].append(
                    [
                        lookahead_angle(pred, x).theta_rad
                        - lookahead_angle(meas.path_m, x).theta_rad
                        for x in (1.0, 3.0)
                    ]
                )
            tr.on_lane(ex, meas)
        if moving:
            assert tr.lane.gated_frames == 0 and tr.lane.resets == 0
    err = np.degrees(np.array(errors[True]))
    ok = np.isfinite(err).all(axis=1)
    assert ok.sum() > 400
    med = np.median(np.abs(err[ok]), axis=0)
    assert med[0] < 1.0 and med[1] < 0.5, med
    still = np.degrees(np.array(errors[False]))
    assert np.nanpercentile(np.abs(still), 95, axis=0).min() > 3.0


# ----- the commands ----------------------------------------------------------------------------------
def test_replay_writes_commands_and_one_row_per_frame(
    bundle: Path, field_follow: FollowRun, tmp_path: Path
) -> None:
    out = tmp_path / "replay"
    r = twopoint(
        None,
        "replay",
        f"bag={field_follow.bag}",
        f"bundle={bundle}",
        "mode=follow",
        f"out={out}",
        "progress=false",
    )
    assert r.returncode == 0, r.stderr
    msgs = _messages(field_follow.bag)
    n_frames = sum(m.topic == TOPIC_IMAGE_COMPRESSED for m in msgs)
    with (out / "replay.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == n_frames
    assert list(rows[0]) == [
        "stamp_ns",
        "theta_near_rad",
        "theta_far_rad",
        "far_source",
        "box_x0",
        "box_y0",
        "box_x1",
        "box_y1",
        "steering",
        "latency_ms",
        "theta_near_frame_rad",
        "theta_far_frame_rad",
        "theta_near_raw_rad",
        "theta_far_raw_rad",
        "theta_near_track_rad",
        "theta_far_track_rad",
        "lane_gated",
        "published_ns",
    ]
    # the bundle's default filter is the tracks: theirs are the angles that steered
    assert all(r["theta_near_rad"] == r["theta_near_track_rad"] for r in rows)
    assert all(r["theta_far_rad"] == r["theta_far_track_rad"] for r in rows)
    stamps = [int(r["stamp_ns"]) for r in rows]
    assert stamps == sorted(stamps)
    assert all(float(r["latency_ms"]) > 0 for r in rows)
    cmds = list(read_messages(out / "replay.bag", ["/tpvdcm/chassisCommand"]))
    # each frame's first-use tick is a command's stamp, after its exposure
    ticks = {stamp_ns(m.msg.header) for m in cmds}
    used = [r for r in rows if int(r["published_ns"]) >= 0]
    assert len(used) >= len(rows) - 1
    assert all(int(r["published_ns"]) in ticks for r in used)
    assert all(int(r["published_ns"]) > int(r["stamp_ns"]) for r in used)
    span_s = (msgs[-1].t_ns - msgs[0].t_ns) * 1e-9
    assert abs(len(cmds) - span_s * 40) <= 2
    # the same replay again gives the same commands (inline detector, no wall-clock in the loop)
    r2 = twopoint(
        None,
        "replay",
        f"bag={field_follow.bag}",
        f"bundle={bundle}",
        "mode=follow",
        f"out={tmp_path / 'again'}",
        "progress=false",
    )
    assert r2.returncode == 0
    again = list(read_messages(tmp_path / "again" / "replay.bag", ["/tpvdcm/chassisCommand"]))
    assert [c.msg.steering for c in again] == [c.msg.steering for c in cmds]


def test_replay_refuses_a_tampered_bundle(
    bundle: Path, field_follow: FollowRun, tmp_path: Path
) -> None:
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(bundle, bad)
    data = bytearray((bad / "lanecost.onnx").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (bad / "lanecost.onnx").write_bytes(bytes(data))
    out = tmp_path / "replay"
    r = twopoint(None, "replay", f"bag={field_follow.bag}", f"bundle={bad}", f"out={out}")
    assert "lanecost.onnx" in error_line(r, "replay")
    assert not out.exists()


def test_drive_in_lanecost_mode_runs_the_bundle(bundle: Path, tmp_path: Path) -> None:
    out = tmp_path / "drive"
    r = twopoint(
        None,
        "drive",
        "mode=lanecost",
        f"bundle={bundle}",
        "duration_s=4",
        "fail_on_contact=false",
        "write_bag=false",
        "world=ideal",
        "speed=1.5",
        f"out={out}",
        "progress=false",
    )
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["mode"] == "lanecost" and m["bundle"] == str(bundle)
    assert 4 * 40 - 10 <= m["frames"] <= 4 * 40 + 2  # the camera at 40 Hz, the first late
    assert m["latency"]["latency_ms_p50"] > 0
    with (out / "frames.csv").open() as fh:
        assert len(list(csv.DictReader(fh))) == m["frames"]
    assert (out / "trajectory.png").stat().st_size > 0


@pytest.mark.slow
def test_lane_drive_with_a_trained_tiny_net_stays_on_the_track(
    field_follow: FollowRun, follow_labels: Path, tmp_path: Path
) -> None:
    """A small lane net trained (400 real steps) on one labelled 20 s field run drives that run's
    world (paper_oval, seed 5) closed loop from its camera alone for 15 s: no boundary contact (the
    drive fails on one) and within 0.45 m of the centerline on average (measured 0.29 m). A wrong
    angle sign, camera model, cost-map row or latency carry puts the car off the track, and so
    does a net that has not learned (the same net trained on the run drives seed 1, a world it
    never saw, off the track: 20 s of data is not a corpus)."""
    data = tmp_path / "data"
    data.mkdir()
    (data / "train").symlink_to(follow_labels, target_is_directory=True)
    label(field_follow, data / "val", field_follow.gt, split="val")
    train = tmp_path / "train"
    r = twopoint(
        None,
        "train",
        "model=lanecost",
        f"data.dirs=[{data}]",
        "trainer.max_steps=400",
        "trainer.val_check_interval=400",
        "trainer.num_sanity_val_steps=0",
        "threads=1",
        "seed=0",
        f"out={train}",
        timeout=900,
    )
    assert r.returncode == 0, r.stderr
    summary = json.loads((train / "train_summary.json").read_text())
    assert summary["metrics"]["val/score"] > 0.9  # 1 - L1 over the cost map: it learned the lane
    ckpt = summary["checkpoints"].get("last") or summary["checkpoints"]["best"]
    onnx = tmp_path / "lanecost.onnx"
    r = twopoint(None, "export", "model=lanecost", f"ckpt={ckpt}", f"out={onnx}", timeout=300)
    assert r.returncode == 0, r.stderr
    car = build_bundle(tmp_path / "bundle", onnx, None, VehicleConfig(), CameraModel.autorally())
    out = tmp_path / "drive"
    r = twopoint(
        None,
        "drive",
        "mode=lanecost",
        f"bundle={car}",
        "duration_s=15",
        "write_bag=false",
        "world=field",
        "track=paper_oval",
        "seed=5",
        "speed=3.0",
        f"out={out}",
        "progress=false",
        timeout=900,
    )
    assert r.returncode == 0, r.stderr  # exit 2 had the car touched the boundary
    m = json.loads((out / "metrics.json").read_text())
    assert m["boundary_contacts"] == 0
    assert m["mean_abs_lateral_error_m"] < 0.45, m["mean_abs_lateral_error_m"]


def test_drive_vision_mode_needs_a_bundle(tmp_path: Path) -> None:
    r = twopoint(None, "drive", "mode=follow", f"out={tmp_path / 'd'}")
    assert "bundle=" in error_line(r, "drive")


# ----- what the vision runtime may know ----------------------------------------------------------
def _vision_run(nets: tuple[Path, Path], msgs: list) -> tuple[VisionRuntime, list]:
    """A follow-mode runtime (lane net and detector inline, so repeatable) over ``msgs``. The
    per-frame angles steer (``features.filter=none``; the tracks still run beside them): the
    untrained detector's box is the whole image, which the lead track rightly refuses."""
    veh = VehicleConfig()
    veh.runtime.mode, veh.runtime.detector_async = "follow", False
    veh.runtime.features.filter = "none"
    rt = VisionRuntime(
        veh,
        _controller(veh),
        LaneCostOnnx(nets[0]),
        CameraModel.autorally(),
        DetectorOnnx(nets[1], conf_thresh=0.0),  # untrained: every frame yields a box
    )
    return rt, [(t, c) for t, c, _ in _drive_over(rt, msgs)]


def test_vision_runtime_commands_do_not_depend_on_ground_truth(
    nets: tuple[Path, Path], field_follow: FollowRun
) -> None:
    """The bag's /ground_truth/state given to the runtime or withheld: the same commands, and
    nothing reachable from the runtime is an object of twopoint.sim."""
    from twopoint.autorally import TOPIC_GROUND_TRUTH

    topics = [TOPIC_IMAGE_COMPRESSED, TOPIC_IMU, TOPIC_WHEELS, TOPIC_GROUND_TRUTH]
    every = list(read_messages(field_follow.bag, topics))
    stop = every[0].t_ns + 4_000_000_000  # 4 s: past the rest, driving on the nets
    every = [m for m in every if m.t_ns <= stop]
    assert sum(m.topic == TOPIC_GROUND_TRUTH for m in every) > 100
    rt, with_gt = _vision_run(nets, every)
    _, without = _vision_run(nets, [m for m in every if m.topic != TOPIC_GROUND_TRUTH])
    assert len(with_gt) > 100 and any(c.steering != 0.0 for _, c in with_gt)
    assert with_gt == without

    sim_objects, visited = reachable_sim_objects(rt)
    assert visited > 50  # the walk reached into the runtime (source, stack, controller, nets)
    assert sim_objects == []
