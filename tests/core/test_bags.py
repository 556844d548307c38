"""Bag I/O: AutoRally types round-trip through a real ROS1 bag; writing is atomic."""

from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

from twopoint import bags
from twopoint.errors import TwopointError


def _wheels(t_ns: int, v: float):
    return bags.msg(
        bags.WHEEL_SPEEDS,
        header=bags.header(t_ns, "base_link"),
        lfSpeed=v,
        rfSpeed=v + 0.1,
        lbSpeed=v + 0.2,
        rbSpeed=v + 0.3,
    )


def test_autorally_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "w.bag"
    with bags.AtomicBagWriter(path) as w:
        for i in range(5):
            w.write("/wheelSpeeds", 1_000_000_000 + i * 14_285_714, _wheels(1_000_000_000 + i, i))
    # a plain AnyReader, without our typestore, reads the definitions stored in the bag
    with AnyReader([path]) as r:
        (conn,) = r.connections
        assert conn.msgtype == bags.WHEEL_SPEEDS
        got = [r.deserialize(raw, conn.msgtype) for conn, _, raw in r.messages()]
    assert [m.rbSpeed for m in got] == pytest.approx([0.3, 1.3, 2.3, 3.3, 4.3])
    assert bags.stamp_ns(got[2].header) == 1_000_000_002
    assert bags.bag_topics(path) == {"/wheelSpeeds": bags.WHEEL_SPEEDS}


def test_failed_write_leaves_nothing(tmp_path: Path) -> None:
    path = tmp_path / "x.bag"
    with pytest.raises(RuntimeError), bags.AtomicBagWriter(path) as w:
        w.write("/wheelSpeeds", 1, _wheels(1, 0.0))
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_existing_output_and_missing_topic(tmp_path: Path) -> None:
    path = tmp_path / "w.bag"
    with bags.AtomicBagWriter(path) as w:
        w.write("/wheelSpeeds", 1, _wheels(1, 0.0))
    with pytest.raises(TwopointError, match="exists"):
        bags.AtomicBagWriter(path)
    with pytest.raises(TwopointError, match=r"/imu/imu.*the bag has: /wheelSpeeds"):
        list(bags.read_messages(path, ["/imu/imu"]))
