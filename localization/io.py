"""Localization outputs besides the TUM file (twopoint.poses): JSON reports, the /pose_estimate bag."""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from twopoint.atomic import write_text
from twopoint.autorally import TOPIC_POSE_ESTIMATE
from twopoint.bags import AtomicBagWriter, odometry


def write_json(path: str | os.PathLike[str], data: dict[str, Any]) -> None:
    write_text(path, json.dumps(data, indent=2) + "\n")


def write_pose_bag(
    path: str | os.PathLike[str],
    t_ns: np.ndarray,
    world_T_base: np.ndarray,
    velocity_world: np.ndarray,
    topic: str = TOPIC_POSE_ESTIMATE,
) -> None:
    """nav_msgs/Odometry odom -> base_link: pose in ENU, twist in base_link (as ground truth)."""
    rot = Rotation.from_matrix(world_T_base[:, :3, :3])
    q = rot.as_quat()
    # body angular rate from consecutive orientations
    omega = np.zeros((len(t_ns), 3))
    if len(t_ns) > 1:
        dt = np.diff(t_ns) * 1e-9
        rel = (rot[:-1].inv() * rot[1:]).as_rotvec()
        omega[1:] = rel / np.maximum(dt, 1e-9)[:, None]
        omega[0] = omega[1]
    v_body = np.einsum("nji,nj->ni", world_T_base[:, :3, :3], velocity_world)
    with AtomicBagWriter(path, overwrite=True) as w:
        for i, t in enumerate(t_ns.tolist()):
            odom = odometry(t, world_T_base[i, :3, 3], q[i], v_body[i], omega[i], seq=i)
            w.write(topic, t, odom)
