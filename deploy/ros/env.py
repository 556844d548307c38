"""Finding a ROS1 install from the project's Python.

Debian's ROS packages (``apt-get install ros-core python3-rospy ...``) put rospy, rosbag, genpy and
the standard messages under ``/usr/lib/python3/dist-packages``, for the system Python; a ROS
Noetic install puts them under ``/opt/ros/noetic/lib/python3/dist-packages``. When ``rospy`` is not
importable as it is, :func:`import_rospy` APPENDS the first of ``$TWOPOINT_ROS_PYTHONPATH`` (a
``:``-separated list) or those two folders that holds it to ``sys.path``, after the project's own
packages, so numpy, opencv and onnxruntime stay the virtual environment's (README, "On the car").
"""

from __future__ import annotations

import importlib
import os
import sys
from pathlib import Path
from types import ModuleType

from twopoint.errors import TwopointError

ROS_PYTHON_DIRS = ("/opt/ros/noetic/lib/python3/dist-packages", "/usr/lib/python3/dist-packages")
INSTALL_HINT = (
    "ROS1 is not installed: apt-get install ros-core python3-rospy python3-rosbag "
    "python3-rostopic python3-sensor-msgs python3-nav-msgs python3-genpy (Debian), or source a "
    "ROS Noetic setup.bash; set TWOPOINT_ROS_PYTHONPATH to its dist-packages if it lives elsewhere"
)


def ros_python_dirs() -> list[str]:
    """Where to look for rospy, in order (``$TWOPOINT_ROS_PYTHONPATH`` first)."""
    extra = [p for p in os.environ.get("TWOPOINT_ROS_PYTHONPATH", "").split(os.pathsep) if p]
    return [*extra, *ROS_PYTHON_DIRS]


def import_rospy() -> ModuleType:
    """``rospy``, appending a ROS install's Python folder to ``sys.path`` if needed; a
    :class:`TwopointError` naming what to install when there is none."""
    try:
        return importlib.import_module("rospy")
    except ImportError:
        pass
    for d in ros_python_dirs():
        if (Path(d) / "rospy" / "__init__.py").is_file():
            if d not in sys.path:
                sys.path.append(d)
            try:
                return importlib.import_module("rospy")
            except ImportError as exc:
                raise TwopointError(
                    f"rospy in {d} does not import ({exc}); {INSTALL_HINT}"
                ) from None
    raise TwopointError(INSTALL_HINT)


def ros_available() -> bool:
    """Whether rospy imports (after :func:`import_rospy`'s path search)."""
    try:
        import_rospy()
    except TwopointError:
        return False
    return True
