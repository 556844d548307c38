"""Poses and trajectories: planar <-> SE(3) helpers, one ``Trajectory``, and its readers and writer.

Frames: ``world_T_base`` is the 4x4 pose of base_link in the world (local ENU, m); yaw is CCW from
east (rad). A planar pose puts base_link ``AXLE_HEIGHT_M`` above flat ground with no roll or pitch.
Trajectories come from TUM files (``t x y z qx qy qz qw``, evo's format), from the localizer's
``/pose_estimate`` or from the simulator's ``/ground_truth/state`` (both nav_msgs/Odometry:
pose in the world, twist in base_link).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from twopoint.atomic import write_text
from twopoint.autorally import AXLE_HEIGHT_M, TOPIC_GROUND_TRUTH, TOPIC_POSE_ESTIMATE
from twopoint.bags import read_messages, stamp_ns
from twopoint.errors import TwopointError


# ----- planar poses -------------------------------------------------------------------------------
def planar_matrix(x_m: float, y_m: float, yaw_rad: float, z_m: float = AXLE_HEIGHT_M) -> np.ndarray:
    """4x4 world_T_base of a planar pose (no roll or pitch)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    T = np.eye(4)
    T[0, 0], T[0, 1], T[1, 0], T[1, 1] = c, -s, s, c
    T[0, 3], T[1, 3], T[2, 3] = x_m, y_m, z_m
    return T


def planar_of(world_T_base: np.ndarray) -> tuple[float, float, float]:
    """(x_m, y_m, yaw_rad) of a 4x4 pose; yaw is the heading of base_link's x axis."""
    T = np.asarray(world_T_base, dtype=float)
    return float(T[0, 3]), float(T[1, 3]), math.atan2(float(T[1, 0]), float(T[0, 0]))


def yaw_of(world_T_base: np.ndarray) -> np.ndarray:
    """Heading (rad) of one (4, 4) or many (N, 4, 4) poses."""
    T = np.asarray(world_T_base, dtype=float)
    return np.arctan2(T[..., 1, 0], T[..., 0, 0])


def flatten(world_T_base: np.ndarray, z_m: float = AXLE_HEIGHT_M) -> np.ndarray:
    """The planar part of a pose: x, y and yaw kept, base_link put ``z_m`` above the ground."""
    T = np.asarray(world_T_base, dtype=float)
    if T.shape != (4, 4):
        raise TwopointError(f"world_T_base: expected a 4x4 matrix, got shape {T.shape}")
    x, y, yaw = planar_of(T)
    return planar_matrix(x, y, yaw, z_m)


