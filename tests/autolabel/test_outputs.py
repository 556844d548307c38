"""The preview sheet, the MPPI costmap export, raw-image bags and bags without CameraInfo."""

from __future__ import annotations

import io
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from autolabel_helpers import FollowRun, label
from cli_helpers import error_line, twopoint

from twopoint.autorally import TOPIC_CAMERA_INFO, TOPIC_IMAGE_COMPRESSED
from twopoint.bags import COMPRESSED_IMAGE, AtomicBagWriter, open_bag
from twopoint.track import Track


def test_preview_sheet(field_follow: FollowRun, tmp_path: Path) -> None:
    run = label(
        field_follow, tmp_path / "run", poses=field_follow.gt, lead_poses=field_follow.lead_gt
    )
    out = tmp_path / "sheet.png"
    res = twopoint(
        None, "autolabel", "preview", f"dir={run}", f"out={out}", "frames=4", "columns=2"
    )
    assert res.returncode == 0, res.stderr
    img = cv2.imread(str(out))
    # 2 x 2 cells of (frame 320x256 + cost map 320x256) with a 3 px frame around each
    assert img.shape == (2 * 262, 2 * 646, 3)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    jpeg = tmp_path / "sheet.jpeg"  # wrote PNG bytes under a JPEG name
    res = twopoint(None, "autolabel", "preview", f"dir={run}", f"out={jpeg}", "frames=4")
    assert res.returncode == 0, res.stderr
    assert jpeg.read_bytes()[:2] == b"\xff\xd8" and jpeg.read_bytes()[-2:] == b"\xff\xd9"
    res = twopoint(None, "autolabel", "preview", f"dir={run}", f"out={tmp_path / 'sheet.gif'}")
    assert "a contact sheet is a .png, .jpg or .jpeg" in error_line(res, "autolabel preview")
    assert not (tmp_path / "sheet.gif").exists()


def test_export_mppi_reads_as_autorally_does(tmp_path: Path) -> None:
    a = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    csv = tmp_path / "circle.csv"
    Track(10.0 * np.column_stack([np.cos(a), np.sin(a)]), 3.0, name="circle").to_csv(csv)
    out = tmp_path / "map.npz"
    res = twopoint(None, "autolabel", "export-mppi", f"centerline={csv}", f"out={out}")
    assert res.returncode == 0, res.stderr
    d = np.load(io.BytesIO(out.read_bytes()))
    assert all(d[k].dtype == np.float32 for k in d.files)
    x0, x1 = d["xBounds"]
    y0, y1 = d["yBounds"]
    ppm = d["pixelsPerMeter"][0]
    width, height = int((x1 - x0) * ppm), int((y1 - y0) * ppm)  # as loadTrackData computes them
    for k in ("channel0", "channel1", "channel2", "channel3"):
        assert d[k].size == width * height
    cost = d["channel0"].reshape(height, width)  # row-major, rows along y

    def at(x: float, y: float) -> float:
        return float(cost[int((y - y0) * ppm), int((x - x0) * ppm)])

    assert at(0.0, 10.0) < 0.01  # on the centerline (top of the circle)
    assert at(10.0, 0.0) < 0.01
    assert at(0.0, 10.75) == pytest.approx(0.25, abs=0.02)  # half-way to the edge: (2*0.75/3)^2
    # AutoRally's maps: 1.0 at the boundary, above 1.0 outside it (the quadratic goes on)
    assert 0.9 < at(11.45, 0.0) < 1.0  # just inside the outer edge
    xc = x0 + (int((11.6 - x0) * ppm) + 0.5) / ppm  # the centre of the cell that holds x = 11.6
    assert at(11.6, 0.0) == pytest.approx((2 * (xc - 10.0) / 3) ** 2, abs=0.01)  # beyond it: ~1.17
    assert at(0.0, 0.0) == pytest.approx((2 * 10.0 / 3) ** 2, rel=0.01)  # the infield
    res = twopoint(
        None, "autolabel", "export-mppi", f"centerline={csv}", f"out={out}", "margin_m=-1"
    )
    assert "margin_m=-1.0: must be >= 0" in error_line(res, "autolabel export-mppi")


def test_raw_image_topic_is_encoded_once(sim_bag, tmp_path: Path) -> None:  # noqa: ANN001
    bag = sim_bag("solo", 4.0, 2, camera__raw=True)
    from twopoint.poses import read_ground_truth, write_tum
    from twopoint.sim.tracks import paper_oval

    gt = tmp_path / "gt.tum"
    write_tum(gt, read_ground_truth(bag))
    csv = tmp_path / "oval.csv"
    paper_oval().to_csv(csv)
    res = twopoint(
        None,
        "autolabel",
        f"bag={bag}",
        f"poses={gt}",
        f"centerline={csv}",
        f"out={tmp_path / 'run'}",
        "progress=false",
    )
    assert res.returncode == 0, res.stderr
    man = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert man["sources"]["camera_type"] == "sensor_msgs/msg/Image"
    assert man["counts"]["reencoded_frames"] == man["counts"]["labelled"] > 100
    frame = next((tmp_path / "run" / "frames").iterdir()).read_bytes()
    assert frame[:2] == b"\xff\xd8"


def test_bag_without_camera_info_needs_an_intrinsics_file(
    field_follow: FollowRun, tmp_path: Path
) -> None:
    """A copy of the first 2 s of frames without CameraInfo: refused, then labelled with a ROS
    camera calibration YAML."""
    bag = tmp_path / "no_info.bag"
    with open_bag(field_follow.bag) as reader, AtomicBagWriter(bag) as w:
        w.add_topic(TOPIC_IMAGE_COMPRESSED, COMPRESSED_IMAGE)
        conns = [c for c in reader.connections if c.topic == TOPIC_IMAGE_COMPRESSED]
        t_first = None
        for c, t, raw in reader.messages(connections=conns):
            t_first = t if t_first is None else t_first
            if t - t_first > 2e9:
                break
            w.write(TOPIC_IMAGE_COMPRESSED, t, reader.deserialize(raw, c.msgtype))
    args = [
        f"bag={bag}",
        f"poses={field_follow.gt}",
        f"centerline={field_follow.centerline}",
        "progress=false",
    ]
    res = twopoint(None, "autolabel", *args, f"out={tmp_path / 'a'}")
    line = error_line(res, "autolabel")
    assert f"no CameraInfo on {TOPIC_CAMERA_INFO}" in line and "intrinsics=" in line
    calib = tmp_path / "left.yaml"
    calib.write_text(
        "image_width: 640\nimage_height: 512\ncamera_name: left_camera\n"
        "camera_matrix: {rows: 3, cols: 3, data: [408.75, 0, 310.9, 0, 410.55, 266.55, 0, 0, 1]}\n"
        "distortion_coefficients: {rows: 1, cols: 5, data: [0, 0, 0, 0, 0]}\n"
    )
    res = twopoint(None, "autolabel", *args, f"intrinsics={calib}", f"out={tmp_path / 'b'}")
    assert res.returncode == 0, res.stderr
    man = json.loads((tmp_path / "b" / "manifest.json").read_text())
    assert (
        man["calibration"]["intrinsics"] == str(calib) and man["calibration"]["K"][0][0] == 408.75
    )
