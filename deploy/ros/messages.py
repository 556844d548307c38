"""The AutoRally messages the car exchanges, as rospy message classes.

From ``autorally_msgs`` when an AutoRally workspace is sourced; otherwise built at start-up with
genpy from the ``.msg`` files the repo carries (``twopoint/msg/``: the definitions of AutoRally's
``autorally_msgs``, so their md5sums are AutoRally's and the node talks to the real chassis and to
recorded bags; :data:`AUTORALLY_MD5` holds the published sums, tests/ros/test_messages.py checks
them).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import Any

from twopoint.deploy.ros.env import import_rospy

# md5sums of AutoRally's generated autorally_msgs (its genpy/gennodejs/roslisp output)
AUTORALLY_MD5 = {
    "chassisCommand": "aba3aba8fc9c485b4f2735439447f458",
    "chassisState": "cbd23a33a5ec266cc70ab1630ddbccef",
    "wheelSpeeds": "c5c4a96a4e17d91e72a2f7397af4d720",
    "runstop": "996dff250e70bc8cde0b272375a5684d",
}
NAMES = tuple(AUTORALLY_MD5)


@dataclass(frozen=True)
class AutorallyMsgs:
    """The four message classes and where they came from (``autorally_msgs`` or ``genpy``)."""

    chassisCommand: Any
    chassisState: Any
    wheelSpeeds: Any
    runstop: Any
    origin: str


def msg_text(name: str) -> str:
    """The ``.msg`` definition the repo carries for ``autorally_msgs/<name>``."""
    return resources.files("twopoint").joinpath(f"msg/{name}.msg").read_text()


@cache
def generated_msgs() -> AutorallyMsgs:
    """The classes built with genpy from the repo's ``.msg`` files (a ROS install gives genpy)."""
    import_rospy()  # puts the ROS Python folder on sys.path
    import genpy.dynamic
    from std_msgs.msg import Header

    header = "=" * 80 + "\nMSG: std_msgs/Header\n" + Header._full_text
    classes = {}
    for name in NAMES:
        full = msg_text(name).rstrip("\n") + "\n" + header
        classes[name] = genpy.dynamic.generate_dynamic(f"autorally_msgs/{name}", full)[
            f"autorally_msgs/{name}"
        ]
    return AutorallyMsgs(**classes, origin="genpy")


def autorally_msgs() -> AutorallyMsgs:
    """``autorally_msgs`` if importable (an AutoRally workspace), else :func:`generated_msgs`."""
    import_rospy()
    try:
        from autorally_msgs import msg as m  # type: ignore[import-not-found]
    except ImportError:
        return generated_msgs()
    return AutorallyMsgs(
        m.chassisCommand, m.chassisState, m.wheelSpeeds, m.runstop, "autorally_msgs"
    )
