"""Trajectory files: TUM text (``t x y z qx qy qz qw``, evo-compatible), JSON reports, /pose_estimate."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from twopoint.atomic import write_text
from twopoint.bags import AtomicBagWriter, odometry
from twopoint.errors import TwopointError


def write_tum(path: str | os.PathLike[str], t_ns: np.ndarray, world_T_base: np.ndarray) -> None:
    """TUM trajectory: seconds, position (m), quaternion x y z w of world_T_base."""
    q = Rotation.from_matrix(world_T_base[:, :3, :3]).as_quat()
    p = world_T_base[:, :3, 3]
    lines = [
        f"{t // 1_000_000_000}.{t % 1_000_000_000:09d} {x:.6f} {y:.6f} {z:.6f} "
        f"{a:.9f} {b:.9f} {c:.9f} {d:.9f}"
        for t, (x, y, z), (a, b, c, d) in zip(t_ns.tolist(), p, q, strict=True)
    ]
    write_text(path, "\n".join(lines) + "\n")


def read_tum(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray]:
    """(t_s (N,), world_T_base (N, 4, 4)) from a TUM file; comment lines (#) skipped."""
    p = Path(path)
    if not p.is_file():
        raise TwopointError(f"{p}: TUM file not found")
    rows = []
    for lineno, line in enumerate(p.read_text().splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        if len(parts) != 8:
            raise TwopointError(
                f"{p}:{lineno}: expected 8 fields 't x y z qx qy qz qw', got {len(parts)}"
            )
        try:
            rows.append([float(v) for v in parts])
        except ValueError:
            raise TwopointError(f"{p}:{lineno}: not a number in {line!r}") from None
    if not rows:
        raise TwopointError(f"{p}: no poses")
    a = np.array(rows)
    T = np.tile(np.eye(4), (len(a), 1, 1))
    T[:, :3, :3] = Rotation.from_quat(a[:, 4:8]).as_matrix()
    T[:, :3, 3] = a[:, 1:4]
    return a[:, 0], T


def write_json(path: str | os.PathLike[str], data: dict[str, Any]) -> None:
    write_text(path, json.dumps(data, indent=2) + "\n")


def write_pose_bag(
    path: str | os.PathLike[str],
    t_ns: np.ndarray,
    world_T_base: np.ndarray,
    velocity_world: np.ndarray,
    topic: str = "/pose_estimate",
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
