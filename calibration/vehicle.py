"""Vehicle calibration from a human-driven run: steering offset, gain, understeer, delay, servo lag.

Car side: everything here comes from what a real AutoRally bag holds — the commands the car sent
(``/<sender>/chassisCommand``, else ``/chassisState``'s steering), the IMU (``/imu/imu``) and the
wheel speeds (``/wheelSpeeds``). Never the ground truth or a simulator object.

Frames and signs: base_link is x forward, y left, z up; yaw rate positive counter-clockwise
(a left turn). The AutoRally steering command ``u`` in [-1, 1] turns right for ``u > 0``; the
front-wheel angle (left positive) is modelled as::

    delta = G * (-u * max_steer) + delta_0        (rad)

with the steering gain ``G`` (1 for a car whose linkage gives the nominal ``max_steer`` at full
lock) and the steering offset ``delta_0`` (the wheel angle at command 0, left positive).

Steady state (linear single-track model, constant speed ``v`` and wheel angle)::

    r = v * delta / (L + K_us * v^2)

with the wheelbase ``L`` (m, the car-side config's) and the understeer gradient ``K_us``
(rad per m/s^2 of lateral acceleration; ``K_us = (1/g) (1/c_f - 1/c_r)`` with ``c`` the cornering
stiffness per unit axle load). On a side slope the tyres push ``v r - g_y`` (gravity across the
car, from the accelerometer's lateral specific force), so ``delta`` becomes ``delta + K_us g_y``.
A nuisance term ``K_3 a_y^2 v^2`` in the denominator absorbs the
tyres' saturation at larger lateral acceleration ``a_y = v r``, so that ``K_us`` stays the linear
(small-slip) gradient. Dynamics: the command acts ``actuation_delay_s`` after it was sent and the
wheel follows it through a first-order servo lag ``servo_tau_s``; the chassis adds its own yaw lag
(the linear single-track model's, from the car-side config with the fitted understeer).

Not fitted: the servo's deadband and the linkage's backlash (sub-degree hysteresis that the steady
segments average over; they bias neither the offset nor the gain to first order when turns of both
signs or both approach directions occur, and cannot be told from the yaw rate of a smooth human
drive), the servo's rate limit (rarely reached by a human's smooth steering).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.ndimage import uniform_filter1d
from scipy.optimize import least_squares
from scipy.signal import lfilter

from twopoint import autorally as ar
from twopoint.bags import bag_topics, read_messages, stamp_ns
from twopoint.control.steering import yaw_response
from twopoint.control.vehicle_model import VehicleModelConfig
from twopoint.errors import TwopointError

COMMAND_SUFFIX = "/chassisCommand"


# ----- settings -----------------------------------------------------------------------------------
@dataclass
class SteadySegmentConfig:
    """What counts as a steady turn (s, m/s, command units)."""

    min_duration_s: float = 0.5  # steady for at least this long
    settle_s: float = 0.1  # dropped at a segment's start (the command is already moved by the lag)
    window_s: float = 0.5  # the moving window the steadiness is judged over
    max_steer_range: float = 0.1  # command span within the window (0.1 = 2.1 deg of wheel)
    max_speed_range_mps: float = 0.4  # speed span within the window
    min_speed_mps: float = 1.0  # slower: wheel speeds too coarse, the car barely yaws
    max_segment_s: float = 2.0  # longer steady stretches are split (each piece one point)


@dataclass
class DelayFitConfig:
    """The grid of the actuation-delay / servo-lag fit (s)."""

    delay_min_s: float = 0.0
    delay_max_s: float = 0.15
    delay_step_s: float = 0.002
    tau_min_s: float = 0.01
    tau_max_s: float = 0.12
    tau_step_s: float = 0.004
    min_speed_mps: float = 1.5  # samples slower than this are left out of the dynamic fit
    highpass_s: float = 2.0  # the residual's slow part (the steady fit's error) is removed first


@dataclass
class VehicleCalibrationConfig:
    """Settings of :func:`calibrate_vehicle`."""

    steady: SteadySegmentConfig = field(default_factory=SteadySegmentConfig)
    delay: DelayFitConfig = field(default_factory=DelayFitConfig)
    grid_hz: float = 200.0  # the common time grid of the fits
    gravity_lowpass_s: float = 1.0  # the IMU's up direction is averaged over this long
    min_segments: int = 8  # fewer steady segments: refused
    min_speed_span_mps2: float = 4.0  # v^2 span of the segments below this: K_us not identifiable
    min_steer_span: float = 0.08  # command span of the segments below this: G vs offset ambiguous
    # the steering's hysteresis, measured on the bench and not fitted (a smooth drive's yaw rate
    # cannot tell it): the servo ignores command changes below the deadband, the linkage has play;
    # both are modelled on the commands before the servo (0 = a car without them)
    deadband_deg: float = 0.2  # wheel angle: a hobby servo's ~2 us of its 1-2 ms pulse
    backlash_deg: float = 0.3  # wheel angle: the play of the steering linkage


# ----- the log --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DriveLog:
    """What the calibration reads from a bag, on the bag's own clock (s from its first IMU sample).

    ``t_cmd_s``/``u_cmd``: the steering commands as sent (+1 right), held until the next one;
    ``t_s``: the IMU's sample times; ``yaw_rate_rps``: the angular rate about the vertical (gravity
    aligned, CCW positive); ``speed_mps``: the mean of the four wheel speeds at those times;
    ``lateral_force_mps2``: the accelerometer's body-y specific force (m/s^2, left positive), what
    the tyres push sideways per unit mass (on a side slope it differs from ``v r``).
    """

    source: str  # the topic the commands came from
    t_cmd_s: np.ndarray
    u_cmd: np.ndarray
    t_s: np.ndarray
    yaw_rate_rps: np.ndarray
    speed_mps: np.ndarray
    lateral_force_mps2: np.ndarray | None = None


def command_topic_of(topics: dict[str, str], bag: str | Path) -> str:
    """The bag's command topic: the one ``/<sender>/chassisCommand``, else ``/chassisState``."""
    cmds = sorted(t for t in topics if t.endswith(COMMAND_SUFFIX))
    if len(cmds) == 1:
        return cmds[0]
    if len(cmds) > 1:
        raise TwopointError(
            f"{bag}: several command topics ({', '.join(cmds)}); slice the bag to one sender"
        )
    if ar.TOPIC_CHASSIS_STATE in topics:
        return ar.TOPIC_CHASSIS_STATE
    raise TwopointError(
        f"{bag}: no steering commands (no /<sender>/chassisCommand and no {ar.TOPIC_CHASSIS_STATE})"
    )


