"""Helpers of the ROS tests: whether ROS1 is here (they skip with the reason when it is not)."""

from __future__ import annotations

import shutil

import pytest

from twopoint.deploy.ros.env import INSTALL_HINT, ros_available

ROS_MISSING = not (ros_available() and shutil.which("roscore") and shutil.which("rosbag"))
SKIP_REASON = f"no ROS1 here: {INSTALL_HINT}"
needs_ros = pytest.mark.skipif(ROS_MISSING, reason=SKIP_REASON)
