"""The IMU's mounting rotation base_R_imu when the config does not give it.

Roll and pitch of the mount come from gravity: the mean specific force over a window where the
odometry says the robot is at rest (or, failing one, the first ``GRAVITY_WINDOW_S`` of data: while
driving steadily the mean is still mostly gravity) is the IMU's up axis; the smallest rotation
taking it to base_link +z levels the IMU. Gravity says nothing about the rotation about the
vertical: that yaw comes from motion, the levelled horizontal specific force against the one the
odometry implies at base_link, ``[dv/dt, v * omega_z]`` (forward acceleration and centripetal),
both averaged over 0.2 s bins: ``psi = atan2(sum h x e, sum h . e)``. Without enough motion
(horizontal acceleration below ``MIN_EXCITATION_MPS2`` RMS) the yaw is taken as 0 and the report
says so.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from twopoint.localization.config import SensorsConfig
from twopoint.localization.measurements import ImuSample, Sample, WheelSample
from twopoint.poses import rpy_matrix

GRAVITY_WINDOW_S = 1.0
REST_SPEED_MPS = 0.02  # odometry speed below this (and the gyro quiet) counts as rest
REST_GYRO_RPS = 0.05
BIN_S = 0.2
MIN_EXCITATION_MPS2 = 0.1


@dataclass(frozen=True)
class Mounting:
    """base_R_imu (3x3) and how it was found (for the JSON report)."""

    base_R_imu: np.ndarray
    source: str  # "config" | "estimated"
    gravity_window_s: tuple[float, float] | None = None  # since the first IMU sample
    at_rest: bool = False
    yaw_from: str = "config"  # "config" | "motion" | "assumed_zero"
    excitation_mps2: float = 0.0

    def report(self) -> dict[str, object]:
        r = self.base_R_imu
        rpy = [
            math.atan2(r[2, 1], r[2, 2]),
            -math.asin(float(np.clip(r[2, 0], -1.0, 1.0))),
            math.atan2(r[1, 0], r[0, 0]),
        ]
        out: dict[str, object] = {
            "source": self.source,
            "base_rpy_imu_rad": [round(v, 5) for v in rpy],
        }
        if self.source == "estimated":
            out.update(
                gravity_window_s=[round(v, 3) for v in self.gravity_window_s or (0.0, 0.0)],
                gravity_window_at_rest=self.at_rest,
                yaw_from=self.yaw_from,
                horizontal_excitation_mps2=round(self.excitation_mps2, 4),
            )
        return out


def _align_to_z(u: np.ndarray) -> np.ndarray:
    """The smallest rotation taking the unit vector ``u`` to +z (Rodrigues)."""
    u = u / np.linalg.norm(u)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(u, z)
    s, c = float(np.linalg.norm(axis)), float(u @ z)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * kx @ kx


def _smoothed(t: np.ndarray, x: np.ndarray, window_s: float = 0.1) -> np.ndarray:
    """Moving mean of ``x`` (N, ...) over ``window_s`` (s) by stamps ``t`` (ns)."""
    c = np.cumsum(np.r_[np.zeros((1,) + x.shape[1:]), x], axis=0)
    lo = np.searchsorted(t, t - window_s * 0.5e9)
    hi = np.searchsorted(t, t + window_s * 0.5e9, side="right")
    return (c[hi] - c[lo]) / np.maximum(hi - lo, 1).reshape((-1,) + (1,) * (x.ndim - 1))


def rest_window(
    imus: list[ImuSample], wheels: list[WheelSample], window_s: float = GRAVITY_WINDOW_S
) -> tuple[int, int, bool]:
    """(first, last) IMU sample indices of the first still stretch of at least ``window_s`` (all of
    it), and whether one was found (else the first ``window_s`` of data). Rest: the 0.1 s mean of the gyro below
    ``REST_GYRO_RPS`` and of the odometry speed below ``REST_SPEED_MPS``."""
    t = np.array([s.t_ns for s in imus], dtype=float)
    gyro = np.linalg.norm(_smoothed(t, np.array([s.gyro for s in imus])), axis=1)
    moving = gyro > REST_GYRO_RPS
    if wheels:
        tw = np.array([w.t_ns for w in wheels], dtype=float)
        vw = _smoothed(tw, np.array([w.speed_mps for w in wheels]))
        moving |= np.abs(np.interp(t, tw, vw)) > REST_SPEED_MPS
    n = len(t)
    i = 0
    while i < n:
        if moving[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and not moving[j + 1]:
            j += 1
        if (t[j] - t[i]) * 1e-9 >= window_s:
            return i, j, True  # the whole still stretch: the more, the better the gyro bias
        i = j + 1
    j = int(np.searchsorted(t, t[0] + window_s * 1e9, side="right")) - 1
    return 0, max(j, 1), False


def estimate_mounting(
    imus: list[ImuSample], wheels: list[WheelSample], base_p_imu_m: np.ndarray | None = None
) -> Mounting:
    """base_R_imu from gravity (roll, pitch) and motion (yaw about the vertical); see the module."""
    i, j, at_rest = rest_window(imus, wheels)
    acc = np.array([s.accel for s in imus])
    level = _align_to_z(acc[i : j + 1].mean(axis=0))
    t = np.array([s.t_ns for s in imus], dtype=np.int64)
    window = ((t[i] - t[0]) * 1e-9, (t[j] - t[0]) * 1e-9)
    psi, yaw_from, excitation = 0.0, "assumed_zero", 0.0
    if len(wheels) >= 4:
        tw = np.array([w.t_ns for w in wheels], dtype=np.int64)
        lo, hi = max(t[0], tw[0]), min(t[-1], tw[-1])
        edges = np.arange(lo, hi, int(BIN_S * 1e9))
        if len(edges) >= 4:
            gyro = np.array([s.gyro for s in imus]) @ level.T
            h = acc @ level.T
            bi = np.digitize(t, edges) - 1
            ok = (bi >= 0) & (bi < len(edges) - 1)
            nb = len(edges) - 1
            cnt = np.bincount(bi[ok], minlength=nb).astype(float)
            good = cnt > 0
            mean = lambda x: np.bincount(bi[ok], weights=x[ok], minlength=nb)[good] / cnt[good]  # noqa: E731
            hx, hy, wz = mean(h[:, 0]), mean(h[:, 1]), mean(gyro[:, 2])
            tc = 0.5 * (edges[:-1] + edges[1:])[good].astype(float)
            v = np.interp(tc, tw.astype(float), [w.speed_mps for w in wheels])
            ts = tc * 1e-9
            ex, ey = np.gradient(v, ts), v * wz
            # the IMU sits at p: + alpha x p + w x (w x p) (planar)
            p = np.zeros(3) if base_p_imu_m is None else np.asarray(base_p_imu_m, dtype=float)
            alpha = np.gradient(wz, ts)
            ex = ex - alpha * p[1] - wz * wz * p[0]
            ey = ey + alpha * p[0] - wz * wz * p[1]
            excitation = float(np.sqrt(np.mean(ex**2 + ey**2)))
            # a constant accelerometer bias drops out with the means
            hx, hy, ex, ey = hx - hx.mean(), hy - hy.mean(), ex - ex.mean(), ey - ey.mean()
            if excitation >= MIN_EXCITATION_MPS2:
                psi = math.atan2(float(np.sum(hx * ey - hy * ex)), float(np.sum(hx * ex + hy * ey)))
                yaw_from = "motion"
    c, s = math.cos(psi), math.sin(psi)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return Mounting(rz @ level, "estimated", window, at_rest, yaw_from, excitation)


def resolve_mounting(
    samples: list[Sample], sensors: SensorsConfig
) -> tuple[SensorsConfig, Mounting]:
    """The sensors with ``imu.base_rpy_imu_rad`` filled in (a copy, estimated when null) and how."""
    rpy = sensors.imu.base_rpy_imu_rad
    if rpy is not None:
        if len(rpy) != 3:
            raise ValueError("sensors.imu.base_rpy_imu_rad: needs [roll, pitch, yaw] (rad) or null")
        return sensors, Mounting(rpy_matrix(rpy), "config")
    imus = [s for s in samples if isinstance(s, ImuSample)]
    wheels = [s for s in samples if isinstance(s, WheelSample)]
    m = estimate_mounting(imus, wheels, np.asarray(sensors.imu.base_p_imu_m, dtype=float))
    out = copy.deepcopy(sensors)
    out.imu.base_rpy_imu_rad = list(m.report()["base_rpy_imu_rad"])  # type: ignore[arg-type]
    return out, Mounting(rpy_matrix(out.imu.base_rpy_imu_rad), *_rest(m))


def _rest(m: Mounting) -> tuple:
    return m.source, m.gravity_window_s, m.at_rest, m.yaw_from, m.excitation_mps2