def vertical_rate(
    t_s: np.ndarray,
    gyro: np.ndarray,
    accel: np.ndarray,
    speed_mps: np.ndarray,
    lowpass_s: float,
) -> np.ndarray:
    """Angular rate about the vertical (rad/s) from the IMU's body rates ``gyro`` (n, 3) and
    specific forces ``accel`` (n, 3, m/s^2), both in the IMU frame (base_link axes).

    The up direction in the body is the specific force less the body's own acceleration
    (``dv/dt`` along x, the centripetal ``v r`` along y), averaged over ``lowpass_s``: the IMU's
    tilt on uneven ground and the body's roll in turns then do not leak into the yaw rate.
    """
    dt = float(np.median(np.diff(t_s))) if len(t_s) > 1 else 0.005
    n = max(1, round(lowpass_s / dt))
    own = np.zeros_like(accel)
    own[:, 0] = np.gradient(speed_mps, t_s) if len(t_s) > 1 else 0.0
    own[:, 1] = speed_mps * gyro[:, 2]
    up = uniform_filter1d(accel - own, size=n, axis=0, mode="nearest")
    norm = np.linalg.norm(up, axis=1, keepdims=True)
    up = np.where(norm > 1.0, up / np.maximum(norm, 1e-9), np.array([0.0, 0.0, 1.0]))
    return np.einsum("ij,ij->i", gyro, up)


def read_drive_log(bag: str | Path, lowpass_s: float = 1.0) -> DriveLog:
    """The commands, the vertical yaw rate and the speed of a bag (see :class:`DriveLog`)."""
    topics = bag_topics(bag)
    src = command_topic_of(topics, bag)
    for need in (ar.TOPIC_IMU, ar.TOPIC_WHEELS):
        if need not in topics:
            raise TwopointError(f"{bag}: missing topic {need}; the calibration needs it")
    tc: list[int] = []
    uc: list[float] = []
    ti: list[int] = []
    gyro: list[tuple[float, float, float]] = []
    acc: list[tuple[float, float, float]] = []
    tw: list[int] = []
    ws: list[float] = []
    for m in read_messages(bag, [src, ar.TOPIC_IMU, ar.TOPIC_WHEELS]):
        x = m.msg
        if m.topic == src:
            # the header stamp is when the command was sent (chassisState: when it was applied)
            tc.append(stamp_ns(x.header) or m.t_ns)
            uc.append(float(x.steering))
        elif m.topic == ar.TOPIC_IMU:
            ti.append(stamp_ns(x.header) or m.t_ns)
            w, a = x.angular_velocity, x.linear_acceleration
            gyro.append((w.x, w.y, w.z))
            acc.append((a.x, a.y, a.z))
        else:
            tw.append(stamp_ns(x.header) or m.t_ns)
            ws.append(0.25 * (x.lfSpeed + x.rfSpeed + x.lbSpeed + x.rbSpeed))
    for name, seq in ((src, tc), (ar.TOPIC_IMU, ti), (ar.TOPIC_WHEELS, tw)):
        if len(seq) < 10:
            raise TwopointError(f"{bag}: {name}: {len(seq)} messages, too few to calibrate")
    t0 = ti[0]
    t_imu = (np.asarray(ti) - t0) * 1e-9
    order = np.argsort(t_imu, kind="stable")
    t_imu = t_imu[order]
    g = np.asarray(gyro)[order]
    a = np.asarray(acc)[order]
    t_w = (np.asarray(tw) - t0) * 1e-9
    ow = np.argsort(t_w, kind="stable")
    speed = np.interp(t_imu, t_w[ow], np.asarray(ws)[ow])
    t_c = (np.asarray(tc) - t0) * 1e-9
    oc = np.argsort(t_c, kind="stable")
    u = np.clip(np.asarray(uc)[oc], -1.0, 1.0)
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(g)) and np.all(np.isfinite(speed))):
        raise TwopointError(f"{bag}: non-finite steering, gyro or wheel speed values")
    r = vertical_rate(t_imu, g, a, speed, lowpass_s)
    return DriveLog(src, t_c[oc], u, t_imu, r, speed, a[:, 1].copy())


