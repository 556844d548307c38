"""The AutoRally messages the repo carries have AutoRally's md5sums (so the node talks to the real
chassis and to recorded bags): through rosbags' ROS1 typestore here, through genpy with ROS."""

from __future__ import annotations

import pytest
from ros_helpers import needs_ros

from twopoint.bags import typestore
from twopoint.deploy.ros.messages import NAMES

# published by AutoRally's generated autorally_msgs (genpy / gennodejs / roslisp output)
PUBLISHED_MD5 = {
    "chassisCommand": "aba3aba8fc9c485b4f2735439447f458",
    "chassisState": "cbd23a33a5ec266cc70ab1630ddbccef",
    "wheelSpeeds": "c5c4a96a4e17d91e72a2f7397af4d720",
    "runstop": "996dff250e70bc8cde0b272375a5684d",
}


@pytest.mark.parametrize("name", NAMES)
def test_typestore_md5_is_autorallys(name: str) -> None:
    assert typestore().generate_msgdef(f"autorally_msgs/msg/{name}")[1] == PUBLISHED_MD5[name]


@needs_ros
def test_genpy_classes_have_autorallys_md5_and_round_trip() -> None:
    from twopoint.deploy.ros.messages import generated_msgs

    m = generated_msgs()
    for name in NAMES:
        cls = getattr(m, name)
        assert cls._type == f"autorally_msgs/{name}"
        assert cls._md5sum == PUBLISHED_MD5[name]
    import io

    cmd = m.chassisCommand(sender="tpvdcm", throttle=0.25, steering=-0.5, frontBrake=0.0)
    buf = io.BytesIO()
    cmd.serialize(buf)
    back = m.chassisCommand().deserialize(buf.getvalue())
    assert (back.sender, back.throttle, back.steering) == ("tpvdcm", 0.25, -0.5)
