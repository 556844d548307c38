"""Bad bags end as one line on stderr naming the bag, exit 2, no traceback, no output.

The bad bags are made from one real simulated bag: cut in half, empty, text, unindexed (the header
of an unclosed recording), a damaged chunk, and a ROS2 bag directory. Each is given to two readers,
``twopoint localize`` and ``twopoint frame``, through the CLI as a user would run them.
"""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
from cli_helpers import error_line, make_good_bag, twopoint
from cli_helpers import files_under as no_files

BAG_HEADER_END = 13 + 4096  # "#ROSBAG V2.0\n" + the padded bag header record


@pytest.fixture(scope="module")
def good_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real 5 s simulated bag without camera."""
    return make_good_bag(tmp_path_factory)


def _unindexed(data: bytes) -> bytes:
    """``data`` as an unclosed recording leaves it: chunks written, no index, index_pos 0."""
    at = data.index(b"index_pos=", 0, BAG_HEADER_END) + len(b"index_pos=")
    (index_pos,) = struct.unpack_from("<Q", data, at)
    out = bytearray(data[:index_pos])
    out[at : at + 8] = bytes(8)
    return bytes(out)


def _corrupt_chunk(data: bytes) -> bytes:
    """``data`` with 64 KiB in the middle of the first chunk's data overwritten."""
    (header_len,) = struct.unpack_from("<I", data, BAG_HEADER_END)
    (data_len,) = struct.unpack_from("<I", data, BAG_HEADER_END + 4 + header_len)
    start = BAG_HEADER_END + 4 + header_len + 4
    mid = start + data_len // 2
    out = bytearray(data)
    out[mid : mid + 65536] = b"\xff" * 65536
    return bytes(out)


def _ros2_bag(path: Path) -> None:
    """A tiny ROS2 bag directory (metadata.yaml + .db3) written by rosbags."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    string = "std_msgs/msg/String"
    with Writer(path, version=8) as w:
        conn = w.add_connection("/imu/imu", string, typestore=store)
        w.write(conn, 1, store.serialize_cdr(store.types[string](data="x"), string))


@pytest.fixture(scope="module")
def bad_bags(good_bag: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Bad inputs by name, all made from ``good_bag``."""
    root = tmp_path_factory.mktemp("bad")
    data = good_bag.read_bytes()
    bags = {name: root / f"{name}.bag" for name in ("truncated", "empty", "unindexed", "corrupt")}
    bags["truncated"].write_bytes(data[: len(data) // 2])
    bags["empty"].write_bytes(b"")
    bags["unindexed"].write_bytes(_unindexed(data))
    bags["corrupt"].write_bytes(_corrupt_chunk(data))
    bags["text"] = root / "x.bag"
    bags["text"].write_text("not a bag\n")
    bags["ros2"] = root / "ros2_bag"
    _ros2_bag(bags["ros2"])
    return bags


# what the one line says about each bad input, besides the bag's path
EXPECTED = {
    "truncated": "truncated or damaged bag",
    "empty": "empty file",
    "text": "not a ROS1 bag",
    "unindexed": "run `rosbag reindex",
    "corrupt": "damaged",
    "ros2": "ROS2 bags are not supported; convert with `rosbags-convert`",
}


@pytest.mark.parametrize("kind", list(EXPECTED))
def test_localize_bad_bag(kind: str, bad_bags: dict[str, Path], tmp_path: Path) -> None:
    bag = bad_bags[kind]
    out = tmp_path / "out"
    # progress off: a bar that was drawn before the damaged chunk was reached stays on stderr
    res = twopoint(tmp_path, "localize", f"bag={bag}", f"out={out}/est", "estimator.progress=false")
    line = error_line(res, "localize")
    assert str(bag) in line
    assert EXPECTED[kind] in line
    assert no_files(tmp_path) == []


@pytest.mark.parametrize("kind", list(EXPECTED))
def test_frame_bad_bag(kind: str, bad_bags: dict[str, Path], tmp_path: Path) -> None:
    bag = bad_bags[kind]
    png = tmp_path / "out" / "f.png"
    # the bags have no camera: read every IMU message as "frames" to reach the damaged chunk
    res = twopoint(tmp_path, "frame", f"bag={bag}", f"out={png}", "topic=/imu/imu", "index=999999")
    line = error_line(res, "frame")
    assert str(bag) in line
    assert EXPECTED[kind] in line
    assert no_files(tmp_path) == []


def test_good_bag_multirun(good_bag: Path, tmp_path: Path) -> None:
    """-m still sweeps: two jobs, two outputs."""
    res = twopoint(
        tmp_path,
        "localize",
        "-m",
        f"bag={good_bag}",
        "out=a,b",
        "estimator.progress=false",
    )
    assert res.returncode == 0, res.stderr
    for stem in ("a", "b"):
        assert (tmp_path / f"{stem}.tum").stat().st_size > 0