# ----- steady segments ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Grid:
    """The log on a uniform time grid: command held (zero-order), yaw rate and speed interpolated."""

    t_s: np.ndarray
    u_cmd: np.ndarray
    yaw_rate_rps: np.ndarray
    speed_mps: np.ndarray

    @property
    def dt_s(self) -> float:
        return float(self.t_s[1] - self.t_s[0])


def held(
    t_cmd_s: np.ndarray, u_cmd: np.ndarray, t_s: np.ndarray, delay_s: float = 0.0
) -> np.ndarray:
    """The command acting at the times ``t_s`` when each acts ``delay_s`` after it was sent (the
    previous one holds until then; before the first, the first)."""
    i = np.searchsorted(t_cmd_s + delay_s, t_s, side="right") - 1
    return u_cmd[np.clip(i, 0, len(u_cmd) - 1)]


def to_grid(log: DriveLog, rate_hz: float) -> Grid:
    """``log`` on a uniform grid over the span where commands, IMU and wheel speeds all exist."""
    t0 = max(log.t_s[0], log.t_cmd_s[0])
    t1 = min(log.t_s[-1], log.t_cmd_s[-1] + 0.2)
    if t1 - t0 < 2.0:
        raise TwopointError(f"{log.source}: the commands and the IMU overlap for {t1 - t0:.1f} s")
    t = np.arange(t0, t1, 1.0 / rate_hz)
    r = np.interp(t, log.t_s, log.yaw_rate_rps)
    v = np.interp(t, log.t_s, log.speed_mps)
    return Grid(t, held(log.t_cmd_s, log.u_cmd, t), r, v)


@dataclass(frozen=True)
class Segment:
    """One steady stretch: grid indices [i0, i1) and its means (command, speed, yaw rate)."""

    i0: int
    i1: int
    u_cmd: float  # mean command (+1 right)
    speed_mps: float
    yaw_rate_rps: float
    yaw_rate_sem_rps: float  # standard error of the mean yaw rate (its noise over the segment)


def _window_span(x: np.ndarray, n: int) -> np.ndarray:
    """max - min of ``x`` over the window of ``n`` samples starting at each index (nan past the end)."""
    from numpy.lib.stride_tricks import sliding_window_view

    out = np.full(len(x), np.nan)
    if len(x) >= n:
        w = sliding_window_view(x, n)
        out[: len(w)] = w.max(axis=1) - w.min(axis=1)
    return out


