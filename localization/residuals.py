"""How well the inputs agree with the estimate: odometry and accelerometer residuals, one warning.

Odometry: per state with a body-velocity factor, ``R^T v - v_meas`` (m/s, base_link x, y, z) at
the final estimate, raw and over the factor's sigmas. Accelerometer: per IMU factor, its velocity
residual over the interval (m/s) divided by the interval (s): the mean specific-force error the
estimate asks of the accelerometer (m/s^2), and the IMU factor's whitened residual (its 9
navigation rows: ~1 when the stated noise is right). The warning: the fused forward velocity
and the odometry's differ by more than ``DISAGREE_SIGMAS`` odometry sigmas on consecutive states
spanning more than ``DISAGREE_S``.
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np

from twopoint.localization.factors import body_velocity_error
from twopoint.localization.graph import V, X

DISAGREE_SIGMAS = 3.0
DISAGREE_S = 1.0


def _rms(x: np.ndarray) -> list[float]:
    return [round(float(v), 5) for v in np.sqrt(np.mean(np.square(x), axis=0))]


def residual_report(est: Any, values: gtsam.Values) -> tuple[dict[str, Any], list[str]]:
    """(``residuals`` for the JSON, warning lines) of the OnlineEstimator ``est`` at ``values``."""
    m = est.model
    period_s = m.period_ns * 1e-9
    recs = [r for r in est.log.states if r.wheel is not None and values.exists(X(r.k))]
    out: dict[str, Any] = {}
    warnings: list[str] = []
    if recs:
        e = np.array(
            [
                body_velocity_error(values.atPose3(X(r.k)), values.atVector(V(r.k)), r.wheel)[0]
                for r in recs
            ]
        )
        sig = m.wheel_sigmas
        finite = np.isfinite(sig)
        z = np.where(finite, e / np.where(finite, sig, 1.0), 0.0)
        out["odometry"] = {
            "states": len(recs),
            "rms_mps": _rms(e),
            "rms_sigmas": _rms(z),
            "max_forward_mps": round(float(np.max(np.abs(e[:, 0]))), 4),
            "sigmas_mps": [float(v) for v in sig],
        }
        bad = np.abs(e[:, 0]) > DISAGREE_SIGMAS * sig[0]
        t = np.array([r.t_ns for r in recs], dtype=np.int64)
        t0 = est.log.states[0].t_ns
        longest, episodes, best = 0.0, 0, (0.0, 0.0, 0.0)
        i = 0
        while i < len(bad):
            if not bad[i]:
                i += 1
                continue
            j = i
            while j + 1 < len(bad) and bad[j + 1] and t[j + 1] - t[j] <= 2 * m.period_ns:
                j += 1
            span = (t[j] - t[i]) * 1e-9 + period_s
            if span > DISAGREE_S:
                episodes += 1
                if span > longest:
                    peak = float(np.max(np.abs(e[i : j + 1, 0])))
                    longest, best = span, ((t[i] - t0) * 1e-9, (t[j] - t0) * 1e-9, peak)
            i = j + 1
        out["odometry"]["disagreement_episodes"] = episodes
        if episodes:
            warnings.append(
                f"fused velocity and odometry disagree by more than {DISAGREE_SIGMAS:g} sigma "
                f"({DISAGREE_SIGMAS * sig[0]:.3f} m/s) for more than {DISAGREE_S:g} s in {episodes} "
                f"episode(s), the longest {longest:.1f} s (t {best[0]:.1f}-{best[1]:.1f} s from the "
                f"first state, up to {best[2]:.2f} m/s): check the IMU mounting "
                "(sensors.imu.base_rpy_imu_rad), the accelerometer noise and the odometry's sigmas"
            )
    facs = [f for f in est.log.imu_factors if all(values.exists(k) for k in f.keys())]
    if facs:
        dv = np.array([np.asarray(f.unwhitenedError(values))[6:9] for f in facs]) / period_s
        wh = np.array([np.asarray(f.whitenedError(values))[:9] for f in facs])
        out["accelerometer"] = {
            "intervals": len(facs),
            "rms_mps2": _rms(dv),
            "imu_factor_whitened_rms": round(float(np.sqrt(np.mean(wh**2))), 4),
        }
    return out, warnings
