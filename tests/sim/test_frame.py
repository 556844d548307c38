"""``twopoint frame``: one camera frame of a bag as PNG, by index, time or lead visibility."""

from __future__ import annotations

import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest
from cli_helpers import twopoint

from twopoint.autorally import AXLE_HEIGHT_M as BASE_HEIGHT_M
from twopoint.autorally import TOPIC_CAMERA_INFO as CAMERA_INFO_TOPIC
from twopoint.autorally import TOPIC_GROUND_TRUTH as GROUND_TRUTH_TOPIC
from twopoint.autorally import TOPIC_IMAGE_COMPRESSED as CAMERA_TOPIC
from twopoint.autorally import TOPIC_IMAGE_RAW as RAW_CAMERA_TOPIC
from twopoint.bags import AtomicBagWriter, msg, read_messages
from twopoint.bags import header as make_header
from twopoint.camera import CameraModel
from twopoint.camera import camera_info_message as camera_info_msg
from twopoint.images import decode_image, encode_compressed, encode_raw
from twopoint.sim.lighting import Lighting
from twopoint.sim.render import CameraRenderer
from twopoint.sim.tracks import load_track

T0_NS = 1_600_000_000 * 1_000_000_000
N_FRAMES = 16
FIRST_IN_VIEW = 8  # the lead is 3 m to the left of the view before this frame, 2.5 m ahead after


def _pose(x: float, y: float, yaw: float) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    T[:3, 3] = (x, y, BASE_HEIGHT_M)
    return T


def _odom(t_ns: int, T: np.ndarray):
    yaw = np.arctan2(T[1, 0], T[0, 0])
    pose = msg(
        "geometry_msgs/msg/Pose",
        position=msg("geometry_msgs/msg/Point", x=T[0, 3], y=T[1, 3], z=T[2, 3]),
        orientation=msg(
            "geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=np.sin(yaw / 2), w=np.cos(yaw / 2)
        ),
    )
    zero3 = msg("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=0.0)
    return msg(
        "nav_msgs/msg/Odometry",
        header=make_header(t_ns, "odom"),
        child_frame_id="base_link",
        pose=msg("geometry_msgs/msg/PoseWithCovariance", pose=pose, covariance=np.zeros(36)),
        twist=msg(
            "geometry_msgs/msg/TwistWithCovariance",
            twist=msg("geometry_msgs/msg/Twist", linear=zero3, angular=zero3),
            covariance=np.zeros(36),
        ),
    )


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> Path:
    """follow.bag (JPEG frames, camera_info, ground truth), follow_lead.bag, raw.bag, nocam.bag."""
    d = tmp_path_factory.mktemp("frame")
    track = load_track("paper_oval")
    cam = CameraModel.autorally(160, 128)
    renderer = CameraRenderer(track, cam, Lighting(), seed=1, texture_ppm=20.0)
    rng = np.random.default_rng(0)
    with (
        AtomicBagWriter(d / "follow.bag") as follow,
        AtomicBagWriter(d / "follow_lead.bag") as lead_bag,
        AtomicBagWriter(d / "raw.bag") as raw,
        AtomicBagWriter(d / "nocam.bag") as nocam,
    ):
        for i in range(N_FRAMES):
            t_ns = T0_NS + i * 25_000_000
            s = 10.0 + 0.1 * i
            p, h = track.position(s), float(track.heading(s))
            ego = _pose(p[0], p[1], h)
            if i < FIRST_IN_VIEW:  # beside the ego car, out of the 76-degree view
                q = track.offset_point(s + 0.5, 3.0)
            else:
                q = track.position(s + 2.5)
            lead = _pose(q[0], q[1], float(track.heading(s + 2.5)))
            img = renderer.render(ego, [lead], rng)
            follow.write(CAMERA_TOPIC, t_ns, encode_compressed(img, t_ns, 90))
            follow.write(CAMERA_INFO_TOPIC, t_ns, camera_info_msg(cam, t_ns))
            follow.write(GROUND_TRUTH_TOPIC, t_ns, _odom(t_ns, ego))
            lead_bag.write(GROUND_TRUTH_TOPIC, t_ns, _odom(t_ns, lead))
            raw.write(RAW_CAMERA_TOPIC, t_ns, encode_raw(img, t_ns))
            nocam.write(GROUND_TRUTH_TOPIC, t_ns, _odom(t_ns, ego))
    return d


def _frame(*args: str) -> subprocess.CompletedProcess[str]:
    return twopoint(None, "frame", *args)


def _frames(bag: Path, topic: str) -> list[np.ndarray]:
    return [decode_image(m.msg) for m in read_messages(bag, [topic])]


def test_index_and_time_select_the_frame(bags: Path) -> None:
    frames = _frames(bags / "follow.bag", CAMERA_TOPIC)
    out = _frame(f"bag={bags / 'follow.bag'}", f"out={bags / 'i3.png'}", "index=3")
    assert out.returncode == 0, out.stderr
    np.testing.assert_array_equal(cv2.imread(str(bags / "i3.png")), frames[3])
    out = _frame(f"bag={bags / 'raw.bag'}", f"out={bags / 't.png'}", "t=0.2")
    assert out.returncode == 0, out.stderr
    assert "frame 8 " in out.stdout
    np.testing.assert_array_equal(
        cv2.imread(str(bags / "t.png")), _frames(bags / "raw.bag", RAW_CAMERA_TOPIC)[8]
    )


def test_lead_visible_picks_the_first_frame_with_the_car(bags: Path) -> None:
    png = bags / "lead.png"
    out = _frame(f"bag={bags / 'follow.bag'}", f"out={png}", "lead_visible=true")
    assert out.returncode == 0, out.stderr
    assert f"frame {FIRST_IN_VIEW} " in out.stdout
    img = cv2.imread(str(png)).astype(int)
    red = (img[..., 2] > img[..., 0] + 80) & (img[..., 2] > img[..., 1] + 60)
    before = _frames(bags / "follow.bag", CAMERA_TOPIC)[FIRST_IN_VIEW - 1].astype(int)
    red_before = (before[..., 2] > before[..., 0] + 80) & (before[..., 2] > before[..., 1] + 60)
    assert red.sum() > 100 and red_before.sum() < 5  # the red body is in this frame, not before


def test_errors_are_one_line_and_nonzero(bags: Path) -> None:
    out = _frame(f"bag={bags / 'nocam.bag'}", f"out={bags / 'x.png'}")
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "no camera topic" in out.stderr
    assert not (bags / "x.png").exists()
    (bags / "exists.png").write_bytes(b"keep")
    out = _frame(f"bag={bags / 'follow.bag'}", f"out={bags / 'exists.png'}")
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "exists" in out.stderr
    assert (bags / "exists.png").read_bytes() == b"keep"
    out = _frame(f"bag={bags / 'raw.bag'}", f"out={bags / 'y.png'}", "lead_visible=true")
    assert out.returncode == 2 and "lead bag not found" in out.stderr