def steady_segments(grid: Grid, cfg: SteadySegmentConfig) -> list[Segment]:
    """Stretches of near-constant command and speed lasting ``min_duration_s`` or more.

    A grid sample is steady when the ``window_s`` window starting at it keeps the command within
    ``max_steer_range`` and the speed within ``max_speed_range_mps``, above ``min_speed_mps``; runs
    of steady windows are merged, their first ``settle_s`` dropped (the wheel and the yaw rate
    still settle there), and split into pieces of at most ``max_segment_s``.
    """
    dt = grid.dt_s
    n = max(2, round(cfg.window_s / dt))
    ok = (_window_span(grid.u_cmd, n) <= cfg.max_steer_range) & (
        _window_span(grid.speed_mps, n) <= cfg.max_speed_range_mps
    )
    slow = uniform_filter1d(grid.speed_mps, n, mode="nearest") < cfg.min_speed_mps
    ok &= ~np.roll(slow, -(n // 2))
    segs: list[Segment] = []
    i = 0
    N = len(ok)
    settle = round(cfg.settle_s / dt)
    min_len = round(cfg.min_duration_s / dt)
    piece = max(min_len, round(cfg.max_segment_s / dt))
    while i < N:
        if not ok[i]:
            i += 1
            continue
        j = i
        while j < N and ok[j]:
            j += 1
        a, b = i + settle, j + n - 1  # window starting at j-1 ends at j-1+n
        b = min(b, N)
        if b - a >= min_len:
            cuts = list(range(a, b, piece))
            for k, c0 in enumerate(cuts):
                c1 = cuts[k + 1] if k + 1 < len(cuts) else b
                if c1 - c0 < min_len:
                    if segs and k > 0:  # a short tail joins the piece before it
                        prev = segs.pop()
                        c0 = prev.i0
                    else:
                        continue
                segs.append(_segment(grid, c0, c1))
        i = j
    return segs


def _segment(grid: Grid, i0: int, i1: int) -> Segment:
    r = grid.yaw_rate_rps[i0:i1]
    # the yaw rate's samples are correlated (vibration is white, the rest is slow): a conservative
    # error of the mean from the scatter of 0.1 s block means
    k = max(1, round(0.1 / grid.dt_s))
    blocks = r[: (len(r) // k) * k].reshape(-1, k).mean(axis=1)
    sem = float(np.std(blocks, ddof=1) / math.sqrt(len(blocks))) if len(blocks) > 1 else 0.0
    return Segment(
        i0,
        i1,
        float(np.mean(grid.u_cmd[i0:i1])),
        float(np.mean(grid.speed_mps[i0:i1])),
        float(np.mean(r)),
        sem,
    )


# ----- the models ---------------------------------------------------------------------------------
def nominal_wheel_rad(u_cmd: np.ndarray | float, max_steer_deg: float) -> np.ndarray:
    """The nominal front-wheel angle of a command: ``-u * max_steer`` (rad, left positive)."""
    return -np.asarray(u_cmd, dtype=float) * math.radians(max_steer_deg)


def steering_mechanics(
    u_cmd: np.ndarray, deadband_deg: float, backlash_deg: float, max_steer_deg: float
) -> np.ndarray:
    """Where the linkage puts the wheels, in command units, for each command as it arrives: the
    servo moves to a command only if it differs from its position by more than the deadband, the
    wheels follow the servo once the linkage's play (``backlash_deg`` wide) is taken up. Angles
    are wheel angles (deg); 0 and 0 give the commands back."""
    u = np.clip(np.asarray(u_cmd, dtype=float), -1.0, 1.0)
    if deadband_deg <= 0.0 and backlash_deg <= 0.0:
        return u
    band = deadband_deg / max_steer_deg
    half = 0.5 * backlash_deg / max_steer_deg
    out = np.empty_like(u)
    servo = wheels = 0.0
    for i, x in enumerate(u.tolist()):
        if abs(x - servo) > band:
            servo = x
        if servo - wheels > half:
            wheels = servo - half
        elif wheels - servo > half:
            wheels = servo + half
        out[i] = wheels
    return out


def steady_yaw_rate(
    wheel_nominal_rad: np.ndarray,
    speed_mps: np.ndarray,
    gain: float,
    offset_rad: float,
    k_us: float,
    wheelbase_m: float,
    k3: float = 0.0,
    lateral_accel_mps2: np.ndarray | float = 0.0,
) -> np.ndarray:
    """``r = v (G delta_nom + delta_0) / (L + (K_us + K_3 a_y^2) v^2)`` (rad/s): the steady
    single-track yaw rate, with the tyres' saturation at the lateral acceleration ``a_y`` (m/s^2)
    as the nuisance ``K_3`` (rad s^4/m^3; 0: the linear model)."""
    v = np.asarray(speed_mps, dtype=float)
    k = k_us + k3 * np.asarray(lateral_accel_mps2, dtype=float) ** 2
    return v * (gain * wheel_nominal_rad + offset_rad) / (wheelbase_m + k * v * v)


def servo_wheel(
    t_cmd_s: np.ndarray,
    wheel_cmd_rad: np.ndarray,
    t_s: np.ndarray,
    delay_s: float,
    tau_s: float,
    fine: int = 5,
) -> np.ndarray:
    """The wheel angle (rad) at the uniform times ``t_s`` when each commanded angle acts
    ``delay_s`` after it was sent and the servo follows as a first-order lag ``tau_s`` (started at
    rest at the first command); integrated ``fine`` times finer than ``t_s``'s step."""
    dt = float(t_s[1] - t_s[0]) / fine
    tf = t_s[0] + np.arange(len(t_s) * fine) * dt
    acting = held(t_cmd_s, wheel_cmd_rad, tf, delay_s)
    a = math.exp(-dt / max(tau_s, 1e-6))
    w = lfilter([1.0 - a], [1.0, -a], acting, zi=[acting[0] * a])[0]
    return w[::fine]


def yaw_filter(
    vehicle: VehicleModelConfig, speed_mps: float, dt_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """The chassis's yaw response to the wheel angle at ``speed_mps``, normalised to unit steady
    gain, as a discrete filter (b, a) of step ``dt_s`` (bilinear): applied to the steady yaw rate
    ``r_ss(t)`` it gives the yaw rate with the chassis's own lag (linear single-track model)."""
    from scipy.signal import cont2discrete

    from twopoint.control.steering import single_track_ab

    A, B = single_track_ab(vehicle, max(speed_mps, 0.5))
    # r / delta = (B1 s + A10 B0 - A00 B1) / (s^2 - tr(A) s + det(A)), scaled to unit steady gain
    num = np.array([B[1], A[1, 0] * B[0] - A[0, 0] * B[1]])
    den = np.array([1.0, -np.trace(A), np.linalg.det(A)])
    num = num * den[-1] / num[-1]
    b, a, _ = cont2discrete((num, den), dt_s, method="bilinear")
    return np.asarray(b).ravel(), np.asarray(a).ravel()


def through(ba: tuple[np.ndarray, np.ndarray], x: np.ndarray) -> np.ndarray:
    """``x`` through the filter ``ba``, started in its steady state at ``x[0]``."""
    from scipy.signal import lfilter_zi

    b, a = ba
    return lfilter(b, a, x, zi=lfilter_zi(b, a) * x[0])[0]


def rear_stiffness_for(k_us: float, front_per_load: float) -> float:
    """The rear cornering stiffness per unit load (1/rad) that gives the understeer gradient
    ``k_us`` (rad/(m/s^2)) with the front one fixed: ``K_us = (1/g)(1/c_f - 1/c_r)``."""
    inv = 1.0 / front_per_load - ar.GRAVITY_MPS2 * k_us
    if inv <= 1e-6:
        raise TwopointError(
            f"understeer gradient {k_us:.5f} rad/(m/s^2): no positive rear stiffness gives it "
            f"with the front at {front_per_load:.3f} /rad"
        )
    return 1.0 / inv


def understeer_of(vehicle: VehicleModelConfig) -> float:
    """``K_us = (1/g)(1/c_f - 1/c_r)`` of a config (rad per m/s^2)."""
    return (
        1.0 / vehicle.cornering_stiffness_front_per_load
        - 1.0 / vehicle.cornering_stiffness_rear_per_load
    ) / ar.GRAVITY_MPS2


# ----- the fits -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class SteadyFit:
    """The steady-state relation's parameters with their standard errors (1 sigma)."""

    gain: float
    offset_rad: float
    k_us: float  # rad per m/s^2
    gain_se: float
    offset_se_rad: float
    k_us_se: float
    residual_rms_rps: float
    samples: int  # points fitted (segments, or grid samples)
    k3: float = 0.0  # the saturation nuisance (rad s^4/m^3), 0 where not fitted


@dataclass(frozen=True)
class DelayFit:
    """The delay / servo-lag grid and its least-squares cost (sum of squares, rad^2/s^2)."""

    delay_s: float
    tau_s: float
    delays_s: np.ndarray
    taus_s: np.ndarray
    cost: np.ndarray  # (len(delays), len(taus))
    residual_rms_rps: float

    def delay_curve(self) -> np.ndarray:
        """The cost at each delay, minimised over the servo lag."""
        return np.asarray(self.cost.min(axis=1))


@dataclass(frozen=True)
class VehicleCalibration:
    """Everything :func:`calibrate_vehicle` found; ``vehicle`` is the calibrated car-side model."""

    vehicle: VehicleModelConfig
    segments: list[Segment]
    segment_fit: SteadyFit  # the steady segments alone
    steady: SteadyFit  # all quasi-steady samples with the fitted dynamics: the result
    dynamics: DelayFit
    source: str
    duration_s: float
    speed_span_mps: tuple[float, float]


def _covariance(jac: np.ndarray, res: np.ndarray, n_params: int) -> np.ndarray:
    """Parameter covariance of a least-squares fit, the residual variance inflated by the
    residuals' integrated autocorrelation time (neighbouring samples are not independent)."""
    n = len(res)
    s2 = float(res @ res) / max(n - n_params, 1)
    x = res - res.mean()
    ac = np.correlate(x, x, mode="full")[n - 1 :] / max(float(x @ x), 1e-300)
    neg = np.nonzero(ac <= 0.0)[0]
    cut = int(neg[0]) if len(neg) else len(ac)
    inflate = max(1.0, 1.0 + 2.0 * float(ac[1:cut].sum()))
    try:
        return np.linalg.inv(jac.T @ jac) * s2 * inflate
    except np.linalg.LinAlgError:
        return np.full((n_params, n_params), np.inf)


def fit_segments(
    segments: list[Segment], vehicle: VehicleModelConfig, p0: tuple[float, float, float]
) -> SteadyFit:
    """``r = v (G delta_nom + delta_0) / (L + K_us v^2)`` through the segments' means, each weighted
    equally (least squares in yaw rate); standard errors from the Jacobian and the scatter."""
    u = np.array([s.u_cmd for s in segments])
    v = np.array([s.speed_mps for s in segments])
    r = np.array([s.yaw_rate_rps for s in segments])
    wn = nominal_wheel_rad(u, vehicle.max_steer_deg)
    L = vehicle.wheelbase_m

    def f(p: np.ndarray) -> np.ndarray:
        return steady_yaw_rate(wn, v, p[0], p[1], p[2], L) - r

    res = least_squares(f, np.asarray(p0, float), x_scale=[0.1, 0.01, 0.001])
    n = len(r)
    s2 = float(res.fun @ res.fun) / max(n - 3, 1)
    try:
        se = np.sqrt(np.diag(np.linalg.inv(res.jac.T @ res.jac) * s2))
    except np.linalg.LinAlgError:
        se = np.full(3, np.inf)
    return SteadyFit(*map(float, res.x), *map(float, se), float(np.sqrt(np.mean(res.fun**2))), n)


class _Problem:
    """The grid, the fit mask and the car-side model the quasi-steady and delay fits share."""

    def __init__(
        self,
        log: DriveLog,
        grid: Grid,
        mask: np.ndarray,
        vehicle: VehicleModelConfig,
        lowpass_s: float,
        deadband_deg: float = 0.0,
        backlash_deg: float = 0.0,
        use_grade: bool = True,
    ) -> None:
        self.log, self.grid, self.mask, self.vehicle = log, grid, mask, vehicle
        self.L = vehicle.wheelbase_m
        self.wheel_cmd = nominal_wheel_rad(
            steering_mechanics(log.u_cmd, deadband_deg, backlash_deg, vehicle.max_steer_deg),
            vehicle.max_steer_deg,
        )
        self.v = grid.speed_mps
        self.r = grid.yaw_rate_rps
        self.v_mean = float(np.mean(self.v[mask]))
        self.lp = max(1, round(lowpass_s / grid.dt_s))
        self.ay = self.v * self.smooth(self.r)  # measured lateral acceleration (m/s^2), smoothed
        # gravity's pull across the car on a side slope (m/s^2): v r less the tyres' specific force;
        # the tyres (and the understeer) answer to v r - grade, the yaw rate to delta + K_us grade
        self.grade = np.zeros_like(self.v)
        if use_grade and log.lateral_force_mps2 is not None:
            fy = np.interp(grid.t_s, log.t_s, log.lateral_force_mps2)
            self.grade = uniform_filter1d(self.v * self.r - fy, self.lp, mode="nearest")

    def chassis(self, k_us: float) -> tuple[np.ndarray, np.ndarray]:
        veh = self.vehicle
        rear = rear_stiffness_for(k_us, veh.cornering_stiffness_front_per_load)
        return yaw_filter(
            replace(veh, cornering_stiffness_rear_per_load=rear), self.v_mean, self.grid.dt_s
        )

    def wheel(self, delay_s: float, tau_s: float) -> np.ndarray:
        return servo_wheel(self.log.t_cmd_s, self.wheel_cmd, self.grid.t_s, delay_s, tau_s)

    def smooth(self, x: np.ndarray) -> np.ndarray:
        return uniform_filter1d(x, self.lp, mode="nearest") if self.lp > 1 else x


def fit_quasi_steady(
    prob: _Problem,
    delay_s: float,
    tau_s: float,
    p0: tuple[float, float, float],
    saturation: bool = True,
    k3_0: float = 0.0,
) -> SteadyFit:
    """G, delta_0, K_us from every sample of the fit mask: the modelled yaw rate (the commands
    through the delay, the servo, the steady relation and the chassis's lag) against the gyro's,
    both low-passed (``lowpass_s``) so that what the dynamics model misses weighs little."""
    w = prob.wheel(delay_s, tau_s)
    m = prob.mask
    r_lp = prob.smooth(prob.r)[m]

    def f(p: np.ndarray) -> np.ndarray:
        ba = prob.chassis(p[2])
        k3 = p[3] if saturation else 0.0
        model = through(
            ba,
            steady_yaw_rate(w, prob.v, p[0], p[1] + p[2] * prob.grade, p[2], prob.L, k3, prob.ay),
        )
        return prob.smooth(model)[m] - r_lp

    x0 = [*p0, k3_0] if saturation else list(p0)
    scale = [0.1, 0.01, 0.001, 1e-4][: len(x0)]
    res = least_squares(f, np.asarray(x0, float), x_scale=scale, diff_step=1e-4)
    cov = _covariance(res.jac, res.fun, len(x0))
    se = np.sqrt(np.abs(np.diag(cov)))
    return SteadyFit(
        *map(float, res.x[:3]),
        *map(float, se[:3]),
        float(np.sqrt(np.mean(res.fun**2))),
        int(m.sum()),
        float(res.x[3]) if saturation else 0.0,
    )


def fit_delay(prob: _Problem, steady: SteadyFit, cfg: DelayFitConfig) -> DelayFit:
    """Actuation delay and servo lag by a grid: for each (delay, tau) the modelled yaw rate with
    the steady fit's K_us, G and delta_0 refitted linearly (so that the grid compares dynamics,
    not gains), its sum of squared residuals against the gyro; the minimum wins."""
    g = prob.grid
    fine = 5
    h = g.dt_s / fine
    delays = np.arange(cfg.delay_min_s, cfg.delay_max_s + 1e-9, cfg.delay_step_s)
    taus = np.arange(cfg.tau_min_s, cfg.tau_max_s + 1e-9, cfg.tau_step_s)
    m = prob.mask & (prob.v >= cfg.min_speed_mps)
    ba = prob.chassis(steady.k_us)
    den = prob.L + (steady.k_us + steady.k3 * prob.ay**2) * prob.v**2
    x_off = through(ba, prob.v / den)[m]
    x_grade = through(ba, prob.v * steady.k_us * prob.grade / den)[m]
    r = prob.r[m]
    n = len(g.t_s) * fine
    tf = g.t_s[0] + np.arange(n) * h
    acting0 = held(prob.log.t_cmd_s, prob.wheel_cmd, tf, 0.0)
    cost = np.empty((len(delays), len(taus)))
    for j, tau in enumerate(taus):
        a = math.exp(-h / tau)
        w0 = lfilter([1.0 - a], [1.0, -a], acting0, zi=[acting0[0] * a])[0]
        for i, d in enumerate(delays):
            k = round(d / h)
            w = np.concatenate([np.full(k, w0[0]), w0[: n - k]])[::fine]
            x = through(ba, prob.v * w / den)[m]
            X = np.stack([x, x_off], axis=1)
            coef, *_ = np.linalg.lstsq(X, r - x_grade, rcond=None)
            e = X @ coef + x_grade - r
            cost[i, j] = float(e @ e)
    i, j = np.unravel_index(int(np.argmin(cost)), cost.shape)
    return DelayFit(
        float(delays[i]),
        float(taus[j]),
        delays,
        taus,
        cost,
        float(np.sqrt(cost[i, j] / max(len(r), 1))),
    )


# ----- the calibration ------------------------------------------------------------------------------
@dataclass
class FitConfig:
    """Which samples the quasi-steady fit takes (m/s, m/s^2, s)."""

    min_speed_mps: float = 2.5  # above the speeds where a car runs on kinematics (no tyre slip)
    max_lateral_accel_mps2: float = 3.5  # beyond: the tyres saturate, the linear gradient fails
    lowpass_s: float = 1.0  # both yaw rates averaged over this long before they are compared
    iterations: int = 2  # quasi-steady fit <-> delay grid
    saturation_term: bool = True  # fit the K_3 nuisance (the tyres' saturation)
    side_slope: bool = True  # correct for side slopes with the accelerometer's lateral force


def calibrate_vehicle(
    log: DriveLog,
    vehicle: VehicleModelConfig,
    cfg: VehicleCalibrationConfig,
    fit: FitConfig | None = None,
    name: str = "bag",
) -> VehicleCalibration:
    """Steering gain and offset, understeer gradient, actuation delay and servo lag of the car
    that drove ``log``; ``vehicle`` gives the wheelbase, the steering's full lock, the front
    cornering stiffness and the priors. Refuses (TwopointError naming ``name``) a drive that
    cannot tell them: too few steady turns, too narrow a span of speeds or of steering."""
    fit = fit or FitConfig()
    grid = to_grid(log, cfg.grid_hz)
    # the steady segments: the command moved by the nominal lag so that it lines up with the yaw
    chassis_lag = yaw_response(vehicle, 4.0).lag_s
    lag = vehicle.actuation_delay_s + vehicle.servo_tau_s + chassis_lag
    shifted = Grid(
        grid.t_s, held(log.t_cmd_s, log.u_cmd, grid.t_s, lag), grid.yaw_rate_rps, grid.speed_mps
    )
    segs = steady_segments(shifted, cfg.steady)
    if len(segs) < cfg.min_segments:
        raise TwopointError(
            f"{name}: {len(segs)} steady segments (>= {cfg.steady.min_duration_s} s of near-constant "
            f"steering and speed above {cfg.steady.min_speed_mps} m/s), need {cfg.min_segments}: "
            "is it a human-driven run with turns?"
        )
    u_seg = np.array([s.u_cmd for s in segs])
    if float(np.ptp(u_seg)) < cfg.min_steer_span:
        raise TwopointError(
            f"{name}: the steady segments span {np.ptp(u_seg):.3f} of steering command, need "
            f"{cfg.min_steer_span}: the gain cannot be told from the offset (drive turns)"
        )
    m = (grid.speed_mps >= fit.min_speed_mps) & (
        np.abs(grid.speed_mps * grid.yaw_rate_rps) <= fit.max_lateral_accel_mps2
    )
    if m.sum() < 5 * cfg.grid_hz:
        raise TwopointError(
            f"{name}: {m.sum() / cfg.grid_hz:.1f} s at speeds above {fit.min_speed_mps} m/s and "
            f"lateral accelerations below {fit.max_lateral_accel_mps2} m/s^2, need 5 s"
        )
    v_fit = grid.speed_mps[m]
    v2_span = float(np.percentile(v_fit, 95) ** 2 - np.percentile(v_fit, 5) ** 2)
    if v2_span < cfg.min_speed_span_mps2:
        raise TwopointError(
            f"{name}: speeds {np.percentile(v_fit, 5):.2f}-{np.percentile(v_fit, 95):.2f} m/s "
            f"(v^2 span {v2_span:.1f} m^2/s^2, need {cfg.min_speed_span_mps2}): the understeer "
            "cannot be told from the steering gain; drive at varied speeds"
        )
    seg_fit = fit_segments(segs, vehicle, (1.0, 0.0, understeer_of(vehicle)))
    p0 = (seg_fit.gain, seg_fit.offset_rad, seg_fit.k_us)
    if not (0.5 < p0[0] < 2.0 and abs(p0[2]) < 0.05):
        p0 = (1.0, seg_fit.offset_rad, understeer_of(vehicle))
    prob = _Problem(
        log, grid, m, vehicle, fit.lowpass_s, cfg.deadband_deg, cfg.backlash_deg, fit.side_slope
    )
    delay, tau = vehicle.actuation_delay_s, vehicle.servo_tau_s
    steady = fit_quasi_steady(prob, delay, tau, p0, fit.saturation_term)
    dyn = fit_delay(prob, steady, cfg.delay)
    for _ in range(max(fit.iterations, 1) - 1):
        steady = fit_quasi_steady(
            prob,
            dyn.delay_s,
            dyn.tau_s,
            (steady.gain, steady.offset_rad, steady.k_us),
            fit.saturation_term,
            steady.k3,
        )
        dyn = fit_delay(prob, steady, cfg.delay)
    rear = rear_stiffness_for(steady.k_us, vehicle.cornering_stiffness_front_per_load)
    calibrated = replace(
        vehicle,
        steering_gain=steady.gain,
        steering_offset_rad=steady.offset_rad,
        cornering_stiffness_rear_per_load=rear,
        actuation_delay_s=dyn.delay_s,
        servo_tau_s=dyn.tau_s,
    )
    return VehicleCalibration(
        calibrated,
        segs,
        seg_fit,
        steady,
        dyn,
        log.source,
        float(grid.t_s[-1] - grid.t_s[0]),
        (float(v_fit.min()), float(v_fit.max())),
    )


# ----- the files ----------------------------------------------------------------------------------
FITTED_KEYS = (
    "steering_gain",
    "steering_offset_rad",
    "cornering_stiffness_front_per_load",
    "cornering_stiffness_rear_per_load",
    "actuation_delay_s",
    "servo_tau_s",
)

_HEADER = """\
# Car-side vehicle overrides (keys: twopoint.control.vehicle_model.VehicleModelConfig's fields),
# written by `twopoint calibrate vehicle` from {bag} ({source}, {duration:.0f} s).
# Use: vehicle=<this file>. Units SI, angles in rad; front-wheel angle (left positive)
#   = steering_gain * (-command * max_steer) + steering_offset_rad.
# The understeer gradient K_us = {k_us:.6f} rad/(m/s^2) (+- {k_us_se:.6f}) fixes only the difference
# of the axles' inverse stiffnesses, K_us = (1/g)(1/c_front - 1/c_rear): the front stays at the
# nominal {front:.3f} /rad and the rear is solved from it.
# Not fitted: the servo's deadband and the linkage's backlash (they cannot be told from a smooth
# drive's yaw rate), the servo's rate limit, the mass, the yaw inertia and the axle positions.
"""


def overrides(cal: VehicleCalibration) -> dict[str, float]:
    """The fitted ``VehicleModelConfig`` fields of ``cal`` (the file's content)."""
    veh = cal.vehicle
    return {k: float(getattr(veh, k)) for k in FITTED_KEYS}


def figures(cal: VehicleCalibration, truth: dict[str, Any] | None = None) -> dict[str, Any]:
    """The fit's figures for the JSON beside the overrides."""

    def steady(f: SteadyFit) -> dict[str, float | int]:
        return {
            "steering_gain": f.gain,
            "steering_gain_se": f.gain_se,
            "steering_offset_rad": f.offset_rad,
            "steering_offset_se_rad": f.offset_se_rad,
            "understeer_gradient_rad_per_mps2": f.k_us,
            "understeer_gradient_se_rad_per_mps2": f.k_us_se,
            "residual_rms_rps": f.residual_rms_rps,
            "points": f.samples,
        }

    d = cal.dynamics
    return {
        "source_topic": cal.source,
        "duration_s": cal.duration_s,
        "fit_speed_range_mps": list(cal.speed_span_mps),
        "segments_used": len(cal.segments),
        "segment_fit": steady(cal.segment_fit),
        "fit": steady(cal.steady),
        "actuation_delay_s": d.delay_s,
        "servo_tau_s": d.tau_s,
        "delay_fit_residual_rms_rps": d.residual_rms_rps,
        "delay_grid_s": [
            float(d.delays_s[0]),
            float(d.delays_s[-1]),
            float(d.delays_s[1] - d.delays_s[0]),
        ],
        "tau_grid_s": [float(d.taus_s[0]), float(d.taus_s[-1]), float(d.taus_s[1] - d.taus_s[0])],
        "overrides": overrides(cal),
        "not_fitted": [
            "deadband",
            "backlash",
            "servo_rate_rps",
            "mass_kg",
            "yaw_inertia_kgm2",
            "lf_m",
            "lr_m",
        ],
    }


def overrides_yaml(cal: VehicleCalibration, bag: str) -> str:
    """The overrides file's text: the header comment and the fitted keys."""
    import yaml

    head = _HEADER.format(
        bag=bag,
        source=cal.source,
        duration=cal.duration_s,
        k_us=cal.steady.k_us,
        k_us_se=cal.steady.k_us_se,
        front=cal.vehicle.cornering_stiffness_front_per_load,
    )
    body = {k: round(v, 6) for k, v in overrides(cal).items()}
    return head + yaml.safe_dump(body, sort_keys=False)


def plot(cal: VehicleCalibration, path: Path) -> None:
    """PNG: the segments' yaw rate against ``v * delta_cmd / L`` with the fit; the delay's cost."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    veh, f = cal.vehicle, cal.steady
    L = veh.wheelbase_m
    u = np.array([s.u_cmd for s in cal.segments])
    v = np.array([s.speed_mps for s in cal.segments])
    r = np.array([s.yaw_rate_rps for s in cal.segments])
    x = v * nominal_wheel_rad(u, veh.max_steer_deg)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    ax1.scatter(x, r, c=v, s=14, cmap="viridis", label="steady segments")
    xs = np.linspace(x.min(), x.max(), 50)
    for vv in (float(v.min()), float(v.max())):
        ax1.plot(
            xs,
            steady_yaw_rate(xs / vv, vv, f.gain, f.offset_rad, f.k_us, L),
            lw=1,
            label=f"fit at {vv:.1f} m/s",
        )
    ax1.plot(xs, xs / L, "k:", lw=1, label="nominal kinematic")
    ax1.set_xlabel("v * delta_cmd (m/s * rad), delta_cmd = -u * max_steer")
    ax1.set_ylabel("yaw rate (rad/s)")
    ax1.set_title(
        f"G {f.gain:.3f}, offset {f.offset_rad * 1e3:.2f} mrad, K_us {f.k_us * 1e3:.3f} mrad/(m/s^2)"
    )
    ax1.legend(fontsize=7)
    d = cal.dynamics
    ax2.plot(d.delays_s * 1e3, d.delay_curve() / d.delay_curve().min(), "-o", ms=2)
    ax2.axvline(d.delay_s * 1e3, color="r", lw=1)
    ax2.set_xlabel("actuation delay (ms)")
    ax2.set_ylabel("cost / min (servo lag at its best per delay)")
    ax2.set_title(f"delay {d.delay_s * 1e3:.0f} ms, servo lag {d.tau_s * 1e3:.0f} ms")
    fig.tight_layout()
    fig.savefig(path, dpi=80, format="png")
    plt.close(fig)