def quat_from_yaw(yaw_rad: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of a rotation by ``yaw_rad`` about z."""
    half = 0.5 * yaw_rad
    return 0.0, 0.0, math.sin(half), math.cos(half)


def pose_msg_matrix(pose: Any) -> np.ndarray:
    """4x4 of a geometry_msgs/Pose (position, orientation quaternion)."""
    o, p = pose.orientation, pose.position
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([o.x, o.y, o.z, o.w]).as_matrix()
    T[:3, 3] = [p.x, p.y, p.z]
    return T


def rpy_matrix(rpy_rad: Sequence[float]) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) of ``[roll, pitch, yaw]`` (rad), tf2's fixed-axis convention."""
    r, p, y = (float(v) for v in rpy_rad)
    return Rotation.from_euler("ZYX", [y, p, r]).as_matrix()


# ----- trajectories --------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Trajectory:
    """Timed poses of base_link: ``t_ns`` (N,) strictly increasing, ``world_T_base`` (N, 4, 4),
    ``velocity_world`` (N, 3) m/s (zeros where the source has none)."""

    t_ns: np.ndarray
    world_T_base: np.ndarray
    velocity_world: np.ndarray

    @classmethod
    def from_arrays(
        cls,
        t_ns: Sequence[int] | np.ndarray,
        world_T_base: Sequence[np.ndarray] | np.ndarray,
        velocity_world: Sequence[np.ndarray] | np.ndarray | None = None,
        source: str = "trajectory",
    ) -> Trajectory:
        """Sorted by stamp; repeated stamps keep their first pose; TwopointError if empty."""
        t = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        T = np.asarray(world_T_base, dtype=float).reshape(-1, 4, 4)
        if len(t) == 0:
            raise TwopointError(f"{source}: no poses")
        if len(T) != len(t):
            raise TwopointError(f"{source}: {len(t)} stamps for {len(T)} poses")
        v = (
            np.zeros((len(t), 3))
            if velocity_world is None
            else np.asarray(velocity_world, dtype=float).reshape(-1, 3)
        )
        order = np.argsort(t, kind="stable")
        t, T, v = t[order], T[order], v[order]
        keep = np.r_[True, np.diff(t) > 0]
        return cls(t[keep], T[keep], v[keep])

    def __len__(self) -> int:
        return len(self.t_ns)

    @property
    def span_ns(self) -> tuple[int, int]:
        """First and last stamp (ns)."""
        return int(self.t_ns[0]), int(self.t_ns[-1])

    @property
    def duration_s(self) -> float:
        return (int(self.t_ns[-1]) - int(self.t_ns[0])) * 1e-9

    def covers(self, t_ns: int | np.ndarray) -> np.ndarray | bool:
        """Whether ``t_ns`` lies inside the trajectory's span (interpolation, no extrapolation)."""
        t = np.asarray(t_ns, dtype=np.int64)
        inside = (t >= self.t_ns[0]) & (t <= self.t_ns[-1])
        return bool(inside) if inside.ndim == 0 else inside

    def at(self, t_ns: int) -> np.ndarray:
        """world_T_base (4, 4) at ``t_ns``, interpolated on SE(3); refuses to extrapolate."""
        return self.at_many(np.array([t_ns], dtype=np.int64))[0]

    def at_many(self, t_ns: Sequence[int] | np.ndarray) -> np.ndarray:
        """world_T_base (M, 4, 4) at each stamp: rotation along the SO(3) geodesic between the two
        surrounding poses (slerp), translation linear. TwopointError for a stamp outside the span."""
        t = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        if len(t) and not np.all(self.covers(t)):
            bad = int(t[~np.asarray(self.covers(t))][0])
            a, b = self.span_ns
            raise TwopointError(
                f"t={bad} ns is outside the poses' span [{a}, {b}] ns; refusing to extrapolate"
            )
        n = len(self.t_ns)
        if n == 1:
            return np.repeat(self.world_T_base[:1], len(t), axis=0)
        j = np.clip(np.searchsorted(self.t_ns, t, side="right") - 1, 0, n - 2)
        t0, t1 = self.t_ns[j], self.t_ns[j + 1]
        f = ((t - t0) / (t1 - t0).astype(float))[:, None]
        A, B = self.world_T_base[j], self.world_T_base[j + 1]
        ra = Rotation.from_matrix(A[:, :3, :3])
        rel = (ra.inv() * Rotation.from_matrix(B[:, :3, :3])).as_rotvec()
        out = np.tile(np.eye(4), (len(t), 1, 1))
        out[:, :3, :3] = (ra * Rotation.from_rotvec(rel * f)).as_matrix()
        out[:, :3, 3] = A[:, :3, 3] + f * (B[:, :3, 3] - A[:, :3, 3])
        return out

    def velocity_at(self, t_ns: int) -> np.ndarray:
        """World velocity (3,) m/s at ``t_ns``, linear between samples (inside the span)."""
        if not self.covers(t_ns):
            a, b = self.span_ns
            raise TwopointError(f"t={t_ns} ns is outside the poses' span [{a}, {b}] ns")
        t = self.t_ns.astype(float)
        return np.array([np.interp(float(t_ns), t, self.velocity_world[:, i]) for i in range(3)])


# ----- readers and writer --------------------------------------------------------------------------
def read_tum(path: str | os.PathLike[str]) -> Trajectory:
    """A TUM trajectory file (``t x y z qx qy qz qw``, seconds; ``#`` comments skipped)."""
    p = Path(path)
    if not p.is_file():
        raise TwopointError(f"{p}: TUM file not found")
    rows, stamps = [], []
    try:
        text = p.read_text()
    except UnicodeDecodeError:
        raise TwopointError(f"{p}: not a TUM text file") from None
    for lineno, line in enumerate(text.splitlines(), start=1):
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
            stamps.append(_tum_stamp_ns(parts[0]))
        except ValueError:
            raise TwopointError(f"{p}:{lineno}: not a number in {line!r}") from None
    if not rows:
        raise TwopointError(f"{p}: no poses")
    a = np.array(rows)
    norms = np.linalg.norm(a[:, 4:8], axis=1)
    if not np.all(np.isfinite(a)) or np.any(norms < 1e-6):
        raise TwopointError(f"{p}: non-finite value or zero quaternion")
    T = np.tile(np.eye(4), (len(a), 1, 1))
    T[:, :3, :3] = Rotation.from_quat(a[:, 4:8]).as_matrix()
    T[:, :3, 3] = a[:, 1:4]
    return Trajectory.from_arrays(stamps, T, source=str(p))


def _tum_stamp_ns(field: str) -> int:
    """Seconds as written in a TUM file -> integer ns (no float rounding of ``s.fffffffff``)."""
    if "." in field and "e" not in field.lower():
        sec, frac = field.split(".", 1)
        return int(sec) * 1_000_000_000 + int((frac + "000000000")[:9])
    return round(float(field) * 1e9)


def write_tum(path: str | os.PathLike[str], trajectory: Trajectory) -> None:
    """TUM trajectory file (seconds with 9 decimals, position m, quaternion x y z w), atomically."""
    q = Rotation.from_matrix(trajectory.world_T_base[:, :3, :3]).as_quat()
    p = trajectory.world_T_base[:, :3, 3]
    lines = [
        f"{t // 1_000_000_000}.{t % 1_000_000_000:09d} {x:.6f} {y:.6f} {z:.6f} "
        f"{a:.9f} {b:.9f} {c:.9f} {d:.9f}"
        for t, (x, y, z), (a, b, c, d) in zip(trajectory.t_ns.tolist(), p, q, strict=True)
    ]
    write_text(path, "\n".join(lines) + "\n")


def odometry_pose(msg: Any) -> tuple[np.ndarray, np.ndarray]:
    """world_T_base (4, 4) and the world velocity (3,) m/s of a nav_msgs/Odometry (pose in the
    world, twist in the child frame)."""
    T = pose_msg_matrix(msg.pose.pose)
    lin = msg.twist.twist.linear
    return T, T[:3, :3] @ np.array([lin.x, lin.y, lin.z])


def read_odometry(path: str | os.PathLike[str], topic: str) -> Trajectory:
    """The nav_msgs/Odometry poses on ``topic`` of a bag, by header stamp; velocity in the world."""
    ts, mats, vels = [], [], []
    for m in read_messages(path, [topic]):
        T, v = odometry_pose(m.msg)
        ts.append(stamp_ns(m.msg.header))
        mats.append(T)
        vels.append(v)
    if not ts:
        raise TwopointError(f"{path}: no messages on {topic}")
    return Trajectory.from_arrays(ts, mats, vels, source=f"{path}:{topic}")


def read_ground_truth(path: str | os.PathLike[str]) -> Trajectory:
    """The simulator's ``/ground_truth/state`` of a bag (evaluation and labelling checks only)."""
    return read_odometry(path, TOPIC_GROUND_TRUTH)


def read_pose_estimate(path: str | os.PathLike[str]) -> Trajectory:
    """The localizer's ``/pose_estimate`` of a bag (``twopoint localize``'s ``<stem>.bag``)."""
    return read_odometry(path, TOPIC_POSE_ESTIMATE)


def read_trajectory(path: str | os.PathLike[str], topic: str = TOPIC_GROUND_TRUTH) -> Trajectory:
    """A TUM file, or the Odometry ``topic`` of a ``.bag``."""
    p = Path(path)
    return read_odometry(p, topic) if p.suffix == ".bag" else read_tum(p)
