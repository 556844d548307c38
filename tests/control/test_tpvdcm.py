"""TPVDCM discretisation: step responses against scipy.signal.lsim, the delay, state, signs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from twopoint.control.steering import SteeringMap, steering_gain_rad
from twopoint.control.tpvdcm import FractionalDelay, Tpvdcm, TpvdcmParams
from twopoint.errors import TwopointError

DT = 1.0 / 40.0


def _continuous(
    p: TpvdcmParams, which: str, t: np.ndarray, u_fine: np.ndarray, t_fine: np.ndarray
) -> np.ndarray:
    """lsim of the undelayed path, then the delay T_P as a time shift, sampled at ``t``."""
    far, near = p.continuous()
    _, y, _ = signal.lsim(near if which == "near" else far, u_fine, t_fine)
    return np.interp(t - p.T_P, t_fine, y, left=0.0)


@pytest.mark.parametrize("which", ["near", "far"])
def test_step_response_matches_lsim_within_2_percent(which: str) -> None:
    p = TpvdcmParams()
    m = Tpvdcm(p, DT)
    n = 200
    one = np.ones(n)
    y = m.simulate(one, 0 * one) if which == "near" else m.simulate(0 * one, one)
    t = np.arange(n) * DT
    t_fine = np.linspace(0.0, t[-1], 4001)
    yc = _continuous(p, which, t, np.ones_like(t_fine), t_fine)
    err = np.abs(y - yc).max() / np.abs(yc).max()
    assert err < 0.02, f"{which}: {100 * err:.2f} % off lsim"
    # DC gains: K_c on theta_near (lead-lag DC gain 1), K_a on theta_far
    assert y[-1] == pytest.approx(p.K_c if which == "near" else p.K_a, rel=1e-6)
    if which == "near":  # the lead overshoots: K_c T_L / T_I at high frequency
        assert y.max() > 5 * p.K_c


@pytest.mark.parametrize("which", ["near", "far"])
def test_loop_discretisation_matches_lsim_on_sampled_smooth_input(which: str) -> None:
    """The drive loop runs the model with a first-order hold (its angles are samples of a smooth
    signal): on a sampled raised-cosine step it matches lsim of the continuous input within 2%,
    where the zero-order hold, exact only for held inputs, is several percent off."""
    p = TpvdcmParams()
    t = np.arange(200) * DT
    t_fine = np.linspace(0.0, t[-1], 8001)

    def u(tt: np.ndarray) -> np.ndarray:
        return 0.5 * (1.0 - np.cos(np.pi * np.clip(tt / 0.5, 0.0, 1.0)))

    yc = _continuous(p, which, t, u(t_fine), t_fine)
    errs = {}
    for method in ("foh", "zoh"):
        m = Tpvdcm(p, DT, method=method)
        us = u(t)
        y = m.simulate(us, 0 * us) if which == "near" else m.simulate(0 * us, us)
        errs[method] = np.abs(y - yc).max() / np.abs(yc).max()
    assert errs["foh"] < 0.02, errs
    assert errs["zoh"] > 1.5 * errs["foh"], errs


def test_delay_is_T_P() -> None:
    """Fit the shift that best aligns the discrete output with the UNDELAYED continuous one."""
    p = TpvdcmParams()
    m = Tpvdcm(p, DT)
    t = np.arange(400) * DT
    u = np.sin(2 * np.pi * 0.7 * t) + 0.5 * np.sin(2 * np.pi * 1.9 * t)
    y = m.simulate(0 * u, u)
    far, _ = p.continuous()
    t_fine = np.arange(0.0, t[-1], 0.0005)
    # a held (ZOH) input in continuous time: the previous sample until the next one
    u_fine = u[np.minimum((t_fine / DT + 1e-9).astype(int), len(u) - 1)]
    _, yc, _ = signal.lsim(far, u_fine, t_fine)
    shifts = np.arange(0.0, 0.15, 0.001)
    sel = t > 1.0
    errs = [np.mean((y[sel] - np.interp(t[sel] - d, t_fine, yc)) ** 2) for d in shifts]
    best = shifts[int(np.argmin(errs))]
    assert best == pytest.approx(p.T_P, abs=0.003)
    # and the delay changes things: without it the error is much larger
    assert errs[0] > 20 * min(errs)


def test_fractional_delay_interpolates() -> None:
    d = FractionalDelay(0.06, DT)  # 2.4 samples
    out = [d.step(float(k)) for k in range(10)]
    assert out[-1] == pytest.approx(9 - 2.4)
    assert out[0] == 0.0


def test_state_persists_and_resets() -> None:
    m = Tpvdcm(TpvdcmParams(), DT)
    a = m.simulate(np.full(30, 0.1), np.full(30, 0.05))
    b = m.simulate(np.full(30, 0.1), np.full(30, 0.05))  # continues from the state
    assert abs(b[0] - a[-1]) < abs(a[5] - a[-1])
    m.reset()
    c = m.simulate(np.full(30, 0.1), np.full(30, 0.05))
    np.testing.assert_allclose(a, c)  # same as a fresh model after reset
    m.reset(0.1, 0.05)  # steady state of constant inputs: output stays put
    d = m.simulate(np.full(10, 0.1), np.full(10, 0.05))
    np.testing.assert_allclose(d, 30 * 0.05 + 10 * 0.1, rtol=1e-9)


def test_far_point_to_the_left_steers_left() -> None:
    m = Tpvdcm(TpvdcmParams(), DT)
    gain = steering_gain_rad(0.57, 1.0, 3.0, 30.0, 10.0)
    sm = SteeringMap(21.0, 8.0, DT, gain)
    cmds = [sm(m.step(0.0, math.radians(5.0))) for _ in range(40)]
    assert cmds[-1] < 0.0  # AutoRally: +1 is RIGHT, so left is negative
    m2, sm2 = Tpvdcm(TpvdcmParams(), DT), SteeringMap(21.0, 8.0, DT, gain)
    assert [sm2(m2.step(math.radians(3.0), 0.0)) for _ in range(40)][-1] < 0.0  # near point too


def test_bad_parameters_are_rejected() -> None:
    with pytest.raises(TwopointError, match="T_N"):
        Tpvdcm(TpvdcmParams(T_N=-0.1))
    with pytest.raises(TwopointError, match="dt_s"):
        Tpvdcm(TpvdcmParams(), dt_s=0.0)
