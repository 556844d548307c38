"""The sensorimotor two-point visual driver control model (TPVDCM), kinesthetic feedback removed.

Continuous model (Sentouh et al. 2009 as used in the paper, Table I defaults)::

    T_dr(s) = G_nm(s) * G_L(s) * [ K_a * theta_far(s) + K_c (T_L s + 1)/(T_I s + 1) * theta_near(s) ]
    G_L(s)  = exp(-T_P s)             (processing delay)
    G_nm(s) = 1 / (T_N s + 1)         (neuromuscular lag)

Discrete form at the control period ``dt_s``: each input path (``K_a G_nm`` on theta_far, the
lead-lag times ``G_nm`` on theta_near) is discretised with :func:`scipy.signal.cont2discrete`
(zero-order hold by default: exact at the samples for inputs held between samples; the closed
loop uses ``foh``, the triangle hold, because its angles are samples of a continuously changing
pose, for which ZOH costs half a period of extra lag - see control/steering.py) and run as a section whose state persists across :meth:`Tpvdcm.step`
calls. The model is linear, so the delay ``T_P`` may sit at the output, where the signal is smooth
(after the lag): a ring of past samples read with linear interpolation between the samples that
surround ``k - T_P/dt`` (see :class:`FractionalDelay`).

Angles are radians, left positive; the output torque is in the model's own units (rad of visual
angle times gain) and is turned into a steering angle by :mod:`twopoint.control.steering`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy import signal

from twopoint.errors import TwopointError


@dataclass
class TpvdcmParams:
    """Table I of the paper (seconds and dimensionless gains)."""

    T_N: float = 0.12  # neuromuscular lag time constant, s
    T_P: float = 0.06  # processing delay, s
    K_a: float = 30.0  # anticipatory gain on theta_far
    K_c: float = 10.0  # compensatory gain on theta_near
    T_L: float = 2.8  # lead time constant, s
    T_I: float = 0.18  # lag time constant, s

    def validate(self) -> None:
        """Raise TwopointError naming the first bad field."""
        for name in ("T_N", "T_P", "T_L", "T_I"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise TwopointError(f"tpvdcm.{name}={v}: must be a finite time >= 0 s")
        for name in ("K_a", "K_c"):
            if not math.isfinite(getattr(self, name)):
                raise TwopointError(f"tpvdcm.{name}: must be finite")

    def continuous(self) -> tuple[signal.TransferFunction, signal.TransferFunction]:
        """Undelayed continuous transfer functions (theta_far -> T, theta_near -> T)."""
        nm = np.polymul([1.0], [self.T_N, 1.0])
        far = signal.TransferFunction([self.K_a], nm)
        near = signal.TransferFunction(
            np.polymul([self.K_c * self.T_L, self.K_c], [1.0]), np.polymul([self.T_I, 1.0], nm)
        )
        return far, near


class _Section:
    """Discrete transfer function b(z^-1)/a(z^-1) of any order, direct form II transposed state."""

    __slots__ = ("b", "a", "z", "order")

    def __init__(self, num: np.ndarray, den: np.ndarray, dt_s: float, method: str) -> None:
        num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
        den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
        if len(den) == 1:  # static gain (all time constants zero)
            b, a = num[-1:] / den[0], np.array([1.0])
        else:
            numd, dend, _ = signal.cont2discrete((num, den), dt_s, method=method)
            b = np.atleast_1d(np.squeeze(numd)) / dend[0]
            a = np.asarray(dend, dtype=float) / dend[0]
        self.order = len(a) - 1
        b = np.r_[np.zeros(self.order + 1 - len(b)), b]
        self.b = [float(v) for v in b]
        self.a = [float(v) for v in a]
        self.z = [0.0] * self.order

    def step(self, u: float) -> float:
        b, a, z = self.b, self.a, self.z
        y = b[0] * u + (z[0] if self.order else 0.0)
        for i in range(self.order - 1):
            z[i] = z[i + 1] + b[i + 1] * u - a[i + 1] * y
        if self.order:
            z[-1] = b[-1] * u - a[-1] * y
        return y

    def reset(self, u0: float = 0.0) -> None:
        """Set the state to the steady state of a constant input ``u0``."""
        y0 = sum(self.b) / sum(self.a) * u0
        # DF2T steady state: z_i = sum_{j>=i+1} (b_j u0 - a_j y0)
        acc = 0.0
        for i in range(self.order - 1, -1, -1):
            acc += self.b[i + 1] * u0 - self.a[i + 1] * y0
            self.z[i] = acc


class FractionalDelay:
    """Delay of ``delay_s`` (any non-negative real) on a sampled signal.

    The output at sample k is the input at the fractional sample k - D, D = delay_s/dt_s, read from
    a ring buffer by linear interpolation between the two samples around it. (Linear rather than
    cubic: the delayed signal has a kink where a step enters, and a cubic rings there.)
    """

    def __init__(self, delay_s: float, dt_s: float) -> None:
        d = delay_s / dt_s
        self.whole = int(math.floor(d + 1e-9))
        self.frac = min(max(0.0, d - self.whole), 1.0)
        self._buf: deque[float] = deque([0.0] * (self.whole + 2), maxlen=self.whole + 2)

    def step(self, u: float) -> float:
        """Push ``u`` (sample k) and return the input at k - delay."""
        buf = self._buf
        buf.appendleft(u)
        a = buf[self.whole]
        return a + self.frac * (buf[self.whole + 1] - a)

    def reset(self, u0: float = 0.0) -> None:
        for i in range(len(self._buf)):
            self._buf[i] = u0


class Tpvdcm:
    """Stateful discrete TPVDCM: :meth:`step` (theta_near_rad, theta_far_rad) -> driver torque."""

    def __init__(
        self, params: TpvdcmParams | None = None, dt_s: float = 1.0 / 40.0, method: str = "zoh"
    ) -> None:
        self.params = p = params or TpvdcmParams()
        p.validate()
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise TwopointError(f"dt_s={dt_s}: control period must be positive")
        if method not in ("zoh", "foh", "bilinear", "impulse", "euler", "backward_diff"):
            raise TwopointError(f"tpvdcm.discretization={method}: unknown scipy method")
        self.dt_s = dt_s
        nm = [p.T_N, 1.0]
        # each input path discretised as one section (lead-lag and lag together), so a held input
        # is exact at the samples; the delay acts on the smooth summed output
        self._far = _Section([p.K_a], nm, dt_s, method)
        self._near = _Section([p.K_c * p.T_L, p.K_c], np.polymul([p.T_I, 1.0], nm), dt_s, method)
        self._delay = FractionalDelay(p.T_P, dt_s)
        self.torque = 0.0

    def step(self, theta_near_rad: float, theta_far_rad: float) -> float:
        """Advance one control period with the angles sampled now; returns T_dr."""
        u = self._far.step(theta_far_rad) + self._near.step(theta_near_rad)
        self.torque = self._delay.step(u)
        return self.torque

    def reset(self, theta_near_rad: float = 0.0, theta_far_rad: float = 0.0) -> None:
        """Put every state at the steady state of constant inputs (zero by default)."""
        p = self.params
        self._far.reset(theta_far_rad)
        self._near.reset(theta_near_rad)
        u0 = p.K_a * theta_far_rad + p.K_c * theta_near_rad
        self._delay.reset(u0)
        self.torque = u0

    def simulate(self, theta_near_rad: np.ndarray, theta_far_rad: np.ndarray) -> np.ndarray:
        """Run the model over whole sampled sequences from the current state (a convenience)."""
        near = np.asarray(theta_near_rad, dtype=float)
        far = np.broadcast_to(np.asarray(theta_far_rad, dtype=float), near.shape)
        return np.array([self.step(float(a), float(b)) for a, b in zip(near, far, strict=True)])
